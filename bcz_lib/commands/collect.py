"""``bcz collect`` and ``bcz bench collect``: expert demonstrations, resumable and parallel (chapter 2; §4, App. B).

1. ``bcz collect`` -- :func:`bcz_lib.collect.collect` with its options; exit
   status 2 on bad arguments, before any work, and 1 when an episode failed
   (the finished ones are catalogued).
2. ``bcz bench collect`` (:func:`bench_collect`) -- episodes/s and steps/s of
   the same collection with 1 and 2 workers and their ratio (target >= 1.8),
   each worker count from scratch in a temp directory.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict
from typing import Sequence

from bcz_lib.collect import EXPERTS, CollectArgumentsError, collect, make_expert
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.pool import add_backend_arguments
from bcz_lib.operators import OPERATORS
from bcz_lib.tasks import train_tasks


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz collect``."""
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--tasks", nargs="+", metavar="SENTENCE", help="task sentences (quote each one)")
    which.add_argument("--all-train", action="store_true", help="all 100 training tasks")
    parser.add_argument("--episodes-per-task", type=int, default=5, help="episodes of each task (default 5)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (default 1: in-process)")
    parser.add_argument("--out", default="data/demos", help="dataset directory: episodes/ and catalog.sqlite")
    parser.add_argument("--distractors", default="4-5", help="'1' or '4-5' (default 4-5)")
    parser.add_argument("--image-size", type=int, default=IMAGE_SIZE,
                        help=f"head-camera image side in pixels (default {IMAGE_SIZE})")
    parser.add_argument("--seed", type=int, default=0, help="seeds the schedule, operators, robots and scenes")
    parser.add_argument("--scene-seed", type=int, default=None,
                        help="every episode starts from this env seed's object layout (App. B's fixed-scene check)")
    parser.add_argument("--split", default="train", choices=("train", "val"),
                        help="split of training tasks' episodes (held-out tasks always go to heldout-eval)")
    parser.add_argument("--expert", default="scripted", choices=EXPERTS,
                        help="scripted: bcz_lib.experts; stand-in: a trivial operator for tests and benchmarks; "
                             "oracle: DART demonstrations, the oracle's label plus noise executed and every state "
                             "labelled by the oracle (chapter 3)")
    parser.add_argument("--dart-noise", type=float, default=None, metavar="METRES",
                        help="--expert oracle: the largest per-episode std of the executed translation noise "
                             "(default 0.01; each episode draws its own, uniform in 0 .. this, kept in its metadata)")
    parser.add_argument("--max-steps", type=int, default=None, help="cap on steps per episode (default: per skill)")
    parser.add_argument("--mislabel-rate", type=float, default=0.0,
                        help="probability that the operator presses the wrong label button (App. G exercise)")
    add_backend_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object (last line)")


def main(args: argparse.Namespace) -> int:
    """``bcz collect``: run (or resume) a collection; exit 2 on bad arguments, before any work."""
    from bcz_lib.tasks import UnknownTaskError

    tasks = [t.sentence for t in train_tasks()] if args.all_train else args.tasks
    try:
        res = collect(tasks, args.episodes_per_task, args.out, workers=args.workers, distractors=args.distractors,
                      image_size=args.image_size, seed=args.seed, expert=args.expert, max_steps=args.max_steps,
                      split=args.split, mislabel_rate=args.mislabel_rate, scene_seed=args.scene_seed,
                      dart_noise=args.dart_noise, progress=not args.no_progress, backend=args.backend,
                      address=args.address)
    except (UnknownTaskError, CollectArgumentsError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # an episode failed; the finished ones are catalogued
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"{res.total} episodes scheduled in {res.out}: {res.already} already catalogued, {res.recovered} "
          f"recovered from a previous run, {res.repaired} missing files redone, {res.collected} collected now "
          f"({res.steps} steps, "
          f"{res.episodes_per_s:.2f} episodes/s, {res.steps_per_s:.1f} steps/s with {res.workers} worker(s)).")
    print(f"catalog: {res.catalog}  (try: bcz db --catalog {res.out} query \"SELECT task, COUNT(*), "
          f"AVG(success) FROM episodes GROUP BY task\")")
    if args.json:
        print(json.dumps({**asdict(res), "episodes_per_s": res.episodes_per_s, "steps_per_s": res.steps_per_s}))
    return 0


