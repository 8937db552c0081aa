"""``bcz view TASK``: a task's camera views and its meshcat page, from the shell (chapter 1; paper App. B).

Writes what :func:`bcz_lib.view.write_task_views` makes and prints the paths.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bcz_lib.modes import VIEW_SIZE
from bcz_lib.view import write_task_views


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz view``."""
    parser.add_argument("task", help='a task sentence, e.g. "place the bottle in the ceramic bowl" (see `bcz tasks`)')
    parser.add_argument("--out", type=Path, default=Path("build/view"), help="output folder (default: build/view)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--robot", type=int, default=0, help="robot variant 0-11")
    parser.add_argument("--distractors", default="1", help="1, 4-5, or an int 0-5")
    parser.add_argument("--image-size", type=int, default=VIEW_SIZE)
    parser.add_argument("--no-html", action="store_true", help="skip the meshcat page")


def main(args: argparse.Namespace) -> int:
    """``bcz view TASK``: write the images and the meshcat page, print their paths."""
    distractors = int(args.distractors) if args.distractors.isdigit() else args.distractors
    for path in write_task_views(args.task, args.out, seed=args.seed, robot=args.robot, distractors=distractors,
                                 image_size=args.image_size, html=not args.no_html):
        print(path)
    return 0
