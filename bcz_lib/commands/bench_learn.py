"""``bcz bench learn``: App. B's simulated single-task check, end to end (chapter 4; paper App. B).

Oracle-labelled DART demonstrations, DAgger rounds with the scripted supervisor,
training and evaluation on fresh layouts, per arm of :mod:`bcz_lib.single_task`
(``fixed``, ``random``, ``state``); see :mod:`bcz_lib.commands.bench` for the
other benchmarks and the JSON keys.
"""

from __future__ import annotations

import argparse
import os

from bcz_lib import runs
from bcz_lib.info import ensure_headless_gl


def learn_arguments(p: argparse.ArgumentParser) -> None:
    """Flags of ``bcz bench learn``."""
    from bcz_lib.single_task import ALL_ROBOTS, ARMS, SUPERVISION, TASK, Recipe

    r = Recipe()
    p.add_argument("--seed", type=int, default=0, help="seeds the training layouts, noise and networks")
    p.add_argument("--arms", default=",".join(ARMS),
                   help=f"comma-separated arms of {', '.join(ARMS)}; the suffix {ALL_ROBOTS} (fixed{ALL_ROBOTS}) "
                        "puts an arm's episodes on all 12 robot variants in turn")
    p.add_argument("--robots", choices=("0", "all"), default="0",
                   help="0: every episode on robot variant 0, as App. B's one simulated robot (default); all: also "
                        f"run each arm's 12-variant version beside it (<arm>{ALL_ROBOTS})")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--tasks", nargs="+", metavar="SENTENCE", default=None,
                       help=f"the task(s) (default App. B's {TASK!r}); several train one pixel policy conditioned on "
                            "a one-hot of the task, every count below per task")
    which.add_argument("--family", choices=("8-task",), default=None,
                       help="8-task: the starred subset of App. K (chapter 5's equal-data ablation)")
    p.add_argument("--demos", type=int, default=r.demos, help="demonstrations to collect (per task)")
    p.add_argument("--noise", type=float, default=r.noise,
                   help="DART: the largest per-episode std of the demonstrations' executed translation noise, metres "
                        "(0: plain demonstrations, behaviour cloning)")
    p.add_argument("--iterations", type=int, default=r.iterations, help="DAgger rounds after the demonstrations")
    p.add_argument("--dagger-episodes", type=int, default=r.dagger_episodes, help="episodes per DAgger round")
    p.add_argument("--steps", type=int, default=r.steps, help="state policy: training steps per fit")
    p.add_argument("--pixel-steps", type=int, default=r.pixel_steps, help="pixel policy: steps on the demos")
    p.add_argument("--pixel-finetune-steps", type=int, default=r.pixel_finetune_steps,
                   help="pixel policy: fine-tuning steps per DAgger round")
    p.add_argument("--final-steps", type=int, default=r.final_steps, metavar="N",
                   help="pixel policy: after the DAgger rounds, train a fresh policy on the whole aggregate for N steps "
                        "and evaluate that one (0: the last round's fine-tuned policy)")
    p.add_argument("--ensemble", type=int, default=r.ensemble,
                   help=f"pixel policy: predicted trajectories averaged per executed step (default {r.ensemble}; "
                        "1 = step 0 alone, the paper's rule)")
    p.add_argument("--episodes", type=int, default=r.episodes, help="evaluation episodes")
    p.add_argument("--heldout", type=int, default=r.heldout,
                   help="oracle demonstrations on unseen layouts for the held-out step-0 error")
    p.add_argument("--supervision", choices=SUPERVISION, default=r.supervision,
                   help="the rounds after the demonstrations: dagger (the policy drives, the oracle takes a beta share "
                        "of the steps and labels every state) or hg (HG-DAgger: the oracle's gate takes over when the "
                        "policy is about to fail, and only its take-overs are labelled; chapter 5)")
    p.add_argument("--hg-hold", type=int, default=r.hg_hold, metavar="STEPS",
                   help="hg: a take-over lasts at least this many steps before the gate hands back on a sub-goal "
                        "(default 0: the oracle's rule, 10 steps)")
    p.add_argument("--dagger-labels-like", default=None, metavar="RESULT",
                   help="dagger: hold each round to the labels another bench learn result's arm got in that round "
                        "(an HG-DAgger arm's take-over states), drawn uniformly from the states DAgger labels")
    p.add_argument("--beta", type=float, default=r.beta, help="share of the first DAgger round's steps the oracle drives")
    p.add_argument("--beta-decay", type=float, default=r.beta_decay, help="beta's factor per DAgger round")
    p.add_argument("--camera-fovy", type=float, default=r.camera_fovy,
                   help=f"the head camera's field of view, degrees (default {r.camera_fovy:g}; narrower puts more "
                        "pixels on the table, in training and evaluation alike)")
    p.add_argument("--loss-weights", default=",".join(f"{w:g}" for w in r.loss_weights), metavar="XYZ,ROT,GRIP",
                   help="pixel policy: the loss weights of xyz, axis-angle and gripper (default App. D's "
                        f"{','.join(f'{w:g}' for w in r.loss_weights)})")
    p.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: 2)")
    p.add_argument("--workers", type=int, default=1,
                   help="arms run side by side in this many processes, one torch thread each (default 1: in turn)")
    p.add_argument("--save", default=None, metavar="DIR",
                   help="also write each pixel arm's final policy to DIR/<arm>.safetensors (--evaluate DIR reads them)")
    p.add_argument("--evaluate", default=None, metavar="DIR",
                   help="train nothing: evaluate the policies a --save DIR run wrote, executed by --ensemble")
    p.add_argument("--out", default=None, help="also write the result JSON (with its command and commit) here")


