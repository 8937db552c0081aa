"""The common core of every scripted expert (chapter 2; paper §4).

:class:`Expert` holds the task, the operator style and a seeded random generator,
and offers :meth:`Expert.toward`: the action that moves the grip point towards a
goal at the operator's speed, with the operator's path noise and hesitations.
Subclasses (one per skill or family of skills; :mod:`bcz_lib.experts.pick` and
:mod:`bcz_lib.experts.contact` list them) implement :meth:`Expert.act` as a small state
machine that re-reads the world every step.
"""

from __future__ import annotations

import numpy as np

from bcz_lib.operators import Operator
from bcz_lib.sim.controller import MAX_DAA, MAX_DXYZ, rotation_error
from bcz_lib.sim.scene import FINGER_MAX
from bcz_lib.tasks import Task

#: Orientation of the grip site at home: pointing down, fingers closing along world y.
HOME_GRIP_ROT = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
MAX_OPENING = 2 * FINGER_MAX  # 8 cm between the fingers, fully open


def closure_for_opening(opening: float) -> float:
    """Gripper command (0 open .. 1 closed) whose finger targets are ``opening`` metres apart."""
    return float(np.clip(1.0 - opening / MAX_OPENING, 0.0, 1.0))


def grip_rotation(yaw: float) -> np.ndarray:
    """The pointing-down grip orientation turned by ``yaw`` about world z from home."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ HOME_GRIP_ROT


def yaw_for_axis(axis: np.ndarray) -> float:
    """Yaw (from home, in [-pi/2, pi/2)) that makes the fingers close along the horizontal ``axis``.

    The gripper is symmetric, so an axis and its opposite are the same grasp:
    the smaller turn from home keeps joint 7 far from its limits.
    """
    phi = float(np.arctan2(axis[1], axis[0]))
    return float((phi + np.pi / 2 + np.pi / 2) % np.pi - np.pi / 2)


class Expert:
    """A closed-loop scripted teleoperator for one task."""

    #: whether the expert can ``resume(env)``: re-enter its plan from a state alone (the oracle needs it)
    can_resume = False

    def __init__(self, task: Task, operator: Operator, seed: int = 0) -> None:
        self.task = task
        self.operator = operator
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._pause_left = 0

    def reset(self, env) -> None:  # noqa: ANN001 - a BCZEnv
        """Start a new episode in ``env`` (after ``env.reset``)."""
        self.rng = np.random.default_rng(self.seed)
        self._pause_left = 0

    def act(self, env) -> np.ndarray:  # noqa: ANN001 - a BCZEnv
        """The next 7-vector action, from the current simulator state."""
        raise NotImplementedError

    # ------------------------------------------------------------------ helpers
    def grip_pos(self, env) -> np.ndarray:  # noqa: ANN001
        """Current world position of the grip point (between the fingertips)."""
        return env.data.site_xpos[env.scene.grip_site].copy()

    def finger_axis(self, env) -> np.ndarray:  # noqa: ANN001
        """World direction along which the fingers close (the grip site's y axis)."""
        return env.data.site_xmat[env.scene.grip_site].reshape(3, 3)[:, 1].copy()

    def opening(self, env) -> float:  # noqa: ANN001
        """Measured distance between the fingers, metres (0 .. 0.08)."""
        return float(env.data.qpos[env.scene.finger_qpos].sum())

    def turn_to(self, env, yaw: float | None, rate: float = 1.0) -> np.ndarray:  # noqa: ANN001
        """Axis-angle delta towards the pointing-down orientation with ``yaw`` (None: keep the current yaw).

        Also corrects any tilt of the hand; capped at ``rate`` x the per-step limit.
        """
        current = env.data.site_xmat[env.scene.grip_site].reshape(3, 3)
        if yaw is None:
            x = current[:, 0]
            yaw = float(np.arctan2(x[1], x[0]))
        err = rotation_error(grip_rotation(yaw), current)
        norm = float(np.linalg.norm(err))
        cap = rate * MAX_DAA
        return err * (cap / norm) if norm > cap else err

    def hesitating(self) -> bool:
        """True while the operator pauses (a hesitation started at random)."""
        if self._pause_left > 0:
            self._pause_left -= 1
            return True
        if self.operator.pause_prob and self.rng.random() < self.operator.pause_prob:
            self._pause_left = self.operator.pause_steps - 1
            return self.operator.pause_steps > 0
        return False

    def commanded(self, env) -> np.ndarray:  # noqa: ANN001
        """Where the controller is currently driving the grip point (its target; the arm lags behind it)."""
        return env.controller.target_pos.copy()

    def toward(self, env, goal: np.ndarray, gripper: float, *, speed: float | None = None,  # noqa: ANN001
               rotation: np.ndarray | None = None, origin: np.ndarray | None = None,
               noise: float = 1.0) -> np.ndarray:
        """Action moving the grip point towards ``goal`` with closure ``gripper``.

        The step is the remaining error, capped at ``speed`` (default: the
        operator's) times the per-step limit, plus the operator's path noise;
        ``rotation`` is an optional axis-angle delta (world frame). The error
        is measured from ``origin`` (default: the measured grip point); pass
        :meth:`commanded` to stop exactly at ``goal`` without the overshoot
        of the arm's lag (precise descents). ``noise`` scales the operator's
        path noise (0 for the last centimetres of a grasp).
        """
        step_limit = (self.operator.speed if speed is None else speed) * MAX_DXYZ
        start = self.grip_pos(env) if origin is None else np.asarray(origin, float)
        delta = np.asarray(goal, float) - start
        norm = np.linalg.norm(delta)
        if norm > step_limit:
            delta *= step_limit / norm
        if self.operator.path_noise:
            delta = delta + noise * self.rng.normal(0.0, self.operator.path_noise, 3)
        rot = np.zeros(3) if rotation is None else np.asarray(rotation, float)
        return np.r_[delta, rot, gripper].astype(np.float32)

    def still(self, gripper: float) -> np.ndarray:
        """Action that keeps the arm where it is."""
        return np.array([0, 0, 0, 0, 0, 0, gripper], np.float32)
