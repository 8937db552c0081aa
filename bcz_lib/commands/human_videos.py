"""``bcz human-videos``: human videos -- a floating hand, 5x faster, many viewpoints (chapter 6; paper §5.1, App. E).

:func:`bcz_lib.human_videos.collect_human_videos` with its options, for the
training tasks, the held-out ones (split ``heldout-eval`` only) or all 128;
resumable and parallel like ``bcz collect``. Exit status 2 on bad arguments,
before any work.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict

from bcz_lib.human_videos import DEFAULT_DISTRACTORS, SPEEDUP, VIEWS, collect_human_videos
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.tasks import heldout_tasks, train_tasks


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz human-videos``."""
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--tasks", nargs="+", metavar="SENTENCE", help="task sentences (quote each one)")
    which.add_argument("--all-train", action="store_true", help="the 100 training tasks")
    which.add_argument("--heldout", action="store_true", help="the 28 held-out tasks (split heldout-eval only)")
    which.add_argument("--all", action="store_true", help="all 128 tasks")
    parser.add_argument("--videos-per-task", type=int, default=10, help="videos of each task (default 10)")
    parser.add_argument("--views", type=int, default=VIEWS, help=f"webcams per recording (default {VIEWS})")
    parser.add_argument("--val-rollouts", type=int, default=1,
                        help="recordings per training task kept for split 'val' (video accuracy; default 1)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (default 1: in-process)")
    parser.add_argument("--out", default="data/human", help="dataset directory: episodes/ and catalog.sqlite")
    parser.add_argument("--distractors", default=DEFAULT_DISTRACTORS, help=f"default {DEFAULT_DISTRACTORS}")
    parser.add_argument("--image-size", type=int, default=IMAGE_SIZE,
                        help=f"video frame side in pixels (default {IMAGE_SIZE})")
    parser.add_argument("--speedup", type=int, default=SPEEDUP, help=f"frames kept 1 in N (default {SPEEDUP})")
    parser.add_argument("--seed", type=int, default=0, help="seeds the schedule, people, rooms, scenes, webcams")
    parser.add_argument("--max-steps", type=int, default=None, help="cap on the motion's steps (default: per skill)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object (last line)")


def main(args: argparse.Namespace) -> int:
    """``bcz human-videos``: record (or resume) human videos; exit 2 on bad arguments, before any work."""
    from bcz_lib.collect import CollectArgumentsError
    from bcz_lib.tasks import UnknownTaskError, all_tasks

    if args.all_train:
        tasks = [t.sentence for t in train_tasks()]
    elif args.heldout:
        tasks = [t.sentence for t in heldout_tasks()]
    elif args.all:
        tasks = [t.sentence for t in all_tasks()]
    else:
        tasks = args.tasks
    try:
        res = collect_human_videos(tasks, args.videos_per_task, args.out, workers=args.workers, views=args.views,
                                   distractors=args.distractors, image_size=args.image_size, seed=args.seed,
                                   speedup=args.speedup, val_rollouts=args.val_rollouts, max_steps=args.max_steps,
                                   progress=not args.no_progress)
    except (UnknownTaskError, CollectArgumentsError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"{res.total} human videos scheduled in {res.out}: {res.already} already catalogued, {res.recovered} "
          f"recovered, {res.repaired} missing files redone, {res.collected} recorded now ({res.steps} video steps, "
          f"{res.episodes_per_s:.2f} videos/s with {res.workers} worker(s)).")
    print(f"catalog: {res.catalog}  (try: bcz db --catalog {res.out} query \"SELECT task, split, COUNT(*), "
          f"AVG(success) FROM episodes GROUP BY task, split\")")
    if args.json:
        print(json.dumps({**asdict(res), "videos_per_s": res.episodes_per_s}))
    return 0
