"""A recorded evaluation episode, as a filmstrip or a meshcat animation (chapters 4, 7; paper §6).

Closed-loop evaluation (:func:`bcz_lib.evaluate.evaluate_policy`) keeps a few of
its episodes as :class:`Recording` s: the simulator state (``qpos``) and the head
camera image of every control step. A recording becomes a filmstrip (the frames
side by side, for a figure or a PNG), a self-contained meshcat animation (an
HTML page or a notebook iframe, no server needed), or the gripper's path
(forward kinematics of ``qpos``, which chapter 3 plots). This is how the book
looks at what a policy did, the way the paper shows its rollouts (§6).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class Recording:
    """One recorded episode: qpos and head-camera frames, for meshcat and filmstrips (chapters 4, 7).

    ``qpos[0]`` and ``images[0]`` are the state after reset; frame ``i`` is
    after control step ``i`` (10 Hz). ``model`` is the episode's ``MjModel``
    (shared and cached: do not mutate it).
    """

    task: str
    episode: int
    seed: int
    success: bool
    qpos: np.ndarray  # (T + 1, nq)
    images: np.ndarray  # (T + 1, H, W, 3) uint8: what the policy saw
    model: Any = field(repr=False)

    def filmstrip(self, frames: int = 8, gap: int = 2) -> np.ndarray:
        """``frames`` evenly spaced camera frames side by side (first and last included), uint8."""
        idx = np.unique(np.linspace(0, len(self.images) - 1, min(frames, len(self.images))).round().astype(int))
        h = self.images.shape[1]
        sep = np.full((h, gap, 3), 255, np.uint8)
        parts: list[np.ndarray] = []
        for i in idx:
            parts += [self.images[i], sep]
        return np.concatenate(parts[:-1], axis=1)

    def plot_filmstrip(self, ax: Any = None, frames: int = 8, title: str | None = None) -> Any:
        """Draw :meth:`filmstrip` on a matplotlib axis (a new wide one by default), titled with the outcome."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(12, 2))
        ax.imshow(self.filmstrip(frames))
        ax.axis("off")
        ax.set_title(f"{title or self.task}: success {self.success}", fontsize=9)
        return ax

    def meshcat_iframe(self, height: int = 400) -> Any:
        """:meth:`meshcat_html` embedded in a notebook cell (:func:`bcz_lib.viewer.inline_html`; no server needed)."""
        from bcz_lib.viewer import inline_html

        return inline_html(self.meshcat_html(), height)

    def write_filmstrip(self, path: str | Path, frames: int = 8, scale: int = 2) -> Path:
        """Write :meth:`filmstrip` as a PNG (``scale``-times enlarged, nearest neighbour)."""
        from PIL import Image

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        strip = self.filmstrip(frames)
        if scale > 1:
            strip = strip.repeat(scale, axis=0).repeat(scale, axis=1)
        Image.fromarray(strip).save(path)
        return path

    def grip_positions(self) -> np.ndarray:
        """``(T + 1, 3)`` world positions of the gripper along the episode (forward kinematics of ``qpos``).

        Chapter 3 plots their step-to-step distance: the speed a label scheme taught.
        """
        import mujoco

        data = mujoco.MjData(self.model)
        site = self.model.site("grip").id
        out = np.empty((len(self.qpos), 3))
        for i, q in enumerate(self.qpos):
            data.qpos[:] = q
            mujoco.mj_kinematics(self.model, data)
            out[i] = data.site_xpos[site]
        return out

    def meshcat_html(self, fps: float = 10) -> str:
        """The episode as a self-contained meshcat animation page (no server needed to view it)."""
        from bcz_lib.viewer import MeshcatScene

        with MeshcatScene(self.model) as scene:
            scene.set_camera([1.6, -0.9, 0.9])
            scene.record(self.qpos, fps=fps)
            return scene.static_html()

    def write(self, out_dir: str | Path, html: bool = True) -> list[Path]:
        """Write ``<slug>_ep<k>.png`` (filmstrip) and, with ``html``, ``<slug>_ep<k>.html`` (meshcat)."""
        from bcz_lib.view import slug

        out_dir = Path(out_dir)
        stem = f"{slug(self.task)}_ep{self.episode}"
        written = [self.write_filmstrip(out_dir / f"{stem}.png")]
        if html:
            written.append(out_dir / f"{stem}.html")
            written[-1].write_text(self.meshcat_html())
        return written


__all__ = ["Recording"]