def _set_up_process(threads: int | None) -> None:
    """Headless GL, one rasteriser thread, ``threads`` torch threads: before any render or train step."""
    ensure_headless_gl()
    os.environ.setdefault("LP_NUM_THREADS", "1")
    from bcz_lib.policy import set_threads

    set_threads(threads)


def _learn_arm(arm: str, seed: int, recipe, threads: int | None, progress: bool,  # noqa: ANN001
               save: str | None, tasks: list[str]) -> dict:
    """One arm of ``bench learn`` in this process (a worker of ``--workers``, or the caller itself)."""
    from bcz_lib.single_task import run_arm

    _set_up_process(threads)
    return run_arm(arm, seed, recipe, tasks[0] if len(tasks) == 1 else tasks, progress=progress, save=save)


def _label_budget(args: argparse.Namespace, tasks: list[str]) -> tuple[int, ...]:
    """``--dagger-labels-like RESULT``: the labels per round of the one arm in that result file, checked to be a
    run of the same tasks, seed and rounds as this one."""
    import json

    from bcz_lib.single_task import labels_per_round

    path = args.dagger_labels_like
    if path is None:
        return ()
    if args.supervision != "dagger":
        raise SystemExit("bcz bench learn: --dagger-labels-like caps DAgger's rounds; it applies to --supervision "
                         f"dagger, not {args.supervision}")
    try:
        doc = json.loads(open(path).read())
    except FileNotFoundError:
        raise SystemExit(f"bcz bench learn: no result {path}; run the arm it names first (--out {path})") from None
    except ValueError as err:
        raise SystemExit(f"bcz bench learn: {path} is not JSON ({err}); pass a bench learn --out file") from None
    arms = {k: v for k, v in doc.items() if isinstance(v, dict) and "dagger" in v} if isinstance(doc, dict) else {}
    if len(arms) != 1:
        raise SystemExit(f"bcz bench learn: {path} holds {len(arms)} bench learn arms ({', '.join(arms) or 'none'}); "
                         "--dagger-labels-like reads a one-arm result")
    (name, arm), = arms.items()
    rounds = labels_per_round(arm)
    theirs = {"tasks": arm["task"] if isinstance(arm["task"], list) else [arm["task"]], "seed": arm["seed"],
              "rounds": len(rounds), "episodes per round": arm["recipe"]["dagger_episodes"]}
    ours = {"tasks": tasks, "seed": args.seed, "rounds": args.iterations, "episodes per round": args.dagger_episodes}
    differ = [k for k in ours if ours[k] != theirs[k]]
    if differ:
        raise SystemExit(f"bcz bench learn: {path} ({name}) differs from this run in its "
                         + ", ".join(f"{k} ({theirs[k]} there, {ours[k]} here)" for k in differ)
                         + "; hold DAgger to a run of the same tasks, seed and rounds")
    return rounds


def _bench_tasks(args: argparse.Namespace) -> list[str]:
    """``--tasks`` / ``--family`` as sentences the oracle can demonstrate (default App. B's one task)."""
    from bcz_lib.aggregate import DaggerError, resolve_tasks
    from bcz_lib.oracle import RESUMABLE_SKILLS, resumable
    from bcz_lib.single_task import TASK
    from bcz_lib.tasks import UnknownTaskError, get_task

    if not (args.tasks or args.family):
        return [TASK]
    try:
        tasks = resolve_tasks(args.tasks, args.family)
    except (DaggerError, UnknownTaskError, ValueError) as err:
        raise SystemExit(f"bcz bench learn: {err}") from None
    for t in tasks:
        if not resumable(get_task(t)):
            raise SystemExit(f"bcz bench learn: the oracle cannot demonstrate {t!r} (it plans "
                             f"{', '.join(RESUMABLE_SKILLS)})")
    if len(tasks) > 1 and any(a.startswith("state") for a in args.arms.split(",")):
        raise SystemExit("bcz bench learn: the state arm learns one task; use the pixel arms (random, fixed) "
                         "for several")
    return tasks


