"""Run modes and the sizes each one uses (book conventions; README "Modes").

The book runs in one of three modes, chosen by environment variables:

* ``quick``   -- ``BCZ_QUICK=1`` (set by the test harness): every chapter runs its
  real code on tiny sizes and loads shipped artifacts for the heavy parts.
* ``default`` -- a reader in JupyterLab: real sizes for what fits in minutes.
* ``full``    -- ``BCZ_MODE=full`` (set by ``bcz reproduce``): the sizes that
  regenerate ``data/`` from nothing.

Chapters never hard-code a size: they ask :func:`sizes`. The library's one image
size is :data:`IMAGE_SIZE`: every default ``image_size`` of a function, a config or
a command line refers to it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Literal

Mode = Literal["quick", "default", "full"]
MODES: tuple[Mode, ...] = ("quick", "default", "full")

#: The side, in pixels, of the head-camera images the book records and its policies see unless a run asks for
#: another: the default of every ``image_size`` (issue 22). A trained policy records the render side of its
#: frames (``PolicyConfig.render_size``) and closed-loop evaluation renders at it.
IMAGE_SIZE = 64
#: The side the shipped collections are rendered at (``bcz reproduce``'s ``--image-size``): at least
#: ``round(IMAGE_SIZE / 0.9)``, so the policy's downsample before its 90% crop never enlarges a frame.
RENDER_SIZE = 72
#: The side of the pictures made for a person to look at (``bcz view``).
VIEW_SIZE = 128


@dataclass(frozen=True)
class Sizes:
    """The knobs that differ between modes."""

    image_size: int  # head-camera image side, pixels
    rollout_steps: int  # control steps of a demonstration rollout in a chapter
    random_steps: int  # random-action steps of a stability check
    episodes_per_task: int  # episodes per task of a chapter-sized evaluation
    train_steps: int  # gradient steps of a chapter-sized training run


SIZES: dict[Mode, Sizes] = {
    "quick": Sizes(image_size=IMAGE_SIZE, rollout_steps=20, random_steps=50, episodes_per_task=1, train_steps=5),
    "default": Sizes(image_size=96, rollout_steps=80, random_steps=500, episodes_per_task=5, train_steps=300),
    "full": Sizes(image_size=96, rollout_steps=200, random_steps=10_000, episodes_per_task=20, train_steps=20_000),
}


def mode() -> Mode:
    """The active mode: ``BCZ_QUICK=1`` wins, else ``BCZ_MODE``, else ``default``."""
    if os.environ.get("BCZ_QUICK", "").strip() not in ("", "0"):
        return "quick"
    value = os.environ.get("BCZ_MODE", "default").strip().lower() or "default"
    if value not in MODES:
        raise ValueError(
            f"BCZ_MODE={value!r} is not a mode; use one of {', '.join(MODES)} "
            "(or set BCZ_QUICK=1 for quick mode)."
        )
    return value  # type: ignore[return-value]


def is_quick() -> bool:
    """True in quick mode (the test harness)."""
    return mode() == "quick"


def sizes(which: Mode | None = None) -> Sizes:
    """The sizes of mode ``which`` (the active mode when omitted)."""
    return SIZES[which or mode()]
