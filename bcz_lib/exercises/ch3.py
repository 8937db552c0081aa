"""Chapter 3's exercise graders: horizons, state differences, action targets, still labels (paper §5.2, App. C).

Each grader compares a reader's function with its reference in
:mod:`bcz_lib.labels` (:func:`~bcz_lib.labels.adaptive_horizons`,
:func:`~bcz_lib.labels.state_difference`, :func:`~bcz_lib.labels.action_targets`,
:func:`~bcz_lib.labels.still_fraction`) on small hand-made episodes first, then
on random ones from :func:`synthetic_episode` (moves, pauses, slow drifts and
gripper changes).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from bcz_lib.exercises import Grade, grade
from bcz_lib.labels import (action_targets, adaptive_horizons, fixed_horizons, state_difference,
                            still_fraction)


def _random_quat(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def _axis_angle_quat(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]


def synthetic_episode(rng: np.random.Generator, T: int, J: int = 7) -> dict[str, np.ndarray]:
    """A random episode with moves, pauses (exactly repeated states), slow drifts and gripper changes."""
    kinds = rng.choice(["move", "pause", "drift", "grip"], size=T - 1, p=[0.45, 0.25, 0.15, 0.15])
    joints, grip = [np.round(rng.uniform(-1, 1, J), 3)], [0.0]
    pos, quat = [rng.uniform([0.3, -0.2, 0.05], [0.7, 0.2, 0.4])], [_random_quat(rng)]
    for kind in kinds:
        scale = {"move": 0.04, "pause": 0.0, "drift": 0.004, "grip": 0.002}[kind]
        joints.append(np.round(joints[-1] + rng.normal(0, scale, J), 4))
        grip.append(float(np.clip(grip[-1] + (rng.choice([-0.6, 0.6]) if kind == "grip" else 0.0)
                                  + rng.normal(0, 0.003 if kind != "pause" else 0.0), 0, 1)))
        pos.append(pos[-1] + rng.normal(0, scale / 2, 3))
        turn = _axis_angle_quat(rng.normal(size=3), rng.normal(0, 5 * scale))
        w1, v1, w2, v2 = turn[0], turn[1:], quat[-1][0], quat[-1][1:]
        quat.append(np.r_[w1 * w2 - v1 @ v2, w1 * v2 + w2 * v1 + np.cross(v1, v2)])  # world-frame turn
    return {"joints": np.array(joints), "gripper": np.array(grip), "ee_pos": np.array(pos),
            "ee_quat": np.array(quat)}


def _horizon_cases() -> list[tuple[Any, ...]]:
    """Small hand-made cases first (short messages), then ties, ends of episodes, random episodes."""
    still = np.zeros((4, 2))
    cases: list[tuple[Any, ...]] = [
        (np.array([[0.0], [0.1], [0.2], [0.3]]), np.zeros(4), 0.05, 0.01),  # always moving: N = 1, last 0
        (still, np.zeros(4), 0.05, 0.01),  # nothing moves: every label discarded
        (np.array([[0.0], [0.03], [0.06], [0.09], [0.12]]), np.zeros(5), 0.05, 0.01),  # slow: N = 2
        (np.zeros((5, 1)), np.array([0.0, 0.0, 0.0, 1.0, 1.0]), 0.05, 0.01),  # the gripper closes
        (np.array([[0.0], [0.05], [0.1]]), np.array([0.0, 0.25, 0.5]), 0.05, 0.25),  # exact ties: not a move
        (np.array([[0.0, 0.0], [0.03, 0.04], [0.03, 0.04], [0.06, 0.08]]), np.zeros(4), 0.05, 0.01),  # L2 tie
        (np.array([[0.0], [0.0], [0.001], [0.001]]), np.array([0.0, 0.0, 0.0, 0.002]), 0.0, 0.0),  # zero thresholds
        (np.zeros((1, 7)), np.zeros(1), 0.05, 0.01),  # a single state
    ]
    rng = np.random.default_rng(3)
    for T in (8, 12, 20, 40):
        ep = synthetic_episode(rng, T)
        cases.append((ep["joints"], ep["gripper"], 0.05, 0.01))
    ep = synthetic_episode(rng, 30)
    cases.append((ep["joints"], ep["gripper"], 0.1, 0.3))
    return cases


def check_adaptive_horizons(fn: Callable[..., Any]) -> Grade:
    """Chapter 3's exercise: grade a reader's ``adaptive_horizons(joint_positions, gripper, joint_threshold, gripper_threshold)``.

    Compared with :func:`adaptive_horizons` on tiny hand-made episodes (constant
    motion, no motion, a slow drift, a gripper change, values exactly at the
    thresholds, zero thresholds, a single state) and on random episodes with
    pauses and gripper changes (paper App. C).
    """
    return grade("adaptive_horizons", fn, adaptive_horizons, _horizon_cases(),
                 hint="start at N = 1 for every state, compare state t+N with state t itself (not with t+N-1), "
                      "use strict '>' for both thresholds, and return 0 when no later state moves enough.")


def _comparable(result: Any) -> dict[str, np.ndarray]:
    """A result of ``action_targets`` (an :class:`ActionTargets` or a dict with its keys), masked entries zeroed."""
    get = result.get if isinstance(result, Mapping) else lambda k: getattr(result, k)
    keep = np.asarray(get("keep"), dtype=bool)
    mask = np.asarray(get("trajectory_mask"), dtype=bool)
    action = np.asarray(get("action"), dtype=np.float64)
    trajectory = np.asarray(get("trajectory"), dtype=np.float64)
    return {"keep": keep, "action": np.where(keep[:, None], action, 0.0), "trajectory_mask": mask,
            "trajectory": np.where(mask[..., None], trajectory, 0.0)}


def _target_cases() -> list[tuple[Any, ...]]:
    """(ee_pos, ee_quat, gripper, horizons, trajectory_length) cases, simplest first."""
    yaw = np.array([0.0, 0.2, 0.5, 0.5])
    down = np.stack([np.zeros(4), np.cos(yaw / 2), np.sin(yaw / 2), np.zeros(4)], axis=1)  # Rz(yaw) @ Rx(pi)
    cases: list[tuple[Any, ...]] = [
        (np.array([[0.5, 0.0, 0.2], [0.52, 0.0, 0.2], [0.55, 0.01, 0.2], [0.55, 0.01, 0.2]]),
         down, np.array([0.0, 0.0, 1.0, 1.0]), np.array([1, 1, 0, 0]), 3),
        (np.array([[0.5, 0.0, 0.2], [0.52, 0.0, 0.2], [0.55, 0.01, 0.2], [0.55, 0.01, 0.2]]),
         down, np.array([0.0, 0.0, 1.0, 1.0]), np.array([2, 1, 1, 0]), 3),
    ]
    rng = np.random.default_rng(5)
    for T, length in ((10, 10), (16, 4), (30, 10)):
        ep = synthetic_episode(rng, T)
        horizons = adaptive_horizons(ep["joints"], ep["gripper"])
        cases.append((ep["ee_pos"], ep["ee_quat"], ep["gripper"], horizons, length))
    ep = synthetic_episode(rng, 12)
    ep["ee_quat"][::2] *= -1  # the same orientations, written with the other sign
    cases.append((ep["ee_pos"], ep["ee_quat"], ep["gripper"], fixed_horizons(12, 3), 10))
    return cases


def check_action_targets(fn: Callable[..., Any]) -> Grade:
    """Chapter 3's exercise: grade a reader's ``action_targets(ee_pos, ee_quat, gripper, horizons, trajectory_length)``.

    The answer may return an :class:`ActionTargets` or a dict with at least
    ``keep``, ``action`` (T, 7), ``trajectory`` (T, L, 7) and
    ``trajectory_mask`` (T, L); values under a False mask are ignored. Cases: a
    4-state episode turning about the world z axis while pointing down (a
    body-frame axis-angle gets the sign wrong), random episodes with adaptive
    horizons, and quaternions written with either sign (paper §5.2, App. C).
    """
    hints = {
        "keep": "keep[t] is horizons[t] > 0.",
        "action": "XYZ is ee_pos[t+N] - ee_pos[t]; the rotation is the axis-angle of R[t+N] @ R[t].T (world frame), "
                  "the shorter way round (angle in [0, pi]); the gripper target is gripper[t+N].",
        "trajectory_mask": "the chain s_0 = t, s_(k+1) = s_k + horizons[s_k] runs out at the first s_k whose "
                           "horizon is 0; every later step is masked too.",
        "trajectory": "step k is the action from s_k to s_(k+1), relative to s_k (not to t), by the same rule as "
                      "`action`.",
    }
    cases = _target_cases()
    for field, hint in hints.items():  # one field at a time, so a message shows only the part that is wrong
        result = grade("action_targets", lambda *a, f=field: _comparable(fn(*a))[f],
                       lambda *a, f=field: _comparable(action_targets(*a))[f], cases, atol=1e-5, hint=hint)
        if not result.passed:
            if result.message.startswith("not attempted"):
                return result
            return Grade(result.exercise, False, f"`{field}` differs: {result.message}")
    return result


def _state_cases() -> list[tuple[Any, ...]]:
    pos, quat, grip, _, _ = _target_cases()[0]
    cases: list[tuple[Any, ...]] = [(pos, quat, grip, t, t_next) for t, t_next in ((0, 1), (1, 2), (0, 2), (2, 3))]
    ep = synthetic_episode(np.random.default_rng(7), 20)
    cases += [(ep["ee_pos"], ep["ee_quat"], ep["gripper"], t, t + n) for t, n in ((0, 5), (4, 1), (7, 12), (19, 0))]
    return cases


def check_state_difference(fn: Callable[..., Any]) -> Grade:
    """Chapter 3's exercise: grade a reader's ``state_difference(ee_pos, ee_quat, gripper, t, t_next)`` (one state's target).

    Compared with :func:`state_difference`: the 7-D action from state ``t`` to
    state ``t_next`` (paper §5.2).
    """
    return grade("state_difference", fn, state_difference, _state_cases(), atol=1e-5,
                 hint="[ee_pos[t_next] - ee_pos[t], axis-angle of R[t_next] @ R[t].T (world frame, angle in "
                      "[0, pi]), gripper[t_next]].")


def _still_cases() -> list[tuple[Any, ...]]:
    cases: list[tuple[Any, ...]] = [
        (np.array([[0.0], [0.1], [0.2], [0.3]]), np.zeros(4), 0.05, 0.01),  # always moving: 0
        (np.zeros((4, 2)), np.zeros(4), 0.05, 0.01),  # never moving: 1
        (np.array([[0.0], [0.03], [0.06], [0.09], [0.12]]), np.zeros(5), 0.05, 0.01),  # slow: every step is still
        (np.zeros((5, 1)), np.array([0.0, 0.0, 0.0, 1.0, 1.0]), 0.05, 0.01),  # only the gripper moves, once
        (np.array([[0.0], [0.05], [0.1]]), np.array([0.0, 0.25, 0.5]), 0.05, 0.25),  # exact ties are still
    ]
    rng = np.random.default_rng(5)
    for T in (10, 25, 40):
        ep = synthetic_episode(rng, T)
        cases.append((ep["joints"], ep["gripper"], 0.05, 0.01))
    return cases


def check_still_fraction(fn: Callable[..., Any]) -> Grade:
    """Chapter 3's label-ablation exercise: grade a reader's ``still_fraction(joint_positions, gripper, jt, gt)``."""
    return grade("still_fraction", fn, still_fraction, _still_cases(), atol=1e-9,
                 hint="compare each state with the *next* one (np.diff), a move is strictly above a threshold, "
                      "and average over the T - 1 labelled states.")


__all__ = ["check_action_targets", "check_adaptive_horizons", "check_state_difference", "check_still_fraction",
           "synthetic_episode"]
