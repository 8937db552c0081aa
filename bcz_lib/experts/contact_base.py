"""The common core of the contact-skill experts (chapter 2; paper §4, App. B).

The experts of the contact-rich skills (:mod:`bcz_lib.experts.contact`: push,
drag, knock over, stand upright, wipe, circle) share this module:
:class:`ContactExpert`, a state machine over ``self.phase`` with the operator's
style (:class:`~bcz_lib.experts.base.Expert`), moves that keep the operator's
path noise out of z in contact, and a reusable top-down grasp
(:meth:`ContactExpert.grasp_step`: above -> descend -> close -> lift) that
re-plans from the live pose; and the geometry they plan with, read off the
:class:`~bcz_lib.world_state.WorldState`: footprints, extents, the clearest
direction to move an object in (:func:`clear_direction`), the grasp of a tool
(:func:`grasp_pose`) and the hand turns that point the fingers.
"""

from __future__ import annotations

import math

import numpy as np

from bcz_lib.experts.base import Expert
from bcz_lib.operators import Operator
from bcz_lib.sim.controller import MAX_DAA, MAX_DXYZ, rotation_error
from bcz_lib.sim.objects import object_spec
from bcz_lib.tasks import Task
from bcz_lib.world_state import ObjectState, WorldState

OPEN, CLOSED = 0.0, 1.0
EMPTY_CLOSURE = 0.97  # measured closure at or above which the fingers hold nothing between them
RESUME_YAW = 0.2  # radians: a resumed grasp descends or closes only with the fingers this near the grasp's yaw
# (the approach turns them to within 0.1 before descending; the margin keeps a resumed descent going)
#: Grip-site orientation pointing down with the finger axis along world +y rotated by -pi/2 (home pose).
DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
REACH_X = (0.30, 0.74)  # where pushed/dragged objects may be sent (metres, world x)
REACH_Y = (-0.36, 0.36)
MIN_GRIP_Z = 0.019  # lowest grip-site height: the fingertips reach 1.6 cm below the grip site
HAND_REACH = 0.78  # metres from the robot's base (world origin): the hand works comfortably within it on the table
BOTTLE_GRASP_ALONG = 0.03  # where the lying bottle is grasped: metres from its bbox centre towards the cap
SAFE_Z = 0.30  # free-flight height above everything (the upright bottle is 0.2 m tall)


