"""The world of one task as files: camera views and a meshcat page (chapter 1; paper App. B).

:func:`write_task_views` writes the head-camera image and an overview image of
the task's first scene as one PNG, and the scene as a self-contained meshcat
HTML page (opens in any browser, no server), so a reader without Jupyter can
still see the robot: ``bcz view TASK`` (:mod:`bcz_lib.commands.view`).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from bcz_lib.info import ensure_headless_gl
from bcz_lib.modes import VIEW_SIZE


def slug(sentence: str) -> str:
    """A file-name-safe form of a task sentence."""
    return re.sub(r"[^a-z0-9]+", "_", sentence.lower()).strip("_")


def write_task_views(sentence: str, out_dir: Path, *, seed: int = 0, robot: int = 0, distractors: str = "1",
                     image_size: int = VIEW_SIZE, html: bool = True) -> list[Path]:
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
