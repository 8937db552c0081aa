"""Scripted experts for the contact-rich skills (chapter 2; paper §4, App. B).

The paper's operators demonstrated non-prehensile and tool-use tasks as well as
pick-and-place: pushing, dragging, knocking over, standing a bottle up, wiping
and circling. Each skill here is one small state machine, one class, that
re-reads the privileged simulator state every 10 Hz step (closed loop, as a
teleoperator watching the scene) and applies its
:class:`~bcz_lib.operators.Operator`'s style: speed, approach height, path
noise, hesitations and grasp offset (via :class:`~bcz_lib.experts.base.Expert`).

* :class:`PushExpert` -- "push X across the table": picks the clearest of 16
  directions; small objects are pushed from behind with the closed fingers,
  containers (bowls, tray) from *inside*, fingers against the far inner wall,
  so they cannot slip away sideways. Never grasps, never lifts.
* :class:`DragExpert` -- "drag X across the table": grasp, keep it 1 cm above
  the table, slide it 22 cm, re-grasp if it slips.
* :class:`KnockOverExpert` -- "knock X over": push with the fingertips high
  on the object's narrow side until it tips past 60 degrees.
* :class:`StandUprightExpert` -- "stand the bottle upright": grasp the lying
  bottle across its body (towards the cap, so the upright hand stays high),
  lift, turn it so its cap points 45 (or 90) degrees to one side of "away from
  the robot" (the side that leaves the wrist clear of the other objects),
  rotate it upright about the finger axis (closed loop on its tilt), lower it
  onto its base, release and back away along the hand's axis.
* :class:`WipeExpert` -- "wipe Y with X": grasp the tool, carry it over the
  target, lower it until it touches (the inner floor of a bowl or tray, or the
  table; a tool too long for a bowl, the brush, goes in head first with its
  handle over the rim and tilts onto rim and floor), open the fingers
  to the tool's width so it rests on the surface, and shove it back and forth
  along the finger axis within the target's free space.
* :class:`CircleExpert` -- "move the arm in a circular motion" (a 7 cm circle
  in the air) and "drag the ceramic bowl in a circle" (the closed fingers
  inside the bowl press its inner wall along a 5.5 cm circle).

All geometry comes from :class:`~bcz_lib.world_state.WorldState` and
:mod:`bcz_lib.sim.objects`; success is judged by :mod:`bcz_lib.success` only.
"""

from __future__ import annotations

import math

import numpy as np

from bcz_lib.experts.base import Expert, closure_for_opening
from bcz_lib.object_sets import TABLE_SURFACE
from bcz_lib.operators import Operator
from bcz_lib.sim.controller import MAX_DAA, MAX_DXYZ, rotation_error
from bcz_lib.sim.objects import object_spec
from bcz_lib.tasks import Task
from bcz_lib.world_state import ObjectState, WorldState

OPEN, CLOSED = 0.0, 1.0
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


