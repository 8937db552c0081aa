"""Where the hand closes on an object: shape geometry and grasp plans (chapter 2; paper §4, App. B).

The pick experts (:mod:`bcz_lib.experts.pick`) grasp as a teleoperator would,
from the object's live pose (:class:`~bcz_lib.world_state.WorldState`). How an
object is grasped depends on its shape (:func:`grasp_plan`):

* small objects (eraser, sponges, towel, pepper, apple, grapes, bottle): top
  down at their centre of mass, the fingers across the narrow side;
* long objects (banana, fork, brush): at the centre of mass, across the short axis;
* wide round containers (bowls, cups): by the wall, the hand turned (yaw, via
  the axis-angle action) so that one finger goes inside and one outside; the
  wall point is chosen clear of neighbours, nearest the robot, away from the
  ceramic cup's handle.

A :class:`GraspPlan` is kept in the object's frame, so it follows the object as
it moves. The geometry beside it (heights, footprints, horizontal clearances,
the tallest obstacle along a path) is what the pick machine also plans its free
motion with; the hand's dimensions are the constants below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bcz_lib.experts.base import MAX_OPENING, yaw_for_axis
from bcz_lib.sim.objects import WALL
from bcz_lib.world_state import ObjectState, WorldState

FINGERTIP_BELOW_GRIP = 0.016  # the fingertips end 1.6 cm below the grip site
FINGER_REACH = 0.075  # the palm is this far above the grip site's lowest useful height (finger length)
FINGER_HALF_THICKNESS = 0.011  # half the thickness of a finger along the closing axis
GRIP_MIN_Z = 0.0175  # lowest grip-site height over the table: fingertips 1.5 mm above it
RIM_GRIP_DEPTH = 0.025  # rim grasps hold the wall this far below the rim (the fingertips 4 cm below it)
PALM_ABOVE_GRIP = 0.067  # the palm's underside is this far above the grip site
MIN_REACH = 0.34  # grasp points nearer the robot's base than this are hard to reach low down
#: Round containers are grasped by the wall; the tray is only ever a target.
RIM_GRASPED = ("ceramic cup", "ceramic bowl", "purple bowl", "red bowl", "metal cup", "plastic cup", "paper cup")




def _xy(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, float)[:2]


def lowest_z(obj: ObjectState) -> float:
    """World height of the lowest point of ``obj``'s bounding box."""
    return float(obj.pos[2] - np.abs(obj.rotation[2]) @ obj.half_size)


def top_z(obj: ObjectState) -> float:
    """World height of the highest point of ``obj``'s bounding box."""
    return float(obj.pos[2] + np.abs(obj.rotation[2]) @ obj.half_size)


def footprint_radius(obj: ObjectState) -> float:
    """Radius of a disc that covers ``obj``'s bounding box seen from above."""
    r = obj.rotation
    hx = float(np.abs(r[0]) @ obj.half_size)
    hy = float(np.abs(r[1]) @ obj.half_size)
    return math.hypot(hx, hy)


def xy_distance_to(obj: ObjectState, point: np.ndarray) -> float:
    """Horizontal distance from ``point`` to ``obj``'s bounding box (0 inside); for round
    containers, to the disc of the rim."""
    d = _xy(point) - _xy(obj.pos)
    if obj.container is not None and obj.container.inner_radius is not None:
        return max(0.0, float(np.linalg.norm(d)) - (obj.container.inner_radius + WALL))
    axes = obj.rotation[:2, :2]  # columns: the object's x and y axes, projected
    local = axes.T @ d
    excess = np.maximum(np.abs(local) - obj.half_size[:2], 0.0)
    return float(np.linalg.norm(excess))


def clearance(state: WorldState, point: np.ndarray, exclude: tuple[str, ...] = (), min_top: float = -1.0) -> float:
    """Horizontal distance from ``point`` to the nearest object not in ``exclude`` whose top is
    above ``min_top`` (capped at 1 m)."""
    gaps = [xy_distance_to(o, point) for n, o in state.objects.items() if n not in exclude and top_z(o) > min_top]
    return min(gaps, default=1.0)


