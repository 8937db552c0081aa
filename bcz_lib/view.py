"""``bcz view``: look at the world of one task from the shell (chapter 1; paper App. B).

Writes the head-camera image and an overview image of the task's first scene as
one PNG, and the scene as a self-contained meshcat HTML page (opens in any
browser, no server), so a reader without Jupyter can still see the robot.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from bcz_lib.info import ensure_headless_gl


def slug(sentence: str) -> str:
    """A file-name-safe form of a task sentence."""
    return re.sub(r"[^a-z0-9]+", "_", sentence.lower()).strip("_")


def write_task_views(sentence: str, out_dir: Path, *, seed: int = 0, robot: int = 0, distractors: str = "1",
                     image_size: int = 128, html: bool = True) -> list[Path]:
    """Write ``<slug>.png`` (head camera | overview) and, with ``html``, ``<slug>.html`` (meshcat)."""
    ensure_headless_gl()
    from PIL import Image

    from bcz_lib.sim.env import make_env
    from bcz_lib.sim.render import overview_camera

    env = make_env(sentence, distractors=distractors, robot=robot, seed=seed, image_size=image_size)
    try:
        obs, _ = env.reset(seed=seed)
        overview = env.render_frame(int(image_size * 4 / 3), image_size, overview_camera())
        out_dir.mkdir(parents=True, exist_ok=True)
        written = [out_dir / f"{slug(env.task.sentence)}.png"]
        Image.fromarray(np.concatenate([obs["image"], overview], axis=1)).save(written[0])
        if html:
            from bcz_lib.viewer import MeshcatScene

            with MeshcatScene(env.model, env.data) as scene:
                scene.set_camera([1.6, -0.9, 0.9])
                written.append(out_dir / f"{slug(env.task.sentence)}.html")
                written[-1].write_text(scene.static_html())
        return written
    finally:
        env.close()


def cli_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz view``."""
    parser.add_argument("task", help='a task sentence, e.g. "place the bottle in the ceramic bowl" (see `bcz tasks`)')
    parser.add_argument("--out", type=Path, default=Path("build/view"), help="output folder (default: build/view)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--robot", type=int, default=0, help="robot variant 0-11")
    parser.add_argument("--distractors", default="1", help="1, 4-5, or an int 0-5")
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--no-html", action="store_true", help="skip the meshcat page")


def cli_main(args: argparse.Namespace) -> int:
    """``bcz view TASK``: write the images and the meshcat page, print their paths."""
    distractors = int(args.distractors) if args.distractors.isdigit() else args.distractors
    for path in write_task_views(args.task, args.out, seed=args.seed, robot=args.robot, distractors=distractors,
                                 image_size=args.image_size, html=not args.no_html):
        print(path)
    return 0
