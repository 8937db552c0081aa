"""``bcz bench gate``: a gating rule's false alarms and misses, in shadow mode (chapter 5; paper §4).

Drivers that do not fail (the noisy oracle, chapter 2's operators) and a trained
policy drive whole episodes while the supervisor's watchers record what a gate
would see; every rule of :data:`bcz_lib.gate_audit.RULES` is replayed over the
same episodes (:mod:`bcz_lib.gate_audit`). Per rule: the false-alarm rate on each
good driver (successful episodes in which it fired; goal <= 2 %) and the miss
rate on the policy (failed episodes in which it never fired), with Wilson intervals.
"""

from __future__ import annotations

import argparse

from bcz_lib import runs

DEFAULT_TASK = "place the bottle in the ceramic bowl"


def gate_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``bcz bench gate``."""
    p.add_argument("--tasks", nargs="+", default=[DEFAULT_TASK],
                   help="task sentences (skills the oracle can label: bcz_lib.oracle.RESUMABLE_SKILLS)")
    p.add_argument("--episodes", type=int, default=20, help="episodes per task and driver")
    p.add_argument("--checkpoint", default=None,
                   help="a policy checkpoint to drive the `policy` episodes (its failures measure the misses); "
                        "without it only the false alarms are measured")
    p.add_argument("--distractors", default="1", help="1, 4-5 or an int 0-5")
    p.add_argument("--seed", type=int, default=0, help="seeds the episodes' layouts")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (batch-1 inference: 1)")
    p.add_argument("--save-episodes", default=None, metavar="FILE.npz",
                   help="also keep every shadow episode's situations here, to score other rules later (--replay)")
    p.add_argument("--replay", default=None, metavar="FILE.npz",
                   help="score the rules on episodes saved by --save-episodes instead of driving new ones")
    p.add_argument("--out", default=None, help="also write the result JSON (with its command and commit) here")


def gate_main(args: argparse.Namespace) -> dict:
    """Audit every rule; print one line per rule and driver; return the report."""
    if args.replay:
        return _replay(args)
    from bcz_lib.gate_audit import audit_gate, save_shadow_episodes
    from bcz_lib.info import ensure_headless_gl
    from bcz_lib.oracle import RESUMABLE_SKILLS, resumable
    from bcz_lib.policy import CheckpointError, set_threads
    from bcz_lib.tasks import get_task

    tasks = []
    for t in args.tasks:
        task = get_task(t)  # an unknown sentence: the command line's own clear error (UnknownTaskError)
        if not resumable(task):
            raise SystemExit(f"bcz bench gate: the oracle cannot label {task.sentence!r} ({task.skill}); pass tasks "
                             f"of the skills {', '.join(RESUMABLE_SKILLS)}")
        tasks.append(task.sentence)
    if args.episodes < 1:
        raise SystemExit(f"bcz bench gate: --episodes must be >= 1, got {args.episodes}")
    ensure_headless_gl()
    set_threads(args.threads)
    try:
        report, episodes = audit_gate(tasks, args.episodes, policy_path=args.checkpoint, seed=args.seed,
                                      distractors=args.distractors)
    except CheckpointError as err:
        raise SystemExit(f"bcz bench gate: {err}") from None
    settings = {"tasks": tasks, "episodes_per_task": args.episodes, "checkpoint": args.checkpoint}
    saved = {**settings, "seed": args.seed, "distractors": args.distractors}  # what a --replay says it replays
    if args.save_episodes:
        save_shadow_episodes(args.save_episodes, episodes, saved)
    _print_report(report)
    result = {**settings, "rules": report}
    runs.write_result(args, result)
    return result


def _replay(args: argparse.Namespace) -> dict:
    """``--replay``: the rules scored on saved shadow episodes (nothing is driven)."""
    from bcz_lib.gate_audit import load_shadow_episodes, rule_report

    try:
        episodes, settings = load_shadow_episodes(args.replay)
    except (FileNotFoundError, ValueError) as err:
        raise SystemExit(f"bcz bench gate: {err}") from None
    report = rule_report(episodes)
    _print_report(report)
    result = {**settings, "replayed": args.replay, "rules": report}
    runs.write_result(args, result)
    return result


def _print_report(report: dict) -> None:
    for name, cells in report.items():
        for driver in ("oracle", "operator", "policy"):
            c = cells.get(driver)
            if c is None:
                continue
            key = "miss" if driver == "policy" else "false_alarm"
            r = c[key]
            print(f"{name:>15} on {driver:<8}: {key.replace('_', ' ')} {r['count']}/{r['of']} = {r['rate']:.0%} "
                  f"[{r['wilson_low']:.0%}, {r['wilson_high']:.0%}], {c['takeovers_per_episode']:.2f} take-overs "
                  f"per episode {c['reasons']}", flush=True)
