"""A tiny scripted-motion helper for chapter 1 (paper App. B: how actions move the arm).

:func:`move_to` drives the grip point towards a position with proportional
delta actions (clipped to the per-step limit by the controller) while holding a
gripper command; :func:`pick_up` chains a few of them into a top-down grasp and
lift of one object. The task experts of chapter 2 are richer; these exist so
chapter 1 can show the action space doing something real.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from bcz_lib.sim.controller import MAX_DXYZ

if TYPE_CHECKING:
    from bcz_lib.exercises import Grade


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


REACH_TARGETS = ((0.50, 0.10, 0.20), (0.40, -0.15, 0.12), (0.60, 0.05, 0.30))
REACH_TOLERANCE = 0.005  # metres
REACH_MAX_STEPS = 40  # control steps per target (4 s at 10 Hz)


def check_reach(answer) -> "Grade":  # noqa: ANN001 - a callable (env, target) -> None
    """Grade a reader's ``reach(env, target)`` that drives the grip point to ``target`` (ch 1 exercise 1.2).

    The reader's function gets a fresh environment and a world-frame target
    (metres) and must step ``env`` with BC-Z actions until the grip point is
    within :data:`REACH_TOLERANCE` of it, in at most :data:`REACH_MAX_STEPS`
    control steps. The reference solution is :func:`move_to`.
    """
    from bcz_lib.exercises import Grade
    from bcz_lib.sim.env import make_env

    name = "reach a target with the IK controller"
    env = make_env("move the arm in a circular motion", distractors=0, seed=0, image_size=16, render_images=False)
    try:
        for target in REACH_TARGETS:
            env.reset(seed=0)
            try:
                answer(env, np.array(target))
            except NotImplementedError:
                return Grade(name, False, "not attempted yet: replace the `raise NotImplementedError` in the stub.")
            except Exception as error:  # a reader's bug is reported, never raised
                return Grade(name, False, f"your function raised {type(error).__name__}: {error} for target {target}.")
            error = float(np.linalg.norm(env.data.site_xpos[env.scene.grip_site] - target))
            if error > REACH_TOLERANCE:
                return Grade(name, False, f"for target {target} the grip point ended {1000 * error:.1f} mm away "
                                          f"(needs < {1000 * REACH_TOLERANCE:.0f} mm). Hint: step with the "
                                          "remaining error as dx, dy, dz, capped at 5 cm per step.")
            if env.steps > REACH_MAX_STEPS:
                return Grade(name, False, f"for target {target} you took {env.steps} steps "
                                          f"(at most {REACH_MAX_STEPS}). Hint: move by the full error each step.")
        return Grade(name, True, f"all {len(REACH_TARGETS)} targets reached within "
                                 f"{1000 * REACH_TOLERANCE:.0f} mm.")
    finally:
        env.close()