def _axis_angle_mat(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.asarray(axis, float) / (np.linalg.norm(axis) or 1.0)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def _cap(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def _unit(v: np.ndarray) -> np.ndarray:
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


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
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
            gap = _segment_distance(other.pos[:2], start, end) - r0 - footprint_radius(other)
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
        return (state.touching(name, "gripper") and self.closure(env) < 0.97
                and float(np.linalg.norm(point[:2] - self.grip_pos(env)[:2])) < 0.05)

    def grasp_step(self, env, state: WorldState, name: str, *, lift: float,  # noqa: ANN001
                   above_bottom: float | None = None) -> np.ndarray | None:
        """One step of the top-down grasp of ``name``; ``None`` once it is held ``lift`` metres up.

        Uses ``self.grasp_phase`` ("above", "descend", "close", "lift"); starts
        over from "above" when the object moved away from the fingers.
        """
        obj = state.objects[name]
        point, yaw = grasp_pose(obj)
        point = point.copy()
        point[:2] += self.grasp_offset
        grip_z = max(float(point[2]), MIN_GRIP_Z)
        if above_bottom is not None:  # tools: high enough that the tool's bottom sticks out below the fingers
            grip_z = max(float(obj.pos[2] - footprint_z(obj)) + above_bottom, MIN_GRIP_Z)
        top = float(obj.pos[2] + footprint_z(obj))
        phase = getattr(self, "grasp_phase", "above")
        pos = self.grip_pos(env)
        if phase == "above":
            goal = np.r_[point[:2], top + self.operator.approach_height]
            act = self.move(env, goal, OPEN, rotation=yaw_action(env, yaw))
            yaw_err = abs((yaw - finger_yaw(env) + math.pi / 2) % math.pi - math.pi / 2)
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


def _container_inner(obj: ObjectState) -> float:
    """Free inner half-width of a container along its narrow axis (radius for bowls)."""
    c = obj.container
    assert c is not None
    return float(c.inner_radius if c.inner_radius is not None else min(c.inner_half_xy))


def _container_lead(obj: ObjectState) -> float:
    """How far ahead of a container's centre the fingers push it from inside (its largest inner extent)."""
    c = obj.container
    assert c is not None
    return float(c.inner_radius if c.inner_radius is not None else max(c.inner_half_xy)) - 0.03


# --------------------------------------------------------------------------- #
# push
# --------------------------------------------------------------------------- #


class PushExpert(ContactExpert):
    """push ("push X across the table", chapter 2; paper §4, App. B): slide it > 15 cm, never lifted or grasped.

    Phases: ``above`` (over the contact point, fingers closed) -> ``down`` ->
    ``push`` (closed loop: the fingers stay behind the object on the line to
    the goal; if the object escapes sideways, ``retreat`` up and start over).
    Containers are pushed from inside, against the inner wall ahead.
    """

    PUSH_LENGTH = 0.24
    PUSH_SPEED = 0.3  # fraction of the 5 cm/step limit: faster pushes make objects hop

    def setup(self, env) -> None:  # noqa: ANN001
        state = env.world_state()
        self.name = self.task.objects[0]
        obj = state.objects[self.name]
        self.inside = obj.container is not None
        lead = _container_lead(obj) if self.inside else 0.0
        self.direction = clear_direction(state, self.name, self.PUSH_LENGTH, behind=0.0 if self.inside else 0.08,
                                         rng=self.rng, lead=lead)
        self.goal = obj.pos[:2] + self.direction * self.PUSH_LENGTH
        # the inner floor's height at rest: a fixed pushing height (a tilting bowl must not drag the fingers up)
        self.floor0 = float(obj.pos[2] + obj.container.floor_z) if self.inside else 0.0
        self.backoff = 0.0
        self.goto("above")

    def contact_point(self, obj: ObjectState, d: np.ndarray) -> tuple[np.ndarray, float]:
        """Where the fingers go (xy) to push ``obj`` along ``d``, and their height."""
        if self.inside:
            inner = _container_inner(obj)
            c = obj.container
            along = inner - 0.03
            if c.inner_half_xy is not None:  # the tray: its inner half extent along d
                local = obj.rotation.T @ np.r_[d, 0.0]
                hx, hy = c.inner_half_xy
                along = min(hx / max(abs(local[0]), 1e-6), hy / max(abs(local[1]), 1e-6)) - 0.03
            return obj.pos[:2] + d * along, self.floor0 + 0.022
        r = extent_along(obj, d)
        return obj.pos[:2] - d * (r + 0.015 + self.backoff), MIN_GRIP_Z + 0.008

    def plan(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        obj = state.objects[self.name]
        to_goal = self.goal - obj.pos[:2]
        d = _unit(to_goal) if np.linalg.norm(to_goal) > 0.02 else self.direction
        point, z = self.contact_point(obj, d)
        pos = self.grip_pos(env)
        hover = float(obj.pos[2] + footprint_z(obj)) + self.operator.approach_height
        if self.phase == "above":
            goal = np.r_[point, hover]
            if np.linalg.norm(pos[:2] - point) < 0.012 and abs(pos[2] - hover) < 0.03:
                self.goto("down")
            return self.move(env, goal, CLOSED, rotation=yaw_action(env, math.atan2(d[1], d[0]) + math.pi / 2))
        if self.phase == "down":
            landed = not self.inside and state.touching(self.name, "gripper") and pos[2] > z + 0.01
            if landed:  # a finger came down on the object: approach again, further back
                self.backoff = min(self.backoff + 0.01, 0.03)
            if np.linalg.norm(pos[:2] - point) > 0.03 or landed:
                self.goto("retreat")
            elif abs(pos[2] - z) < 0.008:
                self.goto("push")
            return self.move(env, np.r_[point, z], CLOSED, speed=self.slow(0.7))
        if self.phase == "push":
            lateral = pos[:2] - point
            lateral -= d * float(lateral @ d)
            if np.linalg.norm(lateral) > (0.04 if self.inside else 0.025) or pos[2] > z + 0.03:
                self.goto("retreat")
            target = point + d * 0.04
            return self.move(env, np.r_[target, z], CLOSED, speed=self.slow(self.PUSH_SPEED), flat=True)
        # retreat: straight up, then approach again
        if pos[2] > hover - 0.01:
            self.goto("above")
        return self.move(env, np.r_[pos[:2], hover + 0.01], CLOSED)


# --------------------------------------------------------------------------- #
# drag
# --------------------------------------------------------------------------- #


class DragExpert(ContactExpert):
    """drag ("drag X across the table", chapter 2; paper §4, App. B): grasp it and slide it low.

    Phases: ``grasp`` (the shared grasp, lifting 1 cm) -> ``slide`` (22 cm in
    the clearest direction, 1 cm above the table); a slip sends it back to ``grasp``.
    """

    LENGTH = 0.22

    def setup(self, env) -> None:  # noqa: ANN001
        state = env.world_state()
        self.name = self.task.objects[0]
        self.grasp_phase = "above"
        self.direction = clear_direction(state, self.name, self.LENGTH, rng=self.rng)
        self.goal = state.objects[self.name].pos[:2] + self.direction * self.LENGTH
        self.goto("grasp")

    def plan(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        if self.phase == "grasp":
            act = self.grasp_step(env, state, self.name, lift=0.01)
            if act is not None:
                return act
            self.slide_z = self.grip_pos(env)[2]
            self.goto("slide")
        if not self.holding(env, state, self.name):
            self.grasp_phase = "above"
            self.goto("grasp")
            return self.still(OPEN)
        return self.move(env, np.r_[self.goal, self.slide_z], CLOSED, speed=self.slow(0.6))


# --------------------------------------------------------------------------- #
# knock over
# --------------------------------------------------------------------------- #


class KnockOverExpert(ContactExpert):
    """knock-over ("knock the X over", chapter 2; paper §4, App. B): push high on its narrow side.

    Phases: ``above`` (behind the object, closed fingers) -> ``down`` (the
    fingertips to 85% of its height, so only they touch: pushed lower, or
    with the whole finger, the squat eraser slides instead of tipping) ->
    ``push`` through it until it tips; ``retreat`` and start over if it slid
    away instead or a finger came down on top of it.
    """

    def setup(self, env) -> None:  # noqa: ANN001
        state = env.world_state()
        self.name = self.task.objects[0]
        obj = state.objects[self.name]
        h = obj.half_size
        narrow = obj.rotation[:2, 1] if h[1] <= h[0] else obj.rotation[:2, 0]
        narrow = _unit(narrow)
        height = 2 * footprint_z(obj)
        best = None
        for d in (narrow, -narrow):  # tip across the narrow side, towards the clearer one
            score = min([_segment_distance(o.pos[:2], obj.pos[:2] - d * 0.08, obj.pos[:2] + d * height)
                         - footprint_radius(o) for o in state.objects.values() if o.name != self.name] + [1.0])
            if best is None or score > best[0]:
                best = (score, d)
        self.direction = best[1]
        self.goto("above")

    FINGERTIP = 0.016  # the fingertips are this far below the grip site
    PUSH_AT = 0.85  # fraction of the object's height where the fingertips push
    BEHIND = 0.02  # gap between the object's face and the fingers' centre line when coming down

    def plan(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        obj = state.objects[self.name]
        d = self.direction
        height = 2 * footprint_z(obj)
        bottom = float(obj.pos[2] - footprint_z(obj))
        # only the fingertips touch, near the top: a push low on the side (or with the whole
        # finger) slides a squat block such as the eraser (3.2 cm wide, 3.4 cm tall) instead of tipping it
        z = bottom + self.PUSH_AT * height + self.FINGERTIP if obj.tilt < 0.3 else 0.02
        point = obj.pos[:2] - d * (extent_along(obj, d) + self.BEHIND)
        pos = self.grip_pos(env)
        hover = float(obj.pos[2] + footprint_z(obj)) + self.operator.approach_height
        yaw = math.atan2(d[1], d[0]) + math.pi / 2
        if self.phase == "above":
            if np.linalg.norm(pos[:2] - point) < 0.012 and abs(pos[2] - hover) < 0.03:
                self.goto("down")
            return self.move(env, np.r_[point, hover], CLOSED, rotation=yaw_action(env, yaw))
        if self.phase == "down":
            if state.touching(self.name, "gripper") and pos[2] > z + 0.01:  # landed on top: further back
                self.goto("retreat")
            elif abs(pos[2] - z) < 0.01:
                self.goto("push")
            return self.move(env, np.r_[point, z], CLOSED, speed=self.slow(0.7))
        if self.phase == "push":
            if self.phase_steps > 25 and obj.tilt < 0.2:
                self.goto("retreat")
            return self.move(env, np.r_[pos[:2] + d * 0.03, max(z, pos[2] - 0.01)], CLOSED, speed=self.slow(0.4))
        if pos[2] > hover - 0.01:
            self.goto("above")
        return self.move(env, np.r_[pos[:2] - d * 0.01, hover + 0.01], CLOSED)


# --------------------------------------------------------------------------- #
# stand upright
# --------------------------------------------------------------------------- #


class StandUprightExpert(ContactExpert):
    """stand-upright ("stand the bottle upright", chapter 2; paper §4, App. B).

    Phases: ``grasp`` (across the lying body, lift 20 cm) -> ``turn`` (about
    the vertical until the cap points 45 degrees to one side of "away from the
    robot": straight away, the wrist ran into joint 6's limit while raising;
    the side, or 90 degrees, is chosen so that the horizontal hand and forearm
    of the upright pose stay clear of the other objects; if joint 7 reaches its
    limit while turning, the best heading the other way round) -> ``raise``
    (rotate about the finger axis, closed loop on the bottle's tilt) ->
    ``lower`` (until the base touches the table) -> ``release`` ->
    ``back`` (along the hand's axis, away from the bottle) -> ``up``.
    A drop sends it back to ``grasp``.
    """

    LIFT = 0.2  # metres above the grasp height: room for the base to swing under the hand
    RAISE_RATE = 0.15  # radians per step about the finger axis
    #: cap headings tried (radians from "away from the robot"): straight out, the wrist runs into
    #: its joint limits while the cap comes up; 45 degrees to either side it does not
    TURN_CANDIDATES = (math.pi / 4, -math.pi / 4, math.pi / 2, -math.pi / 2)
    TURN_OFFSET: float | None = None  # fixed heading (experiments); None: the clearest candidate
    WRIST_REACH = (0.03, 0.30)  # where the wrist and forearm end up, behind the grip (on the base side), once upright
    UPRIGHT_ENOUGH = 0.3  # tilt at which to set it down: it settles onto its 3 cm-radius base

    def setup(self, env) -> None:  # noqa: ANN001
        self.name = self.task.objects[0]
        self.grasp_phase = "above"
        self.goto("grasp")

    def choose_turn(self, state: WorldState, grip: np.ndarray) -> float:
        """The cap heading (offset from "away from the robot") whose upright pose leaves the hand clearest.

        Once upright the hand is horizontal, its wrist behind the grip on the
        side the base pointed to: that stretch of table must be free of the
        other objects (a cup there blocks the hand on the way down).
        """
        out = math.atan2(grip[1], grip[0])
        self.turn_scores = {}
        for k, off in enumerate(self.TURN_CANDIDATES):
            w = -np.array([math.cos(out + off), math.sin(out + off)])  # from the grip to the wrist
            a, b = grip[:2] + w * self.WRIST_REACH[0], grip[:2] + w * self.WRIST_REACH[1]
            score = min([_segment_distance(o.pos[:2], a, b) - footprint_radius(o)
                         for o in state.objects.values() if o.name != self.name] + [0.15])
            self.turn_scores[off] = min(score, 0.15) - (0.03 if k >= 2 else 0.0)  # 45 degrees is kinder to the wrist
        return max(self.turn_scores, key=self.turn_scores.get)

    def wrist_at_limit(self, env) -> bool:  # noqa: ANN001
        """Joint 7 (the hand's yaw) is within 0.1 rad of a limit."""
        q = float(env.data.qpos[env.scene.arm_qpos[6]])
        lo, hi = env.scene.jnt_range[6]
        return min(q - lo, hi - q) < 0.1

    def plan(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        obj = state.objects[self.name]
        pos = self.grip_pos(env)
        u = obj.rotation[:, 2]  # base -> cap
        if self.phase == "grasp":
            act = self.grasp_step(env, state, self.name, lift=self.LIFT)
            if act is not None:
                return act
            self.hold_pos = self.grip_pos(env)
            self.turn_offset = self.choose_turn(state, self.hold_pos) if self.TURN_OFFSET is None else self.TURN_OFFSET
            self.goto("turn")
        if self.phase in ("turn", "raise", "lower") and not self.holding(env, state, self.name):
            self.grasp_phase = "above"
            self.goto("grasp")
            return self.still(OPEN)
        if self.phase == "turn":
            outward = _unit(self.hold_pos[:2])
            err = math.atan2(outward[1], outward[0]) + self.turn_offset - math.atan2(u[1], u[0])
            err = (err + math.pi) % (2 * math.pi) - math.pi
            if abs(err) < 0.08:
                self.goto("raise")
            elif self.wrist_at_limit(env) and self.phase_steps > 3 and getattr(self, "turn_scores", None):
                # the hand's yaw joint is at its limit: the best heading reached by turning the other way
                here = math.atan2(u[1], u[0]) - math.atan2(outward[1], outward[0])
                other = {off: sc for off, sc in self.turn_scores.items()
                         if ((off - here + math.pi) % (2 * math.pi) - math.pi) * err < 0}
                if other:
                    self.turn_offset = max(other, key=other.get)
                    self.turn_scores = {}  # once
                    self.phase_steps = 0
            return self.move(env, self.hold_pos, CLOSED, rotation=np.array([0.0, 0.0, float(np.clip(err, -0.2, 0.2))]))
        if self.phase == "raise":
            axis = np.cross(u, [0.0, 0.0, 1.0])
            angle = math.acos(float(np.clip(u[2], -1.0, 1.0)))
            if angle < self.UPRIGHT_ENOUGH:
                self.goto("lower")
            rot = _unit(axis[:2]) if np.linalg.norm(axis) < 1e-6 else axis / np.linalg.norm(axis)
            rot = np.r_[rot, 0.0][:3] if rot.shape == (2,) else rot
            return self.move(env, self.hold_pos, CLOSED, rotation=rot * min(angle, self.RAISE_RATE))
        if self.phase == "lower":
            bottom = float(obj.pos[2] - footprint_z(obj))
            if state.touching(self.name, "table") or bottom < 0.002:
                self.goto("release")
            goal = pos - np.array([0.0, 0.0, max(bottom, 0.0) + 0.004])
            return self.move(env, goal, CLOSED, speed=self.slow(0.25))
        if self.phase == "release":
            if self.phase_steps >= 4:
                self.back_from = pos.copy()
                self.goto("back")
            return self.still(OPEN)
        approach = env.data.site_xmat[env.scene.grip_site].reshape(3, 3)[:, 2]
        if self.phase == "back":
            away = self.back_from - approach * 0.10
            if self.near(env, away, 0.015):
                self.goto("up")
            return self.move(env, away, OPEN, speed=self.slow(0.5))
        return self.move(env, np.r_[pos[:2], SAFE_Z], OPEN, speed=self.slow(0.5))


# --------------------------------------------------------------------------- #
# wipe
# --------------------------------------------------------------------------- #


class WipeExpert(ContactExpert):
    """wipe ("wipe Y with X", chapter 2; paper §4, App. B): rub the held tool over the target.

    Phases: ``grasp`` (low on the tool, lift 5 cm) -> ``carry`` (above the
    wiping spot, turning the hand so the fingers line up with the stroke
    axis) -> ``press`` (down until the tool touches the target) -> ``stroke``
    (back and forth inside the target's free space; the path counts relative
    to the target). A slip sends it back to ``grasp``. In bowls too small for
    the tool (the brush) the held head goes inside with the handle over the
    rim; loosely held, the brush tilts onto the rim and the floor, and the head
    is stroked tangentially (:data:`TILT_IN_BOWL`; the handle slides along
    the rim). Stroking on the rim instead pivoted the brush off it.

    What makes it reliable in simulation (a position-servoed arm cannot press
    lightly, and MuJoCo's soft friction lets a pressed tool creep in the grasp):

    * Once the tool touches, the fingers *open to the tool's width + 1 mm*
      (:data:`SQUEEZE`): the tool rests on the surface under its own weight,
      always in contact, and the fingers only shove it back and forth.
      Strokes therefore run *along the finger axis* (the pads push it).
    * The hand height is closed loop on contact, not a depth: the tool's
      bottom is commanded :data:`PRESS` into the surface at first touch, 1 mm
      lower whenever contact is lost, never below :data:`FINGER_CLEARANCE`
      (fingertips on the surface would jam the stroke). A stroke also turns
      when the tool stops moving (blocked).
    * Inside a bowl the stroke length keeps the tool's corners off the wall
      (decided once per grasp); tilted, the fingers' outer faces off it.
    * A tool that dropped out of the loose fingers (it landed tilted in a
      container) makes the hand come down 2 mm a step to enclose it again.
    """

    PRESS = 0.002  # metres the tool's bottom is commanded into the surface at first touch
    FINGER_CLEARANCE = 0.021  # lowest grip height above the surface: fingertips ~5 mm clear of it
    SQUEEZE = -0.001  # finger opening while stroking: the tool's width + 1 mm (it rests on the surface)
    STROKE_SPEED = 0.25  # fraction of the 5 cm/step limit while stroking
    RIM_SPEED = 0.5  # on a bowl's rim (held firmly: a loosely held brush would pivot off the rim)
    GRASP_ABOVE_BOTTOM = 0.026  # grip height above the tool's bottom (fingertips 1 cm above it)
    TILT_IN_BOWL = True  # a tool too long for a bowl: head inside, tilted over the rim (False: on the rim)
    TILT_SPEED = 0.3  # stroking the tilted tool's head inside a bowl (short strokes: a little faster)
    FINGER_WIDTH = 0.012  # how far a finger's outer face is beyond its pad

    def setup(self, env) -> None:  # noqa: ANN001
        state = env.world_state()
        self.tool = self.task.objects[0]
        self.target = None if self.task.target in (None, TABLE_SURFACE) else self.task.target
        self.contact_name = "table" if self.target is None else self.target
        self.grasp_phase = "above"
        self.sign = 1.0
        self.press_z = None
        self.in_bowl = None
        tool = state.objects[self.tool]
        # low tools (the towel, 2 cm): the fingers hold its top 1.3 cm
        self.above_bottom = min(self.GRASP_ABOVE_BOTTOM, 2 * footprint_z(tool) + 0.003)
        if self.target is None:
            self.axis = clear_direction(state, self.tool, 0.08, behind=0.08, rng=self.rng)
        self.goto("grasp")

    def spot(self, env, state: WorldState) -> tuple[np.ndarray, np.ndarray, float, float]:  # noqa: ANN001
        """(centre xy of the strokes, stroke axis, stroke half-length, height of the surface)."""
        if self.target is None:
            return self.table_spot, self.axis, 0.05, 0.0
        tgt = state.objects[self.target]
        c = tgt.container
        assert c is not None
        floor = float(tgt.pos[2] + c.floor_z)
        grip = self.grip_pos(env)
        if c.inner_half_xy is not None:  # tray: along its long axis
            axis = _unit(tgt.rotation[:2, 0])
            reach = c.inner_half_xy[0] - self.tool_extent(state, axis, grip) - 0.015
            return tgt.pos[:2], axis, float(np.clip(reach, 0.01, 0.06)), floor
        # bowls: along the finger axis as it is (the tool's narrow side), inside if it fits
        yaw = finger_yaw(env)
        axis = np.array([math.cos(yaw), math.sin(yaw)])
        across = np.array([-axis[1], axis[0]])
        if self.in_bowl is None:  # decided once per grasp: do the tool's corners stay inside the wall?
            room = (c.inner_radius - 0.003) ** 2 - self.tool_extent(state, across, grip) ** 2
            self.half = math.sqrt(max(room, 0.0)) - self.tool_extent(state, axis, grip)
            self.in_bowl = self.half > 0.005
        if self.in_bowl:
            return tgt.pos[:2], axis, float(min(self.half, 0.03)), floor
        if self.TILT_IN_BOWL:
            # too long for the bowl (the brush): the head (held) goes inside, the handle sticks out over
            # the rim; the loosely held tool tilts onto the rim and the floor, and the head is rubbed
            # across the floor along the finger axis (tangential to the rim: the handle slides along it)
            reach = self.opening(env) / 2 + self.FINGER_WIDTH  # the fingers' outer faces along the axis
            half = float(np.clip(c.inner_radius - reach - 0.006, 0.008, 0.03))
            return tgt.pos[:2], axis, half, floor
        # the rim, where it runs parallel to the fingers: of the two such points the nearer one
        radial = across if across @ (grip[:2] - tgt.pos[:2]) >= 0 else -across
        return tgt.pos[:2] + radial * (c.inner_radius + 0.004), axis, 0.035, floor + c.wall_height

    def tool_extent(self, state: WorldState, axis: np.ndarray, grip: np.ndarray) -> float:
        """How far the tool reaches beyond the grip point along ±``axis`` (the larger side)."""
        return float(np.max(np.abs(self._tool_corners(state, grip) @ axis)))

    def tool_radius(self, state: WorldState, grip: np.ndarray) -> float:
        """How far the tool reaches from the grip point in any horizontal direction."""
        return float(np.max(np.linalg.norm(self._tool_corners(state, grip), axis=1)))

    def _tool_corners(self, state: WorldState, grip: np.ndarray) -> np.ndarray:
        tool = state.objects[self.tool]
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * tool.half_size
        return tool.pos[:2] + (corners @ tool.rotation.T)[:, :2] - grip[:2]

    def plan(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        pos = self.grip_pos(env)
        if self.phase == "grasp":
            act = self.grasp_step(env, state, self.tool, lift=0.05, above_bottom=self.above_bottom)
            if act is not None:
                return act
            self.table_spot = pos[:2].copy()
            self.in_bowl = None
            self.goto("carry")
        tool = state.objects[self.tool]
        # while stroking the hand only loosely encloses the tool: lost = no longer between the fingers
        lost = (float(np.linalg.norm(grasp_pose(tool)[0][:2] - pos[:2])) > 0.04 or tool.tilt > 0.5
                if self.phase == "stroke" else not self.holding(env, state, self.tool))
        if lost:
            self.grasp_phase = "above"
            self.press_z = None
            self.goto("grasp")
            return self.still(OPEN)
        centre, axis, half, surface = self.spot(env, state)
        align = yaw_action(env, math.atan2(axis[1], axis[0]))  # fingers along the stroke axis
        tool_below = float(pos[2] - (tool.pos[2] - footprint_z(tool)))  # grip height above the tool's bottom
        if self.phase == "carry":
            top = surface + 0.06
            if self.target is not None:
                tgt = state.objects[self.target]
                top = max(top, float(tgt.pos[2] + footprint_z(tgt)) + 0.03)
            goal = np.r_[centre, top + tool_below]
            if pos[2] < goal[2] - 0.02 and np.linalg.norm(pos[:2] - centre) > 0.03:
                goal = np.r_[pos[:2], goal[2]]  # rise first
            aligned = abs(axis @ self.finger_axis(env)[:2]) > 0.99
            if np.linalg.norm(pos[:2] - centre) < 0.015 and abs(pos[2] - goal[2]) < 0.02 and aligned:
                self.goto("press")
            return self.move(env, goal, CLOSED, rotation=align)
        lowest = surface + self.FINGER_CLEARANCE
        touching = state.touching(self.tool, self.contact_name)
        if self.phase == "press":  # down until the tool's bottom touches: then hold that height
            goal_z = max(surface + tool_below - self.PRESS, lowest)
            if touching or abs(pos[2] - goal_z) < 0.004:
                self.press_z = max(float(self.commanded(env)[2]) - self.PRESS, lowest)
                tilted = self.in_bowl is False and self.TILT_IN_BOWL
                if tilted:  # the handle touched the rim: on down until the head reaches the floor
                    self.press_z = max(goal_z, lowest)
                self.last_xy, self.stall = None, 0
                # from now on the tool rests on the surface, loosely enclosed by the fingers
                self.loose = (CLOSED if self.in_bowl is False and not tilted
                              else closure_for_opening(self.opening(env) - self.SQUEEZE))
                self.goto("stroke")
            return self.move(env, np.r_[centre, goal_z], CLOSED, speed=self.slow(0.3), rotation=align)
        # stroke: back and forth along the axis through the centre, pressing lightly
        if not touching:
            self.press_z = max(self.press_z - 0.001, lowest)
        if self.target is not None and not state.touching(self.tool, "gripper"):  # it dropped out of the loose fingers (landed tilted): lower
            self.press_z = max(self.press_z - 0.002, lowest)
        rel = tool.pos[:2] - (np.zeros(2) if self.target is None else state.objects[self.target].pos[:2])
        moved = np.inf if self.last_xy is None else float(np.linalg.norm(rel - self.last_xy))
        self.last_xy = rel
        self.stall = self.stall + 1 if moved < 0.001 else 0
        along = float((pos[:2] - centre) @ axis)
        if along * self.sign > half - min(0.004, half / 2) or self.stall >= 3:  # the end of a stroke, or blocked: turn
            self.sign, self.stall = -self.sign, 0
        target = centre + axis * (self.sign * (half + 0.01))
        lateral = (pos[:2] - centre) - axis * along
        target = target - 0.5 * lateral
        return self.move(env, np.r_[target, self.press_z], self.loose, speed=self.slow(self.STROKE_SPEED if self.in_bowl is not False else
                                                    self.TILT_SPEED if self.TILT_IN_BOWL else self.RIM_SPEED), flat=True,
                         rotation=align)


# --------------------------------------------------------------------------- #
# circle
# --------------------------------------------------------------------------- #


class CircleExpert(ContactExpert):
    """circle ("move the arm in a circular motion", "drag the ceramic bowl in a circle"; chapter 2; paper §4, App. B).

    Arm only: ``rise`` to a safe height, ``circle`` 1.15 turns of a 7 cm
    circle. With the bowl: ``above`` the bowl -> ``down`` inside it with
    closed fingers -> ``circle``: the bowl's centre follows a 5.5 cm circle
    (closed loop: the fingers press its inner wall in the direction of the
    next point of the circle); if the fingers come out, ``retreat`` and re-enter.
    """

    RADIUS_ARM = 0.07
    RADIUS_BOWL = 0.055

    def setup(self, env) -> None:  # noqa: ANN001
        state = env.world_state()
        self.name = self.task.objects[0] if self.task.objects else None
        self.turn = 1.0 if self.rng.random() < 0.5 else -1.0
        if self.name is None:
            pos = self.grip_pos(env)
            self.centre = np.clip(pos[:2] + np.array([0.18, 0.0]), [0.4, -0.2], [0.6, 0.2])
            self.height = max(0.25, float(pos[2]) - 0.1)
            self.start_angle = math.pi
            self.radius = self.RADIUS_ARM
            self.goto("rise")
        else:
            bowl = state.objects[self.name]
            self.radius = self.RADIUS_BOWL
            best = None
            for k in range(12):  # the circle passes through the bowl; its centre in the clearest direction
                a = 2 * math.pi * k / 12
                c = bowl.pos[:2] + self.radius * np.array([math.cos(a), math.sin(a)])
                sweep = self.radius + footprint_radius(bowl)
                score = min([float(np.linalg.norm(o.pos[:2] - c)) - footprint_radius(o) - sweep
                             for o in state.objects.values() if o.name != self.name] + [1.0])
                out = max(REACH_X[0] - c[0] + sweep - 0.1, c[0] + sweep - 0.1 - REACH_X[1], abs(c[1]) + sweep - 0.1 - REACH_Y[1], 0)
                score -= 5 * out
                if best is None or score > best[0]:
                    best = (score, c, a + math.pi)
            self.centre, self.start_angle = best[1], best[2]
            self.goto("above")
        self.angle = self.start_angle

    def plan(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        pos = self.grip_pos(env)
        if self.name is None:
            on_circle = self.centre + self.radius * np.array([math.cos(self.angle), math.sin(self.angle)])
            if self.phase == "rise":
                goal = np.r_[on_circle, self.height]
                if self.near(env, goal, 0.01):
                    self.goto("circle")
                return self.move(env, goal, OPEN)
            rel = pos[:2] - self.centre
            now = math.atan2(rel[1], rel[0])
            step = min(self.operator.speed, 0.7) * 0.05 / self.radius
            self.angle = now + self.turn * step
            goal = np.r_[self.centre + self.radius * np.array([math.cos(self.angle), math.sin(self.angle)]), self.height]
            return self.move(env, goal, OPEN)
        bowl = state.objects[self.name]
        inner = _container_inner(bowl)
        floor = float(bowl.pos[2] + bowl.container.floor_z)
        z = floor + 0.02
        hover = float(bowl.pos[2] + footprint_z(bowl)) + self.operator.approach_height
        # where the bowl should head next on its circle
        rel = bowl.pos[:2] - self.centre
        now = math.atan2(rel[1], rel[0])
        ahead = now + self.turn * 0.35
        desired = self.centre + self.radius * np.array([math.cos(ahead), math.sin(ahead)])
        d = _unit(desired - bowl.pos[:2])
        point = bowl.pos[:2] + d * (inner - 0.025)
        if self.phase == "above":
            if np.linalg.norm(pos[:2] - point) < 0.015 and abs(pos[2] - hover) < 0.03:
                self.goto("down")
            return self.move(env, np.r_[point, hover], CLOSED)
        if self.phase == "down":
            if abs(pos[2] - z) < 0.008:
                self.goto("circle")
            return self.move(env, np.r_[point, z], CLOSED, speed=self.slow(0.7))
        if self.phase == "circle":
            if np.linalg.norm(pos[:2] - bowl.pos[:2]) > inner + 0.01 or pos[2] > z + 0.04:
                self.goto("retreat")
            target = bowl.pos[:2] + d * (inner + 0.01)
            return self.move(env, np.r_[target, z], CLOSED, speed=self.slow(0.5))
        if pos[2] > hover - 0.01:
            self.goto("above")
        return self.move(env, np.r_[pos[:2], hover + 0.01], CLOSED)


#: Expert class of each contact skill (merged with :data:`bcz_lib.experts.pick.EXPERTS` by ``expert_for``).
EXPERTS: dict[str, type[Expert]] = {
    "push": PushExpert,
    "drag": DragExpert,
    "knock-over": KnockOverExpert,
    "stand-upright": StandUprightExpert,
    "wipe": WipeExpert,
    "circle": CircleExpert,
}

__all__ = ["EXPERTS", "ContactExpert", "PushExpert", "DragExpert", "KnockOverExpert", "StandUprightExpert",
           "WipeExpert", "CircleExpert", "clear_direction", "grasp_pose", "footprint_radius", "extent_along"]