def learn_main(args: argparse.Namespace) -> dict:
    """Run the chosen arms (in turn, or side by side with ``--workers``); print each; return ``{arm: result}``."""
    from bcz_lib.single_task import ALL_ROBOTS, TASK, Recipe, split_arm

    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    if args.robots == "all":
        arms += [f"{a}{ALL_ROBOTS}" for a in arms if not a.endswith(ALL_ROBOTS) and f"{a}{ALL_ROBOTS}" not in arms]
    for arm in arms:
        try:
            split_arm(arm)
        except ValueError as err:
            raise SystemExit(f"bcz bench learn: {err}") from None
    if args.workers < 1:
        raise SystemExit(f"bcz bench learn: --workers must be >= 1, got {args.workers}")
    if args.noise < 0:
        raise SystemExit(f"bcz bench learn: --noise must be >= 0 metres, got {args.noise}")
    try:
        weights = tuple(float(w) for w in args.loss_weights.split(","))
    except ValueError:
        weights = ()
    if len(weights) != 3 or min(weights) < 0 or max(weights) <= 0:
        raise SystemExit(f"bcz bench learn: --loss-weights takes three weights >= 0, xyz,rot,grip (App. D's: "
                         f"100,10,0.5), got {args.loss_weights!r}")
    if not 10 <= args.camera_fovy <= 90:
        raise SystemExit(f"bcz bench learn: --camera-fovy must be in 10..90 degrees, got {args.camera_fovy:g}")
    tasks = _bench_tasks(args)
    try:
        recipe = Recipe(demos=args.demos, noise=args.noise, iterations=args.iterations, dagger_episodes=args.dagger_episodes,
                        steps=args.steps, pixel_steps=args.pixel_steps, pixel_finetune_steps=args.pixel_finetune_steps,
                        episodes=args.episodes, ensemble=args.ensemble, beta=args.beta, beta_decay=args.beta_decay,
                        heldout=args.heldout, camera_fovy=args.camera_fovy, loss_weights=weights,
                        supervision=args.supervision, final_steps=args.final_steps, hg_hold=args.hg_hold,
                        dagger_labels=_label_budget(args, tasks))
    except ValueError as err:
        raise SystemExit(f"bcz bench learn: {err}") from None
    if recipe.final_steps and any(split_arm(a)[0] == "state" for a in arms):
        raise SystemExit("bcz bench learn: --final-steps retrains a pixel policy; the state arm is refitted from "
                         "scratch every round already (drop it from --arms)")
    if args.evaluate:
        if tasks != [TASK]:
            raise SystemExit("bcz bench learn: --evaluate re-evaluates App. B's one-task policies only (a saved "
                             "policy's task is not read back)")
        return _evaluate_main(args, arms, recipe)
    result = {}

    def report(arm: str, r: dict) -> None:
        result[arm] = r
        print(f"{arm}: {r['successes']}/{r['episodes']} = {r['success']:.0%} "
              f"[{r['wilson_low']:.0%}, {r['wilson_high']:.0%}], {r['demos']} demos, "
              f"{r['corrective_states']} corrective states, failures {r['failures']}, "
              f"step-0 error {r['step0_error']['train']['xyz_cm']:.2f} cm on its training states, "
              f"{r['step0_error']['heldout']['xyz_cm']:.2f} cm held out, "
              f"train {r['train_s']:.0f} s, eval {r['eval_s']:.0f} s", flush=True)
        for sentence, o in r.get("tasks", {}).items():
            print(f"    {sentence}: {o['successes']}/{o['episodes']}", flush=True)

    if args.workers == 1:
        for arm in arms:
            report(arm, _learn_arm(arm, args.seed, recipe, args.threads, True, args.save, tasks))
    else:  # one process per arm, one thread each (two threads per process would oversubscribe the cores)
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        from tqdm.auto import tqdm

        with ProcessPoolExecutor(min(args.workers, len(arms)), mp_context=mp.get_context("spawn")) as pool:
            jobs = {pool.submit(_learn_arm, arm, args.seed, recipe, 1, False, args.save, tasks): arm for arm in arms}
            for job in tqdm(as_completed(jobs), total=len(jobs), desc="arms"):
                report(jobs[job], job.result())
        result = {arm: result[arm] for arm in arms}
    runs.write_result(args, result)
    return result


def _evaluate_main(args: argparse.Namespace, arms: list[str], recipe) -> dict:  # noqa: ANN001
    """``--evaluate DIR``: no training; each pixel arm's saved policy evaluated under ``--ensemble``."""
    from bcz_lib.policy import CheckpointNotFoundError
    from bcz_lib.single_task import evaluate_saved

    _set_up_process(args.threads)
    result = {}
    for arm in arms:
        try:
            r = evaluate_saved(arm, args.evaluate, args.seed, recipe)
        except CheckpointNotFoundError:
            raise SystemExit(f"bcz bench learn: no saved policy {args.evaluate}/{arm}.safetensors; train one with "
                             f"`bcz bench learn --arms {arm} --seed {args.seed} --save {args.evaluate}`") from None
        except ValueError as err:
            raise SystemExit(f"bcz bench learn: {err}") from None
        result[arm] = r
        print(f"{arm} (saved policy, ensemble {recipe.ensemble}): {r['successes']}/{r['episodes']} = "
              f"{r['success']:.0%} [{r['wilson_low']:.0%}, {r['wilson_high']:.0%}], failures {r['failures']}, "
              f"eval {r['eval_s']:.0f} s", flush=True)
    runs.write_result(args, result)
    return result
