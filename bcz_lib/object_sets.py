"""The two object sets of BC-Z (chapter 1; paper §4, App. B).

Set 1 is used by the 21-task family, set 2 by the 79-task family; the held-out
tasks mix them. ``eraser`` and ``pepper`` belong to both sets and are one object
each in simulation. ``"table surface"`` is a target, not an object.

These are names only: the task sentences (:mod:`bcz_lib.tasks`) are written in
them, and the simulator (:mod:`bcz_lib.sim.objects`) gives each its geometry.
"""

from __future__ import annotations

OBJECT_SET_1: tuple[str, ...] = ("eraser", "bottle", "ceramic cup", "ceramic bowl", "pepper", "white sponge")
OBJECT_SET_2: tuple[str, ...] = (
    "sponge", "towel", "brush", "eraser", "grapes", "banana", "apple", "pepper", "fork",
    "purple bowl", "red bowl", "tray", "metal cup", "plastic cup", "paper cup",
)
ALL_OBJECTS: tuple[str, ...] = tuple(dict.fromkeys(OBJECT_SET_1 + OBJECT_SET_2))
TABLE_SURFACE = "table surface"

__all__ = ["ALL_OBJECTS", "OBJECT_SET_1", "OBJECT_SET_2", "TABLE_SURFACE"]
