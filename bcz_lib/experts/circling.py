"""Moving in a circle, with or without the bowl (chapter 2; paper §4, App. B).

:class:`CircleExpert` -- "move the arm in a circular motion" (a 7 cm circle in
the air) and "drag the ceramic bowl in a circle" (the closed fingers inside the
bowl press its inner wall along a 5.5 cm circle).
"""

from __future__ import annotations

import math

import numpy as np

from bcz_lib.experts.contact_base import (CLOSED, OPEN, REACH_X, REACH_Y, ContactExpert, container_inner,
                                          footprint_radius, footprint_z, unit)
from bcz_lib.world_state import WorldState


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

    can_resume = True

    def infer_phase(self, env, state: WorldState) -> str:  # noqa: ANN001
        """Arm only: ``circle`` on the circle at its height, else ``rise``. With the bowl: ``circle``
        with the closed fingers low inside it, ``down`` right above the point inside, ``retreat``
        when low anywhere else, else ``above``."""
        pos = self.grip_pos(env)
        if self.name is None:
            on_radius = abs(float(np.linalg.norm(pos[:2] - self.centre)) - self.radius) < 0.015
            return "circle" if on_radius and abs(float(pos[2]) - self.height) < 0.015 else "rise"
        bowl = state.objects[self.name]
        inner = container_inner(bowl)
        z = float(bowl.pos[2] + bowl.container.floor_z) + 0.02
        hover = float(bowl.pos[2] + footprint_z(bowl)) + self.operator.approach_height
        if np.linalg.norm(pos[:2] - bowl.pos[:2]) < inner + 0.01 and abs(float(pos[2]) - z) < 0.015:
            return "circle"
        if np.linalg.norm(pos[:2] - bowl.pos[:2]) < inner and pos[2] > z:
            return "down"
        return "retreat" if pos[2] < hover - 0.03 else "above"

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
        inner = container_inner(bowl)
        floor = float(bowl.pos[2] + bowl.container.floor_z)
        z = floor + 0.02
        hover = float(bowl.pos[2] + footprint_z(bowl)) + self.operator.approach_height
        # where the bowl should head next on its circle
        rel = bowl.pos[:2] - self.centre
        now = math.atan2(rel[1], rel[0])
        ahead = now + self.turn * 0.35
        desired = self.centre + self.radius * np.array([math.cos(ahead), math.sin(ahead)])
        d = unit(desired - bowl.pos[:2])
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


__all__ = ["CircleExpert"]
