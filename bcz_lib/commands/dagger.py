"""``bcz dagger``: shared autonomy and HG-DAgger: the policy drives, a supervisor takes over (chapter 5; §4, App. K).

:func:`config_from_args` turns the options into a
:class:`~bcz_lib.dagger.DaggerConfig` (defaults for the distractors and image
size from the catalog the demonstrations came from); :func:`main` checks the
policy and the catalog before any work, runs or continues
:func:`~bcz_lib.dagger.run_dagger`, and prints a line per iteration. Exit status
2 on bad input, 1 when an episode failed, 130 when interrupted (finished
episodes and checkpoints are kept: the same command continues).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bcz_lib.aggregate import FAMILIES, DaggerError, catalog_defaults, open_source_catalog, resolve_tasks
from bcz_lib.dagger import INITS, ITERATIONS, DaggerConfig, run_dagger
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.shared_autonomy import ORACLE_SUPERVISORS, SUPERVISORS


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz dagger``."""
    from bcz_lib.recipes import DEMOS_21

    parser.add_argument("--catalog", default=DEMOS_21, help=f"the expert demonstrations (default {DEMOS_21}); "
                                                              "never modified: the run keeps its own dataset")
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--tasks", nargs="+", metavar="SENTENCE", help="task sentences (quote each one)")
    which.add_argument("--family", choices=FAMILIES, help="a task family; 8-task = the starred subset (App. K)")
    parser.add_argument("--policy", default=None, help="the initial policy to deploy (default: the shipped "
                                                       "data/checkpoints/policy_language.safetensors)")
    parser.add_argument("--iterations", type=int, default=4, help="HG-DAgger iterations (default 4)")
    parser.add_argument("--episodes", type=int, default=10, help="shared-autonomy episodes per task per iteration")
    parser.add_argument("--out", default="runs/ch5_dagger", help="run folder: dataset/, iter_kk/, iterations.json")
    parser.add_argument("--seed", type=int, default=0, help="seeds the scenes, operators and training")
    parser.add_argument("--train-steps", type=int, default=2000, help="training steps per iteration (default 2000)")
    parser.add_argument("--init", choices=INITS, default="previous",
                        help="retrain each iteration fine-tuned from the deployed policy (previous) or from scratch")
    parser.add_argument("--expert-episodes", type=int, default=None,
                        help="expert episodes per task to aggregate with (default: all in the catalog)")
    parser.add_argument("--final-steps", type=int, default=0,
                        help="then train one policy from scratch on the final aggregate (the ablation; 0 = no)")
    parser.add_argument("--supervisor", choices=SUPERVISORS, default="expert",
                        help="who watches and takes over: the recording expert, judged by its raw command "
                             "(chapter 5's first gate); the oracle, judged by its App. C label with "
                             "bcz_lib.gate.ORACLE_RULE, labelling every state it drives; oracle-dagger, the same "
                             "oracle labelling every state the policy drives as well (full DAgger)")
    parser.add_argument("--failed-takeovers", action="store_true",
                        help="train on the take-overs of episodes that failed too (default: successful ones only)")
    parser.add_argument("--takeover-share", type=float, default=None,
                        help="retraining draws this share of every batch from the take-over states "
                             "(`bcz train --takeover-share`; default: states uniformly within each task)")
    parser.add_argument("--ensemble", type=int, default=1,
                        help="the policy drives through a temporal ensemble of its last K predicted trajectories, "
                             "as `bcz eval --ensemble K` (default 1: step 0 alone)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes collecting episodes")
    parser.add_argument("--distractors", default=None, help="1, 4-5 or 1-5 (default: as the catalog was collected)")
    parser.add_argument("--image-size", type=int, default=None, help="camera image side (default: as the catalog)")
    parser.add_argument("--max-steps", type=int, default=None, help="cap on steps per episode (default: per skill)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.add_argument("--json", action="store_true", help="print the iterations as one JSON object (last line)")


def _default_policy() -> str:
    from bcz_lib.artifacts import data_path

    # chapter 4's 21-task policy; MissingArtifactError (exit 2 in bcz_lib.commands.main) names the stage that makes it
    return str(data_path("checkpoints/policy_language.safetensors"))


def config_from_args(args: argparse.Namespace) -> DaggerConfig:
    """A :class:`DaggerConfig` from ``bcz dagger``'s arguments; :class:`DaggerError` for bad ones."""
    from bcz_lib.sim.env import parse_distractors

    tasks = resolve_tasks(args.tasks, args.family)
    defaults = catalog_defaults(args.catalog)
    distractors = args.distractors or defaults.get("distractors", "1-5")
    try:
        lo, hi = parse_distractors(int(distractors) if str(distractors).isdigit() else distractors)
    except ValueError as e:
        raise DaggerError(str(e)) from None
    share = getattr(args, "takeover_share", None)
    if share is not None and not 0.0 < share < 1.0:
        raise DaggerError(f"--takeover-share must be in (0, 1), got {share}")
    policy = str(Path(args.policy).resolve()) if args.policy else _default_policy()
    return DaggerConfig(catalog=str(Path(args.catalog).resolve()), tasks=tasks, out=str(Path(args.out).resolve()),
                        policy=policy, iterations=args.iterations, episodes=args.episodes, seed=args.seed,
                        train_steps=args.train_steps, init=args.init, expert_episodes=args.expert_episodes,
                        final_steps=args.final_steps, distractors=str(lo) if lo == hi else f"{lo}-{hi}",
                        image_size=int(args.image_size or defaults.get("image_size", IMAGE_SIZE)), max_steps=args.max_steps,
                        failed_takeovers=bool(getattr(args, "failed_takeovers", False)),
                        ensemble=int(getattr(args, "ensemble", 1)),
                        train_overrides={} if share is None else {"takeover_share": float(share)},
                        **_supervision(getattr(args, "supervisor", "expert")))


def _supervision(supervisor: str) -> dict:
    """The config fields of a supervisor: the oracle comes with its own gate (``ORACLE_RULE``)."""
    from dataclasses import asdict

    from bcz_lib.gate import ORACLE_RULE

    return {"supervisor": supervisor, "rule": asdict(ORACLE_RULE)} if supervisor in ORACLE_SUPERVISORS else {}


def main(args: argparse.Namespace) -> int:
    """``bcz dagger``: run or continue HG-DAgger iterations; exit 2 on bad input, before any work."""
    from bcz_lib.info import ensure_headless_gl

    ensure_headless_gl()  # before anything imports mujoco
    from bcz_lib.dataset import DatasetError
    from bcz_lib.policy import CheckpointError
    from bcz_lib.tasks import UnknownTaskError
    from bcz_lib.train import TrainError

    try:
        config = config_from_args(args)
        if not Path(config.policy).is_file():
            raise DaggerError(f"policy checkpoint {config.policy} does not exist; train one with `bcz train` (or "
                              f"`bcz reproduce --stage train-21-language`) and pass --policy RUN/policy.safetensors")
        open_source_catalog(config.catalog).close()
        result = run_dagger(config, workers=args.workers, progress=not args.no_progress)
    except UnknownTaskError as e:
        print(f"bcz dagger: error: {e}", file=sys.stderr)
        return 2
    except (DaggerError, DatasetError, CheckpointError, TrainError) as e:
        print(f"bcz dagger: error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # an episode failed; the finished ones are catalogued
        print(f"bcz dagger: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("bcz dagger: interrupted; finished episodes and checkpoints are kept: rerun the same command to "
              "continue", file=sys.stderr)
        return 130
    for row in result.iterations:
        print(f"iteration {row['iteration']}: {row['episodes']} episodes, {row['intervention_rate']:.2f} interventions "
              f"per episode, autonomous success {100 * row['autonomous_success']:.0f}% "
              f"({100 * row['autonomous_success_std']:.1f}), with help {100 * row['success']:.0f}%"
              + (" (done earlier)" if row["iteration"] in result.skipped else ""))
    print(f"policy: {result.policy}")
    print(f"wrote {result.out / ITERATIONS}")
    if args.json:
        print(json.dumps({"out": str(result.out), "policy": str(result.policy), "final": result.final,
                          "iterations": [{k: v for k, v in r.items() if k != "per_task"} for r in result.iterations]}))
    return 0