# --------------------------------------------------------------------------- `bcz bench collect`
BENCH_TASKS: tuple[str, ...] = ("pick up the ceramic cup", "place the bottle in the ceramic bowl",
                                "knock the eraser over", "push the ceramic bowl across the table")


def scripted_experts_available() -> bool:
    """True when :mod:`bcz_lib.experts` builds an expert for every benchmark task."""
    try:
        for t in BENCH_TASKS:
            make_expert("scripted", t, OPERATORS[0].name, 0)
    except Exception:  # noqa: BLE001 - any failure means: fall back to the stand-in
        return False
    return True


def bench_collect(episodes: int = 16, workers: Sequence[int] = (1, 2), *, expert: str = "auto", image_size: int = IMAGE_SIZE,
                  max_steps: int | None = None, seed: int = 0, tasks: Sequence[str] = BENCH_TASKS) -> dict:
    """Episodes/s and steps/s of :func:`collect` for each worker count, and the speed-up of the last over the first.

    The same seeded schedule is run from scratch in a temp directory per
    worker count; rates exclude the workers' start-up (reported apart).
    ``expert="auto"``: the scripted experts if they import, else the stand-in.
    """
    import tempfile

    if expert == "auto":
        expert = "scripted" if scripted_experts_available() else "stand-in"
    per_task = max(1, int(round(episodes / len(tasks))))
    out: dict = {"expert": expert, "episodes": per_task * len(tasks), "image_size": image_size, "max_steps": max_steps,
                 "tasks": list(tasks), "cpu_count": os.cpu_count(), "episodes_per_s": {}, "steps_per_s": {},
                 "startup_s": {}, "steps": {}, "cpu_s_per_episode": {}, "parent_cpu_s": {},
                 "load_avg_1min_before": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None}
    for w in workers:
        with tempfile.TemporaryDirectory(prefix="bcz-bench-collect-") as d:
            res = collect(tasks, per_task, d, workers=w, image_size=image_size, seed=seed, expert=expert,
                          max_steps=max_steps, progress=False)
        out["episodes_per_s"][str(w)] = round(res.episodes_per_s, 3)
        out["steps_per_s"][str(w)] = round(res.steps_per_s, 1)
        out["startup_s"][str(w)] = res.startup_s
        out["steps"][str(w)] = res.steps
        out["cpu_s_per_episode"][str(w)] = round(res.worker_cpu_s / max(res.collected, 1), 4)
        out["parent_cpu_s"][str(w)] = res.parent_cpu_s
    out["load_avg_1min_after"] = round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None
    first, last = str(workers[0]), str(workers[-1])
    rates = out["episodes_per_s"]
    out["ratio"] = round(rates[last] / rates[first], 3) if rates[first] else None
    out["target_ratio"] = 1.8
    return out


def bench_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``bcz bench collect``."""
    p.add_argument("--episodes", type=int, default=16, help="episodes per worker count (default 16)")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts (default 1 2)")
    p.add_argument("--expert", default="auto", choices=("auto", *EXPERTS),
                   help="auto: scripted experts if they import, else the stand-in")
    p.add_argument("--image-size", type=int, default=IMAGE_SIZE)
    p.add_argument("--max-steps", type=int, default=None, help="cap on steps per episode")


def bench_main(args: argparse.Namespace) -> dict:
    """``bcz bench collect``: print the table; return the JSON-able result."""
    res = bench_collect(args.episodes, tuple(args.workers), expert=args.expert, image_size=args.image_size,
                        max_steps=args.max_steps)
    print(f"collect: {res['episodes']} episodes, expert={res['expert']}, {res['image_size']} px, "
          f"{res['cpu_count']} CPUs")
    print(f"{'workers':>8} {'episodes/s':>11} {'steps/s':>9} {'start-up s':>11} {'CPU s/episode':>14} "
          f"{'parent CPU s':>13}")
    for w in res["episodes_per_s"]:
        print(f"{w:>8} {res['episodes_per_s'][w]:>11.3f} {res['steps_per_s'][w]:>9.1f} {res['startup_s'][w]:>11.2f} "
              f"{res['cpu_s_per_episode'][w]:>14.3f} {res['parent_cpu_s'][w]:>13.2f}")
    print(f"speed-up {args.workers[-1]} vs {args.workers[0]} workers: {res['ratio']} "
          f"(target >= {res['target_ratio']}); "
          f"1-min load average {res['load_avg_1min_before']} before, {res['load_avg_1min_after']} after "
          f"(other processes on the machine lower the speed-up)")
    return res
