"""The pick-and-place state machine: grasp and pick-place (chapter 2; paper §4, App. B).

:class:`PickPlaceExpert` stands in for the paper's VR teleoperator on the tasks
that pick an object up and put it somewhere: "place X in / on / over Y" and
"place X in table surface" (skill ``pick-place``); :class:`GraspExpert` ("pick
up X", ``grasp``) is the same machine without a placement, and the stacking
expert (:mod:`bcz_lib.experts.stack`) runs it once per object. It is one
closed-loop state machine, run at 10 Hz from privileged simulator state (object
poses, contacts)::

    approach -> descend -> close -> lift -> carry -> lower -> release -> retreat

Every step re-reads the world: the grasp point follows the object if it moves,
and a grasp that slips (the object no longer sits where it sat in the hand when
the fingers closed) sends the machine back to ``approach``. :meth:`PickPlaceExpert.resume`
re-enters the machine from any state (chapter 3's oracle).

How an object is grasped depends on its shape: :func:`~bcz_lib.experts.grasping.grasp_plan`
(top down across the narrow side, or a bowl or cup by its wall), re-planned on the
object's live pose every step.

The operator style (:mod:`bcz_lib.operators`) sets the free-motion speed, the
approach height, the path noise, hesitation pauses and a random grasp offset.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bcz_lib.experts.base import MAX_OPENING, Expert, closure_for_opening, yaw_for_axis
from bcz_lib.experts.grasping import (FINGER_HALF_THICKNESS, FINGER_REACH, FINGERTIP_BELOW_GRIP, GraspPlan, clearance,
                                     footprint_radius, grasp_plan, local_to_world, lowest_z, obstacle_top,
                                     palm_clearance, top_z, width_along)
from bcz_lib.object_sets import TABLE_SURFACE
from bcz_lib.operators import Operator
from bcz_lib.relations import STACK_RIM_TOLERANCE, at_rest, inside, on_top_of
from bcz_lib.sim.controller import MAX_DXYZ
from bcz_lib.tasks import Task
from bcz_lib.world_state import ObjectState, WorldState

CLEAR_HAND = 0.05  # free-motion clearance of the fingertips over obstacles, metres
CLEAR_HELD = 0.03  # clearance of a carried object's lowest point over obstacles
MIN_LIFT = 0.08  # every pick lifts the object at least this much (the grasp detector needs 5 cm)
SLIP = 0.03  # grasp lost: the grip point is this far from where it sat on the object
LOW_SPEED = 0.5  # fraction of the translation limit when descending and lowering
CLOSE_STEPS = 4  # control steps for the fingers to close (or open)


def _xy(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, float)[:2]


# --------------------------------------------------------------------------- #
# The expert
# --------------------------------------------------------------------------- #


@dataclass
class Placement:
    """Where a carried object goes: ``relation`` ("in", "on", "over", "table" or None = hold it up)."""

    obj: str
    target: str | None
    relation: str | None


class PickPlaceExpert(Expert):
    """The pick-and-place state machine of chapter 2 (paper §4, App. B).

    ``approach`` (above the grasp point, at the operator's approach height, the
    hand turning to the grasp's yaw) -> ``descend`` -> ``close`` -> ``lift``
    (above every obstacle on the way) -> ``carry`` (the object, not the hand,
    over its goal) -> ``lower`` (until it touches something or reaches its
    resting height) -> ``release`` -> ``retreat`` (up). A slipped grasp goes
    back to ``approach``; an object that did not stay where it was put is
    picked up again. Without a placement (skill ``grasp``) the machine stops
    after ``lift`` holding the object up.

    :class:`StackExpert` runs the same machine once per object of the stack.
    """

    def __init__(self, task: Task, operator: Operator, seed: int = 0) -> None:
        super().__init__(task, operator, seed)
        self.phase = "approach"
        self.placement: Placement | None = None
        self.plan: GraspPlan | None = None
        self.timer = 0
        self.goal_xy: np.ndarray | None = None
        self.held_local: np.ndarray | None = None
        self.last_grip: np.ndarray | None = None
        self.stall = 0
        self.reactive = False  # set by resume(): smooth funnel laws instead of the recorder's switches

    # ------------------------------------------------------------- episode
    def reset(self, env) -> None:  # noqa: ANN001 - a BCZEnv
        """Start a new episode (after ``env.reset``)."""
        super().reset(env)
        state = env.world_state()
        self.placement = self.next_placement(state)
        self._start_xy = _xy(state.objects[self.task.objects[0]].pos).copy() if self.task.objects else np.zeros(2)
        self._restart()

    def next_placement(self, state: WorldState) -> Placement | None:
        """The placement to work on now (a single one for grasp and pick-place)."""
        t = self.task
        if t.skill == "grasp":
            return Placement(t.objects[0], None, None)
        relation = "table" if t.target == TABLE_SURFACE else (t.relation or "in")
        return Placement(t.objects[0], t.target, relation)

    def _restart(self) -> None:
        """Go back to the start of the machine: a new grasp of the current placement's object."""
        self.phase = "approach"
        self.plan = None
        self.goal_xy = None
        self.held_local = None
        self.timer = 0
        self.stall = 0
        self._blocked = 0
        self._carry_yaw: float | None = None

    # ------------------------------------------------------------- helpers
    def _com(self, env, name: str) -> np.ndarray:  # noqa: ANN001
        return env.data.xipos[env.scene.body[name]].copy()

    def _grasp(self, env, state: WorldState) -> GraspPlan:  # noqa: ANN001
        name = self.placement.obj
        obj = state.objects[name]
        if self.plan is None:
            offset = np.clip(self.rng.normal(0.0, self.operator.grasp_offset, 2), -0.008, 0.008)
            self.plan = grasp_plan(state, name, self._com(env, name), offset, state.table_height)
        else:
            self.plan = self.plan.follow(obj)
        return self.plan

    def _holding(self, env, state: WorldState) -> bool:  # noqa: ANN001
        """The object still sits in the hand where it sat when the fingers closed."""
        obj = state.objects[self.placement.obj]
        if self.held_local is None or self.opening(env) < 0.002:
            return False
        expected = local_to_world(obj, self.held_local)
        return float(np.linalg.norm(expected - self.grip_pos(env))) < SLIP

    def _free(self, env, goal: np.ndarray, gripper: float, yaw: float | None = None,  # noqa: ANN001
              speed: float | None = None) -> np.ndarray:
        """Free motion (operator speed, noise and hesitations) towards ``goal``."""
        if self.hesitating():
            return self.still(gripper)
        return self.toward(env, goal, gripper, speed=speed, rotation=self.turn_to(env, yaw))

    def _stalled(self, env) -> bool:  # noqa: ANN001
        """True when the hand has not moved for two steps (it is blocked)."""
        g = self.grip_pos(env)
        moved = self.last_grip is None or float(np.linalg.norm(g - self.last_grip)) > 0.002
        self.last_grip = g
        self.stall = 0 if moved else self.stall + 1
        return self.stall >= 2

    def _goal_of(self, state: WorldState, held: ObjectState) -> tuple[np.ndarray, float, float]:
        """(goal xy of the held object's reference point, its resting lowest height, release height)."""
        p = self.placement
        if p.relation == "table":
            if self.goal_xy is None:
                self.goal_xy = self._table_spot(state, held)
            return self.goal_xy, state.table_height, state.table_height + 0.005
        target = state.objects[p.target]
        xy = _xy(target.pos)
        if p.relation == "in":
            c = target.container
            floor = float(target.pos[2] + c.floor_z)
            return xy, floor, floor + 0.01
        support = top_z(target)
        return xy, support, support + 0.003

    def _table_spot(self, state: WorldState, held: ObjectState) -> np.ndarray:
        """A free spot on the table 15-25 cm from where the object started."""
        start = self._start_xy
        radius = footprint_radius(held)
        best, best_score = start + np.array([-0.15, 0.0]), -np.inf
        for k in range(24):
            a = 2 * math.pi * k / 24
            for d in (0.15, 0.2, 0.25):
                xy = start + d * np.array([math.cos(a), math.sin(a)])
                if not (0.32 <= xy[0] <= 0.68 and -0.3 <= xy[1] <= 0.3):
                    continue
                gap = clearance(state, np.r_[xy, 0.0], (held.name,)) - radius
                score = min(gap, 0.06) - 0.05 * d - 0.1 * abs(xy[1]) * 0.1
                if score > best_score:
                    best, best_score = xy, score
        return best

    def _placed(self, state: WorldState, settled: bool = True) -> bool:
        """The current placement holds (object released, resting where it should be; ``settled=False``:
        released where it should be, still settling)."""
        p = self.placement
        obj = state.objects[p.obj]
        if state.touching(p.obj, "gripper") or (settled and not at_rest(obj)):
            return False
        if p.relation == "table":
            return float(np.linalg.norm(_xy(obj.pos) - self._start_xy)) > 0.11 and state.touching(p.obj, "table")
        target = state.objects[p.target]
        if p.relation == "in":
            return inside(obj, target, rim_tolerance=STACK_RIM_TOLERANCE if self.task.skill == "stack" else 0.01)
        return state.touching(p.obj, p.target) and on_top_of(obj, target)

    def _carry_turn(self, env, state: WorldState, held: ObjectState) -> float:  # noqa: ANN001
        """Hand yaw for carrying and lowering: the grasp's, unless a tall object near the goal would
        catch the palm; then the turn (up to 90 deg, the object turning with the hand) that clears it."""
        g = self.grip_pos(env)
        axis = self.finger_axis(env)
        yaw_now = yaw_for_axis(axis)
        xy_goal, support, _ = self._goal_of(state, held)
        grip_at_goal = np.r_[xy_goal + _xy(g) - self._reference(env, held), support + (g[2] - lowest_z(held))]
        exclude = (held.name,)
        best, best_score = yaw_now, -np.inf
        for turn in (0.0, math.pi / 4, -math.pi / 4, math.pi / 2, -math.pi / 2):
            c, s_ = math.cos(turn), math.sin(turn)
            rotated = np.array([c * axis[0] - s_ * axis[1], s_ * axis[0] + c * axis[1], 0.0])
            score = min(palm_clearance(state, grip_at_goal, rotated, exclude), 0.03) - 0.002 * abs(turn)
            if score > best_score + 1e-9:
                best, best_score = yaw_now + turn, score
        return float((best + math.pi / 2) % math.pi - math.pi / 2)

    # ------------------------------------------------------------- resuming from any state
    def grasped(self, env, state: WorldState) -> bool:  # noqa: ANN001
        """The current placement's object sits closed between the fingers (read off the world alone)."""
        name = self.placement.obj
        obj = state.objects[name]
        if not state.touching(name, "gripper"):
            return False
        width = width_along(obj, self.finger_axis(env))
        near = float(np.linalg.norm(_xy(self.grip_pos(env)) - _xy(self._com(env, name)))) < SLIP + footprint_radius(obj)
        # Closed *onto* it: narrower than the object's box (+6 mm) and than the open hand of the grasp plan
        # (-1 cm). A box is wider than a round object along a diagonal; without the second test open
        # fingers resting on a bottle's top read as a grasp.
        pre = self.plan.opening if self.plan is not None else MAX_OPENING
        return near and self.opening(env) < min(width + 0.006, pre - 0.01)

    def _at_goal(self, state: WorldState, obj: ObjectState) -> bool:
        """The carried object has come down onto its goal (where :meth:`_lower` hands over to ``release``)."""
        p = self.placement
        _, _, release = self._goal_of(state, obj)
        down = lowest_z(obj) <= release + 0.01 or (p.target is not None and state.touching(p.obj, p.target))
        if p.relation == "table":
            return down and state.touching(p.obj, "table") and \
                float(np.linalg.norm(_xy(obj.pos) - self._start_xy)) > 0.11
        target = state.objects[p.target]
        if p.relation == "in":
            tol = STACK_RIM_TOLERANCE if self.task.skill == "stack" else 0.01
            return down and inside(obj, target, rim_tolerance=tol)
        return down and state.touching(p.obj, p.target) and on_top_of(obj, target)

    can_resume = True

    def resume(self, env) -> None:  # noqa: ANN001 - a BCZEnv
        """Re-enter the state machine from the current world state alone (chapter 3's oracle; App. C).

        A teleoperator who looks at the scene knows what to do next without
        remembering what happened before; this method gives the machine that
        property. It forgets every memory of the episode (phase, timers, the
        grasp plan and its random offset) and infers the phase from the world:
        placed -> ``retreat``; the object closed in the hand -> ``lower`` over
        the goal, ``carry`` at cruise height, else ``lift``; the hand at the
        grasp point -> ``close``; above it -> ``descend``; else ``approach``.
        The same state therefore always gets the same next action, which is
        what makes the labels of :class:`bcz_lib.oracle.Oracle` a function a
        policy can learn (the recorded machine's labels depend on its hidden
        phase and timers).
        """
        state = env.world_state()
        self.rng = np.random.default_rng(self.seed)
        self._pause_left = 0
        self.reactive = True
        self.placement = self.next_placement(state)
        if self.placement is None:
            self.phase = "done"
            return
        self._restart()
        self.last_grip = None
        name = self.placement.obj
        obj = state.objects[name]
        g = self.grip_pos(env)
        self.plan = grasp_plan(state, name, self._com(env, name), np.zeros(2), state.table_height)
        if self.placement.target is not None and not state.touching(name, "gripper") and self._placed(state, settled=False):
            self._go("retreat")
            self.timer = 5
            return
        if self.placement.target is not None and state.touching(name, "gripper") and self._at_goal(state, obj):
            released = self.opening(env) >= self.plan.opening - 0.005
            self._go("retreat" if released else "release")  # lowered onto its goal: let go, then back off
            self.timer = 5 if released else 0
            return
        if self.grasped(env, state):
            self.held_local = obj.rotation.T @ (g - np.asarray(obj.pos, float))
            hang = g[2] - lowest_z(obj)
            self._lift_from = np.r_[_xy(g), state.table_height + min(hang, FINGER_REACH)]
            if self.placement.target is None:
                self._go("lift")
                return
            xy_goal, _, _ = self._goal_of(state, obj)
            obstacles = obstacle_top(state, obj.pos, np.r_[xy_goal, 0.0], footprint_radius(obj) + 0.02, (name,))
            self._cruise = max(obstacles + CLEAR_HELD + hang, self._lift_from[2] + MIN_LIFT)
            self._carry_yaw = self._carry_turn(env, state, obj)
            if float(np.linalg.norm(xy_goal - self._reference(env, obj))) < 0.02 or g[2] > self._cruise - 0.02:
                self._go("carry")
            else:
                self._go("lift")
            return
        self._go("approach")  # the funnel of _funnel_grasp decides between approaching, centring and closing

    # ------------------------------------------------------------- the machine
    def act(self, env) -> np.ndarray:  # noqa: ANN001 - a BCZEnv
        """One 10 Hz action of the state machine (see the class docstring)."""
        state = env.world_state()
        if self.placement is None:
            return self.still(0.0)
        self.timer += 1
        return getattr(self, "_" + self.phase)(env, state)

    def _go(self, phase: str) -> None:
        self.phase, self.timer, self.stall, self.last_grip = phase, 0, 0, None

    # ------------------------------------------------------------- the resumed machine's funnels
    def _funnel_grasp(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        """``approach`` and ``descend`` as one smooth law of the state (the resumed machine, chapter 3).

        The hand heads for the grasp point; the height it may go down to
        grows with its horizontal error (a funnel), so a hand that is off by a
        centimetre hovers and centres instead of switching to "rise and
        re-approach". It closes once within 6 mm of the grasp point.
        """
        plan = self._grasp(env, state)
        obj = state.objects[self.placement.obj]
        g = self.grip_pos(env)
        pre = closure_for_opening(plan.opening)
        err_xy = float(np.linalg.norm(_xy(g) - _xy(plan.point)))
        if float(np.linalg.norm(g - plan.point)) < 0.006 or (err_xy < 0.006 and self.opening(env) < plan.opening - 0.01
                                                             and g[2] < plan.point[2] + 0.01):
            self._go("close")
            return self.still(1.0)
        over_top = top_z(obj) + 0.012 + FINGERTIP_BELOW_GRIP  # fingertips clear of the object's top
        lift = np.clip((err_xy - 0.006) / 0.008, 0.0, 1.0) * max(0.0, over_top - plan.point[2])
        z = plan.point[2] + lift + min(self.operator.approach_height, 1.5 * max(0.0, err_xy - 0.014))
        if err_xy > 0.03:  # far: clear the obstacles on the way
            safe = obstacle_top(state, g, plan.point, 0.05, (self.placement.obj,)) + CLEAR_HAND + FINGERTIP_BELOW_GRIP
            z = max(z, safe)
        goal = np.r_[_xy(plan.point), z]
        near = err_xy < 0.03 and abs(g[2] - plan.point[2]) < 0.05
        speed = min(self.operator.speed, LOW_SPEED) if near else None
        if self.opening(env) < plan.opening - 0.01:  # closed on nothing: open first, rising a little
            goal = np.r_[_xy(g), max(g[2], over_top)]
        return self._centre_then_height(env, goal, pre, speed, self.turn_to(env, plan.yaw))

    def _centre_then_height(self, env, goal: np.ndarray, gripper: float, speed: float | None,  # noqa: ANN001
                            rotation: np.ndarray) -> np.ndarray:
        """A funnel's step: the horizontal and the vertical error each corrected at up to ``speed`` x the
        per-step limit (a combined cap would let a big vertical move starve the centring)."""
        limit = (self.operator.speed if speed is None else speed) * MAX_DXYZ
        delta = np.asarray(goal, float) - self.grip_pos(env)
        xy, z = delta[:2], delta[2:]
        n = float(np.linalg.norm(xy))
        xy = xy * (limit / n) if n > limit else xy
        z = np.clip(z, -limit, limit)
        return np.r_[xy, z, rotation, gripper].astype(np.float32)

    def _funnel_place(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        """``carry`` and ``lower`` as one smooth law: the allowed height falls as the held object centres
        over its goal; released once it is down on the goal (the resumed machine, chapter 3)."""
        if not self._holding(env, state):
            return self._drop_and_retry(env)
        held = state.objects[self.placement.obj]
        g = self.grip_pos(env)
        xy_goal, _, release = self._goal_of(state, held)
        ref = self._reference(env, held)
        err = float(np.linalg.norm(xy_goal - ref))
        if self._at_goal(state, held):
            self._go("release")
            return self.still(self._release_closure())
        z_low = max(g[2] - (lowest_z(held) - release), self._lowest_grip(state, held, g))
        tol = self._place_tolerance(state, held)
        z = z_low + float(np.clip((err - tol) / 0.014, 0.0, 1.0)) * max(0.0, self._cruise - z_low)
        goal = np.r_[_xy(g) + xy_goal - ref, z]
        speed = self.operator.speed if err > 0.06 else min(self.operator.speed, LOW_SPEED)
        return self._centre_then_height(env, goal, 1.0, speed, self.turn_to(env, self._carry_yaw))

    def _place_tolerance(self, state: WorldState, held: ObjectState) -> float:
        """How far off its goal's centre the held object may come down (the place funnel's full-depth zone).

        6 mm on a support or the table; in a container, what its opening leaves around the object less
        2 cm, so that the funnel lowers wherever :meth:`_at_goal` would release (else the two disagree
        near the rim and the label flips between "release" and "rise").
        """
        p = self.placement
        c = state.objects[p.target].container if p.relation == "in" else None
        if c is None:
            return 0.006
        opening = c.inner_radius if c.inner_radius is not None else min(c.inner_half_xy)
        return float(np.clip(opening - footprint_radius(held) - 0.02, 0.006, 0.03))

    def _approach(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        if self.reactive:
            return self._funnel_grasp(env, state)
        plan = self._grasp(env, state)
        g = self.grip_pos(env)
        pre = closure_for_opening(plan.opening)
        above = plan.point[2] + self.operator.approach_height
        safe = obstacle_top(state, g, plan.point, 0.05, (self.placement.obj,)) + CLEAR_HAND + FINGERTIP_BELOW_GRIP
        z = max(above, safe, top_z(state.objects[self.placement.obj]) + 0.02 + FINGERTIP_BELOW_GRIP)
        far = float(np.linalg.norm(_xy(g) - _xy(plan.point)))
        if far > 0.03 and g[2] < z - 0.015:  # low and far: rise first
            goal = np.r_[_xy(g), z]
        else:
            goal = np.r_[_xy(plan.point), z]
        yaw_err = float(np.linalg.norm(self.turn_to(env, plan.yaw, rate=100.0)))  # uncapped: the whole error
        if far < 0.012 and abs(g[2] - z) < 0.03 and yaw_err < 0.08:
            self._go("descend")
        return self._free(env, goal, pre, plan.yaw)

    def _descend(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        if self.reactive:
            return self._funnel_grasp(env, state)
        plan = self._grasp(env, state)
        g = self.grip_pos(env)
        pre = closure_for_opening(plan.opening)
        if float(np.linalg.norm(_xy(g) - _xy(plan.point))) > 0.025:  # it moved: start over
            self._go("approach")
            return self.still(pre)
        err = float(np.linalg.norm(g - plan.point))
        if err < 0.005 or (self._stalled(env) and g[2] - plan.point[2] < 0.02) or self.timer > 40:
            self._go("close")
            self.held_local = None
        speed = min(self.operator.speed, LOW_SPEED)
        return self.toward(env, plan.point, pre, speed=speed, rotation=self.turn_to(env, plan.yaw),
                           origin=self.commanded(env), noise=min(1.0, err / 0.05))

    def _close(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        if self.timer >= CLOSE_STEPS:
            obj = state.objects[self.placement.obj]
            self.held_local = obj.rotation.T @ (self.grip_pos(env) - np.asarray(obj.pos, float))
            self._lift_from = self.grip_pos(env)
            self._go("lift")
        return self.still(1.0)

    def _lift(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        if not self._holding(env, state):
            return self._drop_and_retry(env)
        held = state.objects[self.placement.obj]
        g = self.grip_pos(env)
        hang = g[2] - lowest_z(held)  # how far the object hangs below the grip point
        if self.placement.target is None:  # grasp: hold it up
            goal = np.r_[_xy(self._lift_from), self._lift_from[2] + MIN_LIFT + 0.04]
            return self._free(env, goal, 1.0, None, speed=min(self.operator.speed, 0.7))
        xy_goal, _, _ = self._goal_of(state, held)
        obstacles = obstacle_top(state, held.pos, np.r_[xy_goal, 0.0], footprint_radius(held) + 0.02,
                                 (held.name,))
        cruise = max(obstacles + CLEAR_HELD + hang, self._lift_from[2] + MIN_LIFT)
        self._cruise = cruise
        if g[2] > cruise - 0.01:
            self._carry_yaw = self._carry_turn(env, state, held)
            self._go("carry")
        up_from = _xy(g) if self.reactive else _xy(self._lift_from)  # resumed: straight up from here
        return self._free(env, np.r_[up_from, cruise + 0.01], 1.0, None, speed=min(self.operator.speed, 0.8))

    def _carry(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        if self.reactive and self.placement.target is not None:
            return self._funnel_place(env, state)
        if not self._holding(env, state):
            return self._drop_and_retry(env)
        held = state.objects[self.placement.obj]
        g = self.grip_pos(env)
        xy_goal, _, _ = self._goal_of(state, held)
        ref = self._reference(env, held)
        goal = np.r_[_xy(g) + xy_goal - ref, self._cruise]
        turned = float(np.linalg.norm(self.turn_to(env, self._carry_yaw, rate=100.0))) < 0.08
        if float(np.linalg.norm(xy_goal - ref)) < 0.006 and float(np.linalg.norm(held.vel)) < 0.15 and turned:
            self._go("lower")
        far = float(np.linalg.norm(xy_goal - ref))
        speed = self.operator.speed if far > 0.06 else min(self.operator.speed, LOW_SPEED)
        return self._free(env, goal, 1.0, self._carry_yaw, speed=speed)

    def _reference(self, env, held: ObjectState) -> np.ndarray:  # noqa: ANN001
        """The point of the held object that goes over the goal: its centre of mass for on/over, else its centre."""
        if self.placement.relation in ("on", "over"):
            return _xy(self._com(env, held.name))
        return _xy(held.pos)

    def _lower(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        if self.reactive and self.placement.target is not None:
            return self._funnel_place(env, state)
        if not self._holding(env, state):
            return self._drop_and_retry(env)
        p = self.placement
        held = state.objects[p.obj]
        g = self.grip_pos(env)
        xy_goal, _, release = self._goal_of(state, held)
        ref = self._reference(env, held)
        low = lowest_z(held)
        touching = any(state.touching(p.obj, other) for other in list(state.objects) + ["table"] if other != p.obj)
        if p.target is not None:
            touching = touching or state.touching("gripper", p.target)
        others = [n for n in state.objects if n not in (p.obj, p.target)]
        if any(state.touching("gripper", n) for n in others) and low > release + 0.03:
            self._blocked = getattr(self, "_blocked", 0) + 1
            if self._blocked < 3:  # the hand caught a neighbour: back up and come down turned
                self._carry_yaw = float((self._carry_yaw + math.pi / 2 + math.pi / 2) % math.pi - math.pi / 2)
                self._go("carry")
                return self.toward(env, np.r_[_xy(g), g[2] + 0.04], 1.0)
        floor_grip = self._lowest_grip(state, held, g)
        if low <= release or touching or g[2] <= floor_grip + 0.003 or self._stalled(env) or self.timer > 60:
            self._go("release")
            return self.still(self._release_closure())
        goal = np.r_[_xy(g) + xy_goal - ref, max(g[2] - (low - release), floor_grip)]
        return self.toward(env, goal, 1.0, speed=min(self.operator.speed, LOW_SPEED * 0.8),
                           rotation=self.turn_to(env, self._carry_yaw))

    def _release_closure(self) -> float:
        """Open just enough to let go (a wide-open hand would catch a cup's wall)."""
        return closure_for_opening(self.plan.opening if self.plan is not None else MAX_OPENING)

    def _lowest_grip(self, state: WorldState, held: ObjectState, g: np.ndarray) -> float:
        """Lowest grip height while lowering: the fingertips stay above the rim of a container too
        narrow for the opening hand (the object is dropped in from there)."""
        p = self.placement
        if p.relation != "in":
            return -1.0
        target = state.objects[p.target]
        c = target.container
        inner = c.inner_radius if c.inner_radius is not None else float(min(c.inner_half_xy))
        opening = self.plan.opening if self.plan is not None else MAX_OPENING
        off = float(np.linalg.norm(_xy(g) - _xy(target.pos)))
        if off + opening / 2 + 2 * FINGER_HALF_THICKNESS + 0.008 < inner:
            return -1.0
        rim = float(target.pos[2] + c.floor_z + c.wall_height)
        return rim + FINGERTIP_BELOW_GRIP + 0.008

    def _release(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        if self.timer >= CLOSE_STEPS:
            self._go("retreat")
        return self.still(self._release_closure())

    def _retreat(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        g = self.grip_pos(env)
        top = max(top_z(o) for o in state.objects.values())
        goal = np.r_[_xy(g), max(g[2], top + CLEAR_HAND + FINGERTIP_BELOW_GRIP)]
        if self.timer > 4 and self._placed(state):
            nxt = self.next_placement(state)
            if nxt is None or nxt == self.placement:
                self._go("done")
            else:
                self.placement = nxt
                self._restart()
        elif self.timer > 12:  # it did not stay: pick it up again
            self.placement = self.next_placement(state) or self.placement
            self._restart()
        return self._free(env, goal, self._release_closure(), None)

    def _done(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        if not self._placed(state) and self.timer > 3:
            self.placement = self.next_placement(state) or self.placement
            self._restart()
        return self.still(0.0)

    def _drop_and_retry(self, env) -> np.ndarray:  # noqa: ANN001
        """The grasp slipped: open the hand and plan a new grasp from the current state."""
        self._restart()
        return self.still(0.0)


class GraspExpert(PickPlaceExpert):
    """"pick up X" (skill ``grasp``): the pick machine without a placement; it ends holding X up."""


__all__ = ["GraspExpert", "PickPlaceExpert", "Placement"]
