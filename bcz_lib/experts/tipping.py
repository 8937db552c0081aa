"""Tipping an object over and back up: knock over and stand upright (chapter 2; paper §4, App. B).

* :class:`KnockOverExpert` -- "knock X over": push with the fingertips high
  on the object's narrow side until it tips past 60 degrees.
* :class:`StandUprightExpert` -- "stand the bottle upright": grasp the lying
  bottle across its body (towards the cap, so the upright hand stays high),
  lift, turn it so its cap points 45 (or 90) degrees to one side of "away from
  the robot" (the side that leaves the wrist clear of the other objects),
  rotate it upright about the finger axis (closed loop on its tilt), lower it
  onto its base, release and back away along the hand's axis.
"""

from __future__ import annotations

import math

import numpy as np

from bcz_lib.experts.contact_base import (CLOSED, OPEN, SAFE_Z, ContactExpert, extent_along, footprint_radius,
                                          footprint_z, segment_distance, unit, yaw_action)
from bcz_lib.world_state import WorldState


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
        narrow = unit(narrow)
        height = 2 * footprint_z(obj)
        best = None
        for d in (narrow, -narrow):  # tip across the narrow side, towards the clearer one
            score = min([segment_distance(o.pos[:2], obj.pos[:2] - d * 0.08, obj.pos[:2] + d * height)
                         - footprint_radius(o) for o in state.objects.values() if o.name != self.name] + [1.0])
            if best is None or score > best[0]:
                best = (score, d)
        self.direction = best[1]
        self.goto("above")

    FINGERTIP = 0.016  # the fingertips are this far below the grip site
    PUSH_AT = 0.85  # fraction of the object's height where the fingertips push
    BEHIND = 0.02  # gap between the object's face and the fingers' centre line when coming down

    can_resume = True

    def _geometry(self, env, state: WorldState) -> tuple:  # noqa: ANN001
        """(pushing height, the point behind the object, grip position, hover height) now."""
        obj = state.objects[self.name]
        d = self.direction
        height = 2 * footprint_z(obj)
        bottom = float(obj.pos[2] - footprint_z(obj))
        # only the fingertips touch, near the top: a push low on the side (or with the whole
        # finger) slides a squat block such as the eraser (3.2 cm wide, 3.4 cm tall) instead of tipping it
        z = bottom + self.PUSH_AT * height + self.FINGERTIP if obj.tilt < 0.3 else 0.02
        point = obj.pos[:2] - d * (extent_along(obj, d) + self.BEHIND)
        return z, point, self.grip_pos(env), float(obj.pos[2] + footprint_z(obj)) + self.operator.approach_height

    def infer_phase(self, env, state: WorldState) -> str:  # noqa: ANN001
        """``push`` with the fingertips at pushing height behind (or against) the object, ``down``
        right above the point behind it, ``retreat`` (up) when low anywhere else, else ``above``."""
        z, point, pos, hover = self._geometry(env, state)
        obj = state.objects[self.name]
        offset = pos[:2] - point
        along = float(offset @ self.direction)
        lateral = offset - self.direction * along
        if obj.tilt >= 0.3 and np.linalg.norm(pos[:2] - obj.pos[:2]) < 0.12:  # tipping under the fingers: go on
            return "push"
        if np.linalg.norm(lateral) < 0.015 and abs(pos[2] - z) < 0.015 and -0.015 < along < 0.1:
            return "push"
        if np.linalg.norm(offset) < 0.012 and pos[2] > z:
            return "down"
        return "retreat" if pos[2] < hover - 0.03 else "above"

    def plan(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        obj = state.objects[self.name]
        d = self.direction
        z, point, pos, hover = self._geometry(env, state)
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

    can_resume = True
    TURNED = 0.15  # radians: a cap heading this close to the chosen one counts as turned (resumed machine)
    BACKED_OFF = 0.08  # metres from the upright bottle: a hand this far away has backed off (resumed machine)

    def infer_phase(self, env, state: WorldState) -> str:  # noqa: ANN001
        """Held: ``grasp`` (its lift) until 20 cm up while the bottle lies, then ``turn``, ``raise`` once
        the cap points the chosen way or the bottle is rising, ``lower`` once upright, ``release`` once
        down on its base. Let go: upright
        on the table with the hand near it, ``release`` while the fingers are still closed, then
        ``back`` and ``up``; lying, ``grasp``. The hold position is where the hand is."""
        obj = state.objects[self.name]
        pos = self.grip_pos(env)
        u = obj.rotation[:, 2]
        tilt = math.acos(float(np.clip(u[2], -1.0, 1.0)))
        self.hold_pos = pos.copy()
        if self.holding(env, state, self.name):
            if tilt < self.UPRIGHT_ENOUGH:  # down on its base: let go (else on down)
                on_table = state.touching(self.name, "table") or float(obj.pos[2] - footprint_z(obj)) < 0.002
                return "release" if on_table else "lower"
            if tilt > 1.2:  # still lying: lifted (near enough) the full 20 cm yet?
                self.grasp_phase = self.infer_grasp_phase(env, state, self.name, lift=self.LIFT)
                if pos[2] < self.lift_z - 0.03:
                    return "grasp"
                self.turn_offset = self.choose_turn(state, pos) if self.TURN_OFFSET is None else self.TURN_OFFSET
                outward = unit(pos[:2])
                err = math.atan2(outward[1], outward[0]) + self.turn_offset - math.atan2(u[1], u[0])
                return "raise" if abs((err + math.pi) % (2 * math.pi) - math.pi) < self.TURNED else "turn"
            return "raise"
        near = float(np.linalg.norm(pos[:2] - obj.pos[:2])) < self.BACKED_OFF
        if tilt < self.UPRIGHT_ENOUGH and state.touching(self.name, "table") and near:
            self.back_from = pos.copy()
            return "release" if self.closure(env) > 0.5 else "back"
        if tilt < self.UPRIGHT_ENOUGH and not near:
            return "up"
        self.grasp_phase = self.infer_grasp_phase(env, state, self.name, lift=self.LIFT)
        return "grasp"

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
            score = min([segment_distance(o.pos[:2], a, b) - footprint_radius(o)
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
            outward = unit(self.hold_pos[:2])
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
            rot = unit(axis[:2]) if np.linalg.norm(axis) < 1e-6 else axis / np.linalg.norm(axis)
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


__all__ = ["KnockOverExpert", "StandUprightExpert"]
