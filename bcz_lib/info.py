"""What is installed and whether offscreen rendering works (chapter 0).

``bcz info`` (:mod:`bcz_lib.commands.info`) prints the library version, the
active mode, the rendering backend and a measured offscreen frame rate, so a
reader can tell at once whether their machine is ready for the book.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass

import numpy as np

from bcz_lib import __version__, modes

_CHECK_SCENE = """
<mujoco>
  <visual><quality shadowsize="0"/></visual>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1" castshadow="false"/>
    <geom type="plane" size="1 1 0.1" rgba="0.8 0.8 0.8 1"/>
    <geom type="box" pos="0 0 0.1" size="0.1 0.1 0.1" rgba="0.9 0.1 0.1 1"/>
    <camera name="check" pos="0 -0.6 0.5" xyaxes="1 0 0 0 0.6 0.8"/>
  </worldbody>
</mujoco>
"""


@dataclass(frozen=True)
class RenderCheck:
    """The result of :func:`check_offscreen_rendering`."""

    backend: str  # the MUJOCO_GL value in force
    frames_per_s: float  # offscreen frames per second at the checked size
    image_size: int
    nonblank: bool  # the frame shows the red box on the grey floor


def ensure_headless_gl() -> str:
    """Set ``MUJOCO_GL=egl`` unless the reader chose a backend; return the value.

    Must run before ``mujoco`` creates its first GL context: no default works
    headless.
    """
    return os.environ.setdefault("MUJOCO_GL", "egl")


def check_offscreen_rendering(image_size: int = modes.IMAGE_SIZE, frames: int = 20) -> tuple[RenderCheck, np.ndarray]:
    """Render a one-box scene offscreen and time it; returns the check and the last frame."""
    backend = ensure_headless_gl()
    import mujoco

    model = mujoco.MjModel.from_xml_string(_CHECK_SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, image_size, image_size) as renderer:
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        start = time.perf_counter()
        for _ in range(frames):
            renderer.update_scene(data, camera="check")
            image = renderer.render()
        elapsed = time.perf_counter() - start
    red = (image[..., 0] > 150) & (image[..., 1] < 80) & (image[..., 2] < 80)
    check = RenderCheck(
        backend=backend,
        frames_per_s=frames / elapsed,
        image_size=image_size,
        nonblank=bool(red.mean() > 0.02),
    )
    return check, image


def describe() -> dict[str, str]:
    """Version, mode and platform facts, as strings."""
    import mujoco
    import torch

    return {
        "bcz_lib": __version__,
        "mode": modes.mode(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "mujoco": mujoco.__version__,
        "torch": torch.__version__,
        "MUJOCO_GL": os.environ.get("MUJOCO_GL", "(unset)"),
    }