def palm_clearance(state: WorldState, grip: np.ndarray, axis: np.ndarray, exclude: tuple[str, ...] = ()) -> float:
    """Clearance of the hand's palm (10 cm each side along the finger axis, 6.7 cm above the grip
    point) from the objects tall enough to reach it."""
    points = [np.asarray(grip, float) + s * np.r_[axis[:2], 0.0] for s in (-0.1, -0.05, 0.05, 0.1)]
    return min(clearance(state, q, exclude, min_top=float(grip[2]) + PALM_ABOVE_GRIP - 0.01) for q in points)


def obstacle_top(state: WorldState, a: np.ndarray, b: np.ndarray, radius: float,
                 exclude: tuple[str, ...] = ()) -> float:
    """Highest top of the objects within ``radius`` (plus their own size) of the xy segment ``a``-``b``."""
    a2, b2 = _xy(a), _xy(b)
    ab = b2 - a2
    length2 = float(ab @ ab)
    top = state.table_height
    for name, o in state.objects.items():
        if name in exclude:
            continue
        p = _xy(o.pos)
        t = 0.0 if length2 < 1e-9 else float(np.clip((p - a2) @ ab / length2, 0.0, 1.0))
        if np.linalg.norm(p - (a2 + t * ab)) < radius + footprint_radius(o):
            top = max(top, top_z(o))
    return top


def local_to_world(obj: ObjectState, local: np.ndarray) -> np.ndarray:
    return np.asarray(obj.pos, float) + obj.rotation @ local


@dataclass
class GraspPlan:
    """Where and how to close the fingers on an object (world frame, recomputed every step)."""

    point: np.ndarray  # grip-site position at closing
    axis: np.ndarray  # horizontal unit vector the fingers close along
    opening: float  # finger opening before closing, metres
    local: np.ndarray  # ``point`` in the object's frame (to re-plan as the object moves)
    local_axis: np.ndarray  # ``axis`` in the object's frame

    @property
    def yaw(self) -> float:
        """The hand's yaw for this grasp (see :func:`~bcz_lib.experts.base.yaw_for_axis`)."""
        return yaw_for_axis(self.axis)

    def follow(self, obj: ObjectState) -> "GraspPlan":
        """The same grasp on the object's current pose."""
        axis = obj.rotation @ self.local_axis
        axis = np.r_[axis[:2], 0.0]
        axis /= np.linalg.norm(axis) or 1.0
        return GraspPlan(local_to_world(obj, self.local), axis, self.opening, self.local, self.local_axis)


def _plan_from(obj: ObjectState, point: np.ndarray, axis: np.ndarray, opening: float) -> GraspPlan:
    rot = obj.rotation
    return GraspPlan(point, axis, opening, rot.T @ (point - np.asarray(obj.pos, float)), rot.T @ axis)


def width_along(obj: ObjectState, axis: np.ndarray) -> float:
    """Width of ``obj``'s bounding box along the horizontal ``axis``."""
    return 2.0 * float(np.abs(obj.rotation.T @ axis) @ obj.half_size)


