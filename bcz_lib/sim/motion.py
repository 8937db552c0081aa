"""A tiny scripted-motion helper for chapter 1 (paper App. B: how actions move the arm).

:func:`move_to` drives the grip point towards a position with proportional
delta actions (clipped to the per-step limit by the controller) while holding a
gripper command; :func:`pick_up` chains a few of them into a top-down grasp and
lift of one object. The task experts of chapter 2 are richer; these exist so
chapter 1 can show the action space doing something real.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from bcz_lib.sim.controller import MAX_DXYZ


def move_to(env, pos: Sequence[float], gripper: float, *, tol: float = 0.003, max_steps: int = 40,
            gain: float = 1.0) -> list[dict]:
    """Step ``env`` towards grip position ``pos`` (world, metres) with closure ``gripper``.

    Stops when within ``tol`` metres (after at least one step) or after
    ``max_steps``. Returns the list of observations, one per step.
    """
    goal = np.asarray(pos, float)
    frames = []
    for _ in range(max_steps):
        err = goal - env.data.site_xpos[env.scene.grip_site]
        delta = gain * err
        n = np.linalg.norm(delta)
        if n > MAX_DXYZ:
            delta *= MAX_DXYZ / n
        obs, _, terminated, truncated, _ = env.step(np.r_[delta, 0.0, 0.0, 0.0, gripper].astype(np.float32))
        frames.append(obs)
        if np.linalg.norm(goal - env.data.site_xpos[env.scene.grip_site]) < tol or terminated or truncated:
            break
    return frames


def hold(env, gripper: float, steps: int) -> list[dict]:
    """Keep the arm where it is for ``steps`` control steps with closure ``gripper``."""
    return [env.step(np.array([0, 0, 0, 0, 0, 0, gripper], np.float32))[0] for _ in range(steps)]


def pick_up(env, name: str, *, lift: float = 0.15) -> list[dict]:
    """Top-down grasp of object ``name`` and lift by ``lift`` metres; returns the observations."""
    obj = env.world_state().objects[name]
    above = obj.pos + np.array([0.0, 0.0, obj.half_size[2] + 0.08])
    grasp = obj.pos + np.array([0.0, 0.0, max(0.0, 0.015 - (obj.pos[2] - env.world_state().table_height))])
    grasp[2] = max(grasp[2], env.world_state().table_height + 0.012)
    frames = move_to(env, above, 0.0)
    frames += move_to(env, grasp, 0.0, tol=0.004)
    frames += hold(env, 1.0, 8)
    frames += move_to(env, grasp + np.array([0.0, 0.0, lift]), 1.0)
    return frames