# --------------------------------------------------------------------------- #
# Geometry helpers
# --------------------------------------------------------------------------- #


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _cap(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` scaled to length 1 (a horizontal ``v`` of length 0: +x)."""
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else np.array([1.0, 0.0])


def footprint_radius(obj: ObjectState) -> float:
    """Radius of the object's footprint on the table (its xy bounding circle, current pose)."""
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * obj.half_size
    world = corners @ obj.rotation.T
    return float(np.max(np.linalg.norm(world[:, :2], axis=1)))


def extent_along(obj: ObjectState, direction: np.ndarray) -> float:
    """Half extent of the object's bounding box along a horizontal world direction."""
    d = np.r_[np.asarray(direction, float)[:2], 0.0]
    return float(np.abs(obj.rotation.T @ d) @ obj.half_size)


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from point ``p`` to the segment ``a``-``b``."""
    ab = b - a
    t = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def clear_direction(state: WorldState, name: str, length: float, *, behind: float = 0.0,
                    n: int = 16, rng: np.random.Generator | None = None, lead: float = 0.0) -> np.ndarray:
    """The horizontal unit direction (of ``n``) in which object ``name`` can travel ``length`` most freely.

    Scores each direction by the smallest clearance between the swept segment
    (from ``behind`` metres behind the object to ``length`` ahead) and every
    other object; directions that leave the reachable table area lose. A
    seeded ``rng`` rotates the candidate set (operators differ a little).
    ``lead``: how far ahead of the object's centre the hand works (pushing a
    container from inside): the hand's end point must stay within reach too.
    """
    obj = state.objects[name]
    p0, r0 = obj.pos[:2], footprint_radius(obj)
    offset = float(rng.uniform(0, 2 * math.pi / n)) if rng is not None else 0.0
    best, best_score = np.array([1.0, 0.0]), -np.inf
    for k in range(n):
        a = offset + 2 * math.pi * k / n
        d = np.array([math.cos(a), math.sin(a)])
        end = p0 + d * length
        start = p0 - d * behind
        score = 1.0
        for other in state.objects.values():
            if other.name == name:
                continue
            gap = segment_distance(other.pos[:2], start, end) - r0 - footprint_radius(other)
            score = min(score, gap)
        out = max(REACH_X[0] - end[0], end[0] - REACH_X[1], REACH_Y[0] - end[1], end[1] - REACH_Y[1], 0.0)
        if lead:
            hand = end + d * lead
            out = max(out, hand[0] - REACH_X[1], float(np.linalg.norm(hand)) - HAND_REACH)
        score -= 5.0 * out
        if score > best_score:
            best, best_score = d, score
    return best


def finger_yaw(env) -> float:  # noqa: ANN001 - a BCZEnv
    """Yaw (world) of the axis joining the two fingers."""
    axis = env.data.site_xmat[env.scene.grip_site].reshape(3, 3)[:, 1]
    return math.atan2(axis[1], axis[0])


def yaw_error(env, yaw: float) -> float:  # noqa: ANN001
    """How far (radians, 0 .. pi/2) the finger axis is from ``yaw``, as a line (``yaw + pi`` is the same grip)."""
    return abs((yaw - finger_yaw(env) + math.pi / 2) % math.pi - math.pi / 2)


def down_rotation(yaw: float) -> np.ndarray:
    """The grip-site orientation pointing down with the finger axis at ``yaw``."""
    return _rz(yaw + math.pi / 2) @ DOWN


def orient_action(env, target: np.ndarray, limit: float = 0.8 * MAX_DAA) -> np.ndarray:  # noqa: ANN001
    """Axis-angle delta (world, capped at ``limit``) turning the hand towards rotation ``target``."""
    current = env.data.site_xmat[env.scene.grip_site].reshape(3, 3)
    return _cap(rotation_error(target, current), limit)


def yaw_action(env, yaw: float, limit: float = 0.8 * MAX_DAA) -> np.ndarray:  # noqa: ANN001
    """Axis-angle delta towards pointing down with fingers at ``yaw`` (or ``yaw + pi``, whichever is nearer)."""
    cur = finger_yaw(env)
    diff = (yaw - cur + math.pi / 2) % math.pi - math.pi / 2  # the finger axis is a line: mod pi
    return orient_action(env, down_rotation(cur + diff), limit)


def grasp_pose(obj: ObjectState) -> tuple[np.ndarray, float]:
    """World grasp point and finger-axis yaw for a top-down grasp of ``obj`` (its narrow side)."""
    rot = obj.rotation
    spec = object_spec(obj.name)
    if obj.name == "bottle":  # lying: across the body, 3 cm from the bbox centre towards the cap
        u = rot[:, 2]
        point = obj.pos + BOTTLE_GRASP_ALONG * u
        across = np.cross([0.0, 0.0, 1.0], u)
        return point, math.atan2(across[1], across[0])
    local = np.zeros(3)
    if obj.name == "brush":  # the head (bristles + back), not the thin handle
        local = np.array([spec.geoms[1].pos[0], 0.0, 0.0])
    elif obj.name == "banana":  # the middle of the arc
        local = np.array([0.0, spec.geoms[1].pos[1] + (spec.geoms[2].pos[1] - spec.geoms[1].pos[1]) / 2, 0.0])
    h = obj.half_size
    axis_local = np.array([0.0, 1.0, 0.0]) if h[1] <= h[0] else np.array([1.0, 0.0, 0.0])
    axis = rot @ axis_local
    return obj.pos + rot @ local, math.atan2(axis[1], axis[0])


# --------------------------------------------------------------------------- #
# The shared core: a grasp sub-machine
# --------------------------------------------------------------------------- #


class ContactExpert(Expert):
    """Common helpers of the contact-skill experts (chapter 2; paper §4, App. B).

    Subclasses implement :meth:`plan` (what to do in the current phase) as a
    state machine over ``self.phase``; :meth:`act` adds the operator's
    hesitations. :meth:`grasp_step` is a reusable top-down grasp
    (above -> descend -> close -> lift) that re-plans from the live pose.
    """

    def __init__(self, task: Task, operator: Operator, seed: int = 0) -> None:
        super().__init__(task, operator, seed)
        self.phase = "start"
        self.phase_steps = 0
        self.gripper = OPEN
        self.grasp_offset = np.zeros(2)

    def reset(self, env) -> None:  # noqa: ANN001
        super().reset(env)
        self.phase, self.phase_steps, self.gripper = "start", 0, OPEN
        self.grasp_offset = self.rng.normal(0.0, self.operator.grasp_offset, 2) if self.operator.grasp_offset else np.zeros(2)
        self.setup(env)

    def setup(self, env) -> None:  # noqa: ANN001
        """Per-episode planning after reset (subclasses)."""

    #: whether :meth:`infer_phase` is written for this skill (the oracle labels only skills that can resume)
    can_resume = False

    def resume(self, env) -> None:  # noqa: ANN001 - a BCZEnv
        """Re-enter the state machine from the current world state (chapter 3's oracle; App. C).

        The episode's plan, made by :meth:`setup` at the reset (which way to push, where the
        goal is), is kept, as a teleoperator remembers the task; the phase and its timers
        are forgotten and the phase is read off the scene (:meth:`infer_phase`), so the same
        state always gets the same next action.
        """
        self.rng = np.random.default_rng(self.seed)
        self._pause_left = 0
        self.gripper = CLOSED if self.closure(env) > 0.5 else OPEN
        self.goto(self.infer_phase(env, env.world_state()))

    def infer_phase(self, env, state: WorldState) -> str:  # noqa: ANN001
        """The phase the current state is in (subclasses that can resume)."""
        raise NotImplementedError(f"{type(self).__name__} cannot resume from a state yet")

    def goto(self, phase: str) -> None:
        """Enter ``phase``."""
        self.phase, self.phase_steps = phase, 0

    def act(self, env) -> np.ndarray:  # noqa: ANN001
        state = env.world_state()
        if self.hesitating():
            return self.still(self.gripper)
        action = self.plan(env, state)
        self.phase_steps += 1
        self.gripper = float(action[6])
        return action

    def plan(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        """The action of the current phase (subclasses)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ moves
    def move(self, env, goal: np.ndarray, gripper: float, *, speed: float | None = None,  # noqa: ANN001
             rotation: np.ndarray | None = None, flat: bool = False) -> np.ndarray:
        """:meth:`Expert.toward`; ``flat`` keeps the operator's path noise out of z.

        In contact (pushing a wall, sliding on the table) vertical jitter of
        the fingers would lift the object through friction, so contact
        phases move ``flat``: the noise stays horizontal.
        """
        action = self.toward(env, goal, gripper, speed=speed, rotation=rotation)
        # Steer the controller's *target* (not the lagging measured pose) onto the goal, so
        # that fine approaches (grasp heights, light presses) do not overshoot.
        target = env.controller.target_pos
        if np.linalg.norm(target - self.grip_pos(env)) < 0.03:
            limit = (self.operator.speed if speed is None else speed) * MAX_DXYZ
            step = _cap(np.asarray(goal, float) - target, limit)
            noise = action[:3] - _cap(np.asarray(goal, float) - self.grip_pos(env), limit)
            action[:3] = step + (noise * np.array([1.0, 1.0, 0.0]) if flat else noise)
        return action

    def slow(self, fraction: float) -> float:
        """A speed for careful phases: ``fraction`` of full speed, never above the operator's own."""
        return min(self.operator.speed, fraction)

    def near(self, env, goal: np.ndarray, tol: float = 0.01) -> bool:  # noqa: ANN001
        return float(np.linalg.norm(self.grip_pos(env) - np.asarray(goal))) < tol

    def closure(self, env) -> float:  # noqa: ANN001
        """Measured gripper closure (1 = fully closed)."""
        return 1.0 - float(env.data.qpos[env.scene.finger_qpos].sum()) / 0.08

    def holding(self, env, state: WorldState, name: str) -> bool:  # noqa: ANN001
        """The fingers are closed on ``name`` and it sits between them."""
        obj = state.objects[name]
        point, _ = grasp_pose(obj)
        return (state.touching(name, "gripper") and self.closure(env) < EMPTY_CLOSURE
                and float(np.linalg.norm(point[:2] - self.grip_pos(env)[:2])) < 0.05)

    def _grasp_geometry(self, state: WorldState, name: str,
                        above_bottom: float | None = None) -> tuple[np.ndarray, float, float, float]:
        """(grasp point, finger yaw, grip height, the object's top) of the top-down grasp of ``name`` now."""
        obj = state.objects[name]
        point, yaw = grasp_pose(obj)
        point = point.copy()
        point[:2] += self.grasp_offset
        grip_z = max(float(point[2]), MIN_GRIP_Z)
        if above_bottom is not None:  # tools: high enough that the tool's bottom sticks out below the fingers
            grip_z = max(float(obj.pos[2] - footprint_z(obj)) + above_bottom, MIN_GRIP_Z)
        return point, yaw, grip_z, float(obj.pos[2] + footprint_z(obj))

    def infer_grasp_phase(self, env, state: WorldState, name: str, *, lift: float,  # noqa: ANN001
                          above_bottom: float | None = None) -> str:
        """The sub-phase of :meth:`grasp_step` the scene shows (for :meth:`resume`): ``lift`` when the
        object is held (to ``lift`` above the table: the recorder's target, fixed when it closed, is
        not remembered); ``above`` when the hand is closed on nothing (open it and approach again: a
        "close" there would hold the empty fist still for ever, as the resumed expert's close count
        starts at 0 at every state); ``close`` with the hand at the grasp point, ``descend`` right
        above it, both with the fingers turned to the grasp (within :data:`RESUME_YAW`); else ``above``."""
        point, yaw, grip_z, _ = self._grasp_geometry(state, name, above_bottom)
        pos = self.grip_pos(env)
        self.close_steps = 0
        if self.holding(env, state, name):  # lift until its bottom is ``lift`` above the table, as from rest
            obj = state.objects[name]
            self.lift_z = float(pos[2]) + state.table_height + lift - float(obj.pos[2] - footprint_z(obj))
            return "lift"
        if self.closure(env) >= EMPTY_CLOSURE:
            return "above"
        xy = float(np.linalg.norm(pos[:2] - point[:2]))
        turned = yaw_error(env, yaw) < RESUME_YAW
        if xy < 0.01 and abs(pos[2] - grip_z) < 0.006 and turned:
            return "close"
        if xy < 0.012 and pos[2] > grip_z and turned:
            return "descend"
        return "above"

    def grasp_step(self, env, state: WorldState, name: str, *, lift: float,  # noqa: ANN001
                   above_bottom: float | None = None) -> np.ndarray | None:
        """One step of the top-down grasp of ``name``; ``None`` once it is held ``lift`` metres up.

        Uses ``self.grasp_phase`` ("above", "descend", "close", "lift"); starts
        over from "above" when the object moved away from the fingers.
        """
        obj = state.objects[name]
        point, yaw, grip_z, top = self._grasp_geometry(state, name, above_bottom)
        phase = getattr(self, "grasp_phase", "above")
        pos = self.grip_pos(env)
        if phase == "above":
            goal = np.r_[point[:2], top + self.operator.approach_height]
            act = self.move(env, goal, OPEN, rotation=yaw_action(env, yaw))
            yaw_err = yaw_error(env, yaw)
            # wide objects (the 6 cm towel in the 8 cm hand) need the fingers centred more precisely
            tol = float(np.clip((0.08 - 2 * extent_along(obj, self.finger_axis(env))) / 2 - 0.003, 0.005, 0.012))
            if np.linalg.norm(pos[:2] - point[:2]) < tol and abs(pos[2] - goal[2]) < 0.03 and yaw_err < 0.1:
                self.grasp_phase = "descend"
            return act
        if phase == "descend":
            goal = np.r_[point[:2], grip_z]
            # a fingertip (1.6 cm below the grip site) landed on top of it, rather than beside it
            blocked = state.touching(name, "gripper") and pos[2] - 0.016 > top - 0.01
            if np.linalg.norm(pos[:2] - point[:2]) > 0.03 or blocked:  # it moved, or a finger is on top: again
                self.grasp_phase = "above"
            elif abs(pos[2] - grip_z) < 0.006:
                self.grasp_phase, self.close_steps = "close", 0
            return self.move(env, goal, OPEN, speed=self.slow(0.6), rotation=yaw_action(env, yaw))
        if phase == "close":
            self.close_steps = getattr(self, "close_steps", 0) + 1
            if self.close_steps >= 4:
                if self.holding(env, state, name):
                    self.grasp_phase, self.lift_z = "lift", grip_z + lift
                else:
                    self.grasp_phase = "above"
                    return self.still(OPEN)
            return self.still(CLOSED)
        # lift
        if not self.holding(env, state, name):
            self.grasp_phase = "above"
            return self.still(OPEN)
        goal = np.r_[pos[:2], self.lift_z]
        if abs(pos[2] - self.lift_z) < 0.008:
            return None
        return self.move(env, goal, CLOSED, speed=self.slow(0.6))


def footprint_z(obj: ObjectState) -> float:
    """Half height of the object's bounding box in the world (current pose)."""
    return float(np.abs(obj.rotation[2]) @ obj.half_size)


def container_inner(obj: ObjectState) -> float:
    """Free inner half-width of a container along its narrow axis (radius for bowls)."""
    c = obj.container
    assert c is not None
    return float(c.inner_radius if c.inner_radius is not None else min(c.inner_half_xy))


def container_lead(obj: ObjectState) -> float:
    """How far ahead of a container's centre the fingers push it from inside (its largest inner extent)."""
    c = obj.container
    assert c is not None
    return float(c.inner_radius if c.inner_radius is not None else max(c.inner_half_xy)) - 0.03


__all__ = ["BOTTLE_GRASP_ALONG", "CLOSED", "ContactExpert", "HAND_REACH", "MIN_GRIP_Z", "OPEN", "REACH_X", "REACH_Y",
           "SAFE_Z", "clear_direction", "container_inner", "container_lead", "down_rotation", "extent_along",
           "finger_yaw", "footprint_radius", "footprint_z", "grasp_pose", "orient_action", "segment_distance", "unit",
           "yaw_action"]