def grasp_plan(state: WorldState, name: str, com: np.ndarray, offset: np.ndarray,
               table_height: float = 0.0) -> GraspPlan:
    """How to grasp object ``name`` (see the module docstring).

    ``com``: the object's world centre of mass; ``offset``: a small random
    horizontal displacement of the grasp point (the operator's imprecision).
    """
    obj = state.objects[name]
    exclude = (name,)
    if name in RIM_GRASPED and obj.container is not None:
        return _rim_plan(state, obj, offset)
    rot = obj.rotation
    candidates = []
    for k in range(6):  # horizontal axes: the object's own x and y, and diagonals for round things
        phi = k * math.pi / 6
        local = np.array([math.cos(phi), math.sin(phi), 0.0])
        axis = rot @ local
        axis = np.r_[axis[:2], 0.0]
        axis /= np.linalg.norm(axis) or 1.0
        width = width_along(obj, axis)
        if width > MAX_OPENING - 0.008:
            continue
        candidates.append((axis, width))
    if not candidates:  # nothing narrow enough: squeeze the narrowest side
        axis = rot @ np.array([0.0, 1.0, 0.0])
        axis = np.r_[axis[:2], 0.0] / (np.linalg.norm(axis[:2]) or 1.0)
        candidates = [(axis, width_along(obj, axis))]
    centre = np.asarray(com, float).copy()
    centre[:2] += offset
    best, best_score = None, -np.inf
    narrowest = min(w for _, w in candidates)
    for axis, width in candidates:
        opening = min(MAX_OPENING, width + 0.03)
        reach = opening / 2 + FINGER_HALF_THICKNESS
        gap = min(clearance(state, centre + s * reach * axis, exclude) for s in (-1.0, 1.0))
        gap = min(gap, palm_clearance(state, np.r_[centre[:2], float(com[2])], axis, exclude) + 0.01)
        score = min(gap, 0.03) - 0.5 * (width - narrowest) - 0.002 * abs(yaw_for_axis(axis))
        if score > best_score:
            best, best_score = (axis, opening), score
    axis, opening = best
    top = top_z(obj)
    z = max(table_height + GRIP_MIN_Z, top - FINGER_REACH, min(float(com[2]), table_height + 0.035))
    z = min(z, max(top - 0.005, table_height + GRIP_MIN_Z))
    point = np.array([centre[0], centre[1], z])
    return _plan_from(obj, point, axis, opening)


def _rim_plan(state: WorldState, obj: ObjectState, offset: np.ndarray) -> GraspPlan:
    """Grasp a bowl or cup by its wall, fingers straddling it along the radius."""
    c = obj.container
    r_mid = c.inner_radius + WALL / 2
    rim = float(obj.pos[2] + c.floor_z + c.wall_height)
    centre = _xy(obj.pos)
    to_robot = math.atan2(-centre[1], -centre[0])
    handle = obj.rotation[:2, 0]  # the ceramic cup's handle points along its local +x
    opening = WALL + 0.03
    best, best_score = None, -np.inf
    for k in range(16):
        theta = to_robot + k * math.pi / 8
        radial = np.array([math.cos(theta), math.sin(theta), 0.0])
        if obj.name == "ceramic cup" and float(radial[:2] @ handle) > math.cos(math.radians(65)):
            continue
        outer = np.r_[centre + (r_mid + opening / 2 + FINGER_HALF_THICKNESS) * radial[:2], 0.0]
        gap = clearance(state, outer, (obj.name,))
        reach = float(np.linalg.norm(centre + r_mid * radial[:2]))  # from the robot's base
        score = min(gap, 0.035) + 0.01 * math.cos(theta - to_robot) - 0.5 * max(0.0, MIN_REACH - reach)
        if score > best_score:
            best, best_score = radial, score
    radial = best
    tangent = np.array([-radial[1], radial[0], 0.0])
    floor = float(obj.pos[2] + c.floor_z)
    z = max(rim - RIM_GRIP_DEPTH, floor + FINGERTIP_BELOW_GRIP + 0.006)  # deep: a long lever against tipping
    point = np.r_[centre + r_mid * radial[:2], z] + float(offset[0]) * tangent
    return _plan_from(obj, point, radial, opening)


__all__ = ["FINGERTIP_BELOW_GRIP", "FINGER_HALF_THICKNESS", "FINGER_REACH", "GraspPlan", "clearance",
           "footprint_radius", "grasp_plan", "local_to_world", "lowest_z", "obstacle_top", "palm_clearance", "top_z",
           "width_along", "xy_distance_to"]
