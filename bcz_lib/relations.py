"""Spatial relations between objects: at rest, inside, on top of (chapter 1; paper App. B).

Pure functions of one :class:`~bcz_lib.world_state.WorldState` (no history):
whether an object is at rest, inside a container, or over another object's
footprint. The success detectors (:mod:`bcz_lib.success`) are built on them,
and the pick expert (:mod:`bcz_lib.experts.pick`) checks its placements with the
same geometry the judge uses.

Thresholds (metres, radians), each with its justification:

* ``REST_SPEED = 0.05`` -- "at rest": 5 cm/s is 5 mm per 10 Hz step; a dropped
  object settles below it within a few steps, a carried one moves faster.
* ``CONTAINER_MAX_TILT = 45 deg`` -- a container tipped further holds nothing.
* ``CONTAINER_FLOOR_TOLERANCE = 0.01`` -- the object's centre may sit up to 1 cm
  below the inner floor (thin objects, contact penetration).
* ``CONTAINER_RIM_TOLERANCE = 0.01`` -- the object's lowest point must be below
  the rim (+1 cm): part of it is inside the walls.
* ``STACK_RIM_TOLERANCE = 0.015`` -- in a stack an object may nest inside the
  next one or rest on its rim: its lowest point is at most 1.5 cm above the rim.
* ``ON_FOOTPRINT_MARGIN = 0.01`` -- "on": the centre may overhang the target's
  footprint by 1 cm.
"""

from __future__ import annotations

import math

import numpy as np

from bcz_lib.world_state import ObjectState, WorldState

REST_SPEED = 0.05
CONTAINER_MAX_TILT = math.radians(45.0)
CONTAINER_FLOOR_TOLERANCE = 0.01
CONTAINER_RIM_TOLERANCE = 0.01
STACK_RIM_TOLERANCE = 0.015
ON_FOOTPRINT_MARGIN = 0.01


def get_object(state: WorldState, name: str) -> ObjectState:
    """The object ``name`` of ``state``; a ``KeyError`` naming the objects there if it has none."""
    try:
        return state.objects[name]
    except KeyError:
        raise KeyError(
            f"the WorldState has no object {name!r} (it has {sorted(state.objects)}); "
            "the scene must contain every object of the task"
        ) from None


def at_rest(obj: ObjectState) -> bool:
    """True when the object's linear speed is below :data:`REST_SPEED`."""
    return float(np.linalg.norm(obj.vel)) < REST_SPEED


def extent_along(obj: ObjectState, axis_rotation: np.ndarray) -> float:
    """Half extent of ``obj``'s bounding box along the z axis of a frame with rotation ``axis_rotation``."""
    relative = axis_rotation.T @ obj.rotation
    return float(np.abs(relative[2]) @ np.asarray(obj.half_size, dtype=float))


def _in_opening(p: np.ndarray, container: ObjectState) -> bool:
    """True when the container-frame point ``p`` lies inside the container's opening (xy)."""
    c = container.container
    assert c is not None
    if c.inner_radius is not None:
        return math.hypot(float(p[0]), float(p[1])) < c.inner_radius
    if c.inner_half_xy is not None:
        return abs(float(p[0])) < c.inner_half_xy[0] and abs(float(p[1])) < c.inner_half_xy[1]
    return False


def inside(obj: ObjectState, container: ObjectState, rim_tolerance: float = CONTAINER_RIM_TOLERANCE) -> bool:
    """True when ``obj`` is inside ``container`` (pure geometry, no contacts or speeds).

    In the container's frame: the object's centre is inside the opening
    (``inner_radius`` or ``inner_half_xy``), not below the floor (beyond
    :data:`CONTAINER_FLOOR_TOLERANCE`), and its lowest point is below the rim
    (+ ``rim_tolerance``). A container tipped more than
    :data:`CONTAINER_MAX_TILT` holds nothing; a non-container holds nothing.
    """
    c = container.container
    if c is None or obj.name == container.name or container.tilt > CONTAINER_MAX_TILT:
        return False
    rotation = container.rotation
    p = rotation.T @ (np.asarray(obj.pos, dtype=float) - np.asarray(container.pos, dtype=float))
    if not _in_opening(p, container):
        return False
    if p[2] < c.floor_z - CONTAINER_FLOOR_TOLERANCE:
        return False
    lowest = p[2] - extent_along(obj, rotation)
    return bool(lowest < c.floor_z + c.wall_height + rim_tolerance)


def in_any_container(state: WorldState, name: str) -> bool:
    """True when object ``name`` is inside any container of the state."""
    obj = get_object(state, name)
    return any(inside(obj, other) for other in state.objects.values() if other.container is not None)


def on_top_of(obj: ObjectState, target: ObjectState) -> bool:
    """True when ``obj``'s centre is over ``target``'s footprint and above its centre (geometry only)."""
    p = target.rotation.T @ (np.asarray(obj.pos, dtype=float) - np.asarray(target.pos, dtype=float))
    hx, hy = float(target.half_size[0]), float(target.half_size[1])
    over_footprint = abs(p[0]) < hx + ON_FOOTPRINT_MARGIN and abs(p[1]) < hy + ON_FOOTPRINT_MARGIN
    return bool(over_footprint and obj.pos[2] > target.pos[2])


__all__ = ["at_rest", "extent_along", "get_object", "in_any_container", "inside", "on_top_of"]
