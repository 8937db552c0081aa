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
    from bcz_lib.single_task import ALL_ROBOTS, ARMS, SUPERVISION, Recipe

    r = Recipe()
    p.add_argument("--seed", type=int, default=0, help="seeds the training layouts, noise and networks")
    p.add_argument("--arms", default=",".join(ARMS),
                   help=f"comma-separated arms of {', '.join(ARMS)}; the suffix {ALL_ROBOTS} (fixed{ALL_ROBOTS}) "
                        "puts an arm's episodes on all 12 robot variants in turn")
    p.add_argument("--robots", choices=("0", "all"), default="0",
                   help="0: every episode on robot variant 0, as App. B's one simulated robot (default); all: also "
                        f"run each arm's 12-variant version beside it (<arm>{ALL_ROBOTS})")
    p.add_argument("--demos", type=int, default=r.demos, help="demonstrations to collect")
    p.add_argument("--noise", type=float, default=r.noise,
                   help="DART: the largest per-episode std of the demonstrations' executed translation noise, metres "
                        "(0: plain demonstrations, behaviour cloning)")
    p.add_argument("--iterations", type=int, default=r.iterations, help="DAgger rounds after the demonstrations")
    p.add_argument("--dagger-episodes", type=int, default=r.dagger_episodes, help="episodes per DAgger round")
    p.add_argument("--steps", type=int, default=r.steps, help="state policy: training steps per fit")
    p.add_argument("--pixel-steps", type=int, default=r.pixel_steps, help="pixel policy: steps on the demos")
    p.add_argument("--pixel-finetune-steps", type=int, default=r.pixel_finetune_steps,
                   help="pixel policy: fine-tuning steps per DAgger round")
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
    p.add_argument("--dagger-labels", type=int, default=r.dagger_labels, metavar="N",
                   help="dagger: keep at most N labelled states per round, drawn uniformly (0: all); holds DAgger "
                        "to another arm's label budget")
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
               save: str | None) -> dict:
    """One arm of ``bench learn`` in this process (a worker of ``--workers``, or the caller itself)."""
    from bcz_lib.single_task import run_arm

    _set_up_process(threads)
    return run_arm(arm, seed, recipe, progress=progress, save=save)


def learn_main(args: argparse.Namespace) -> dict:
    """Run the chosen arms (in turn, or side by side with ``--workers``); print each; return ``{arm: result}``."""
    from bcz_lib.single_task import ALL_ROBOTS, Recipe, split_arm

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
    try:
        recipe = Recipe(demos=args.demos, noise=args.noise, iterations=args.iterations, dagger_episodes=args.dagger_episodes,
                        steps=args.steps, pixel_steps=args.pixel_steps, pixel_finetune_steps=args.pixel_finetune_steps,
                        episodes=args.episodes, ensemble=args.ensemble, beta=args.beta, beta_decay=args.beta_decay,
                        heldout=args.heldout, camera_fovy=args.camera_fovy, loss_weights=weights,
                        supervision=args.supervision, dagger_labels=args.dagger_labels)
    except ValueError as err:
        raise SystemExit(f"bcz bench learn: {err}") from None
    if args.evaluate:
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

    if args.workers == 1:
        for arm in arms:
            report(arm, _learn_arm(arm, args.seed, recipe, args.threads, True, args.save))
    else:  # one process per arm, one thread each (two threads per process would oversubscribe the cores)
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        from tqdm.auto import tqdm

        with ProcessPoolExecutor(min(args.workers, len(arms)), mp_context=mp.get_context("spawn")) as pool:
            jobs = {pool.submit(_learn_arm, arm, args.seed, recipe, 1, False, args.save): arm for arm in arms}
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
