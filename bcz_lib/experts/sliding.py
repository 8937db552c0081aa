"""Sliding an object across the table: push and drag (chapter 2; paper §4, App. B).

* :class:`PushExpert` -- "push X across the table": picks the clearest of 16
  directions; small objects are pushed from behind with the closed fingers,
  containers (bowls, tray) from *inside*, fingers against the far inner wall,
  so they cannot slip away sideways. Never grasps, never lifts.
* :class:`DragExpert` -- "drag X across the table": grasp, keep it 1 cm above
  the table, slide it 22 cm, re-grasp if it slips.

Both send the object the clearest way (:func:`~bcz_lib.experts.contact_base.clear_direction`).
"""

from __future__ import annotations

import math

import numpy as np

from bcz_lib.experts.contact_base import (CLOSED, MIN_GRIP_Z, OPEN, ContactExpert, clear_direction, container_inner,
                                          container_lead, extent_along, footprint_z, unit, yaw_action)
from bcz_lib.world_state import ObjectState, WorldState


class PushExpert(ContactExpert):
    """push ("push X across the table", chapter 2; paper §4, App. B): slide it > 15 cm, never lifted or grasped.

    Phases: ``above`` (over the contact point, fingers closed) -> ``down`` ->
    ``push`` (closed loop: the fingers stay behind the object on the line to
    the goal; if the object escapes sideways, ``retreat`` up and start over).
    Containers are pushed from inside, against the inner wall ahead.
    """

    PUSH_LENGTH = 0.24
    PUSH_SPEED = 0.3  # fraction of the 5 cm/step limit: faster pushes make objects hop
    RESUMED_BACKOFF = 0.01  # metres: the resumed machine's extra distance behind a small object

    def setup(self, env) -> None:  # noqa: ANN001
        state = env.world_state()
        self.name = self.task.objects[0]
        obj = state.objects[self.name]
        self.inside = obj.container is not None
        lead = container_lead(obj) if self.inside else 0.0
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
            inner = container_inner(obj)
            c = obj.container
            along = inner - 0.03
            if c.inner_half_xy is not None:  # the tray: its inner half extent along d
                local = obj.rotation.T @ np.r_[d, 0.0]
                hx, hy = c.inner_half_xy
                along = min(hx / max(abs(local[0]), 1e-6), hy / max(abs(local[1]), 1e-6)) - 0.03
            return obj.pos[:2] + d * along, self.floor0 + 0.022
        r = extent_along(obj, d)
        return obj.pos[:2] - d * (r + 0.015 + self.backoff), MIN_GRIP_Z + 0.008

    can_resume = True

    def _geometry(self, env, state: WorldState) -> tuple:  # noqa: ANN001
        """(push direction, contact point, pushing height, grip position, hover height) now."""
        obj = state.objects[self.name]
        to_goal = self.goal - obj.pos[:2]
        d = unit(to_goal) if np.linalg.norm(to_goal) > 0.02 else self.direction
        point, z = self.contact_point(obj, d)
        return d, point, z, self.grip_pos(env), float(obj.pos[2] + footprint_z(obj)) + self.operator.approach_height

    def infer_phase(self, env, state: WorldState) -> str:  # noqa: ANN001
        """``push`` with the fingers at the contact point and height, ``down`` right above it,
        ``retreat`` (straight up) when low anywhere else, else ``above``. The recorder backs off 1 cm
        more after a finger came down on the object; resumed, with no memory of that, it keeps
        :data:`RESUMED_BACKOFF` from the start."""
        self.backoff = self.RESUMED_BACKOFF
        d, point, z, pos, hover = self._geometry(env, state)
        offset = pos[:2] - point
        lateral = offset - d * float(offset @ d)
        if (np.linalg.norm(lateral) < (0.03 if self.inside else 0.015) and abs(pos[2] - z) < 0.015
                and -0.02 < float(offset @ d) < 0.03):
            return "push"
        if np.linalg.norm(offset) < 0.012 and pos[2] > z:
            return "down"
        return "retreat" if pos[2] < hover - 0.03 else "above"

    def plan(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        d, point, z, pos, hover = self._geometry(env, state)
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


class DragExpert(ContactExpert):
    """drag ("drag X across the table", chapter 2; paper §4, App. B): grasp it and slide it low.

    Phases: ``grasp`` (the shared grasp, lifting 1 cm) -> ``slide`` (22 cm in
    the clearest direction, 1 cm above the table); a slip sends it back to ``grasp``.
    """

    LENGTH = 0.22
    LIFT = 0.01  # metres above the grasp height while sliding
    can_resume = True

    def infer_phase(self, env, state: WorldState) -> str:  # noqa: ANN001
        """``slide`` once held at sliding height, else ``grasp`` in the sub-phase the scene shows."""
        self.grasp_phase = self.infer_grasp_phase(env, state, self.name, lift=self.LIFT)
        if self.grasp_phase == "lift" and self.grip_pos(env)[2] >= self.lift_z - 0.008:
            self.slide_z = self.lift_z
            return "slide"
        return "grasp"

    def setup(self, env) -> None:  # noqa: ANN001
        state = env.world_state()
        self.name = self.task.objects[0]
        self.grasp_phase = "above"
        self.direction = clear_direction(state, self.name, self.LENGTH, rng=self.rng)
        self.goal = state.objects[self.name].pos[:2] + self.direction * self.LENGTH
        self.goto("grasp")

    def plan(self, env, state: WorldState) -> np.ndarray:  # noqa: ANN001
        if self.phase == "grasp":
            act = self.grasp_step(env, state, self.name, lift=self.LIFT)
            if act is not None:
                return act
            self.slide_z = self.grip_pos(env)[2]
            self.goto("slide")
        if not self.holding(env, state, self.name):
            self.grasp_phase = "above"
            self.goto("grasp")
            return self.still(OPEN)
        return self.move(env, np.r_[self.goal, self.slide_z], CLOSED, speed=self.slow(0.6))


__all__ = ["DragExpert", "PushExpert"]
