"""Chapter 1's exercise graders: a knock-over detector and a reach with the IK controller (paper App. B).

Exercise 1.1 grades a reader's ``knocked_over(start, now)`` against
:func:`bcz_lib.success.knocked_over`; exercise 1.2 a reader's ``reach(env,
target)``, whose reference is :func:`bcz_lib.sim.motion.move_to`, on the
targets :data:`REACH_TARGETS` (the chapter's demonstration reaches them too).
"""

from __future__ import annotations

import math

import numpy as np

from bcz_lib.exercises import Grade, grade
from bcz_lib.world_state import ObjectState
from bcz_lib.success import knocked_over


def _tilted(name: str, degrees: float, about: str = "x") -> ObjectState:
    """An object tilted by ``degrees`` about a horizontal axis (for exercise cases)."""
    half = math.radians(degrees) / 2
    axis = {"x": (1.0, 0.0), "y": (0.0, 1.0)}[about]
    quat = np.array([math.cos(half), axis[0] * math.sin(half), axis[1] * math.sin(half), 0.0])
    return ObjectState(name, np.zeros(3), quat, np.zeros(3), np.array([0.03, 0.03, 0.1]))


def check_knocked_over(answer) -> Grade:  # noqa: ANN001 - any callable (start, now) -> bool
    """Grade a reader's ``knocked_over(start, now) -> bool`` (chapter 1 exercise 1.1)."""
    cases = [
        (_tilted("bottle", 0), _tilted("bottle", 90)),  # upright -> lying: knocked over
        (_tilted("bottle", 0), _tilted("bottle", 30, "y")),  # rocking, not over
        (_tilted("eraser", 0), _tilted("eraser", 61, "y")),  # just past the tipping threshold
        (_tilted("eraser", 0), _tilted("eraser", 59)),  # just short of it
        (_tilted("bottle", 80), _tilted("bottle", 95)),  # started lying: not knocked over by us
        (_tilted("bottle", 10), _tilted("bottle", 170)),  # upside down counts
        (_tilted("bottle", 20), _tilted("bottle", 64, "y")),  # tilt grew by only 44 degrees
    ]
    return grade("knock-over detector", answer, knocked_over, cases,
                 hint="compare ObjectState.tilt (radians) with 60 degrees, and require a growth of 45 "
                      "degrees since the start.",
                 describe=lambda start, now: f"(start tilt {math.degrees(start.tilt):.0f} deg, "
                                             f"now tilt {math.degrees(now.tilt):.0f} deg)")


REACH_TARGETS = ((0.50, 0.10, 0.20), (0.40, -0.15, 0.12), (0.60, 0.05, 0.30))
REACH_TOLERANCE = 0.005  # metres
REACH_MAX_STEPS = 40  # control steps per target (4 s at 10 Hz)


def check_reach(answer) -> Grade:  # noqa: ANN001 - a callable (env, target) -> None
    """Grade a reader's ``reach(env, target)`` that drives the grip point to ``target`` (ch 1 exercise 1.2).

    The reader's function gets a fresh environment and a world-frame target
    (metres) and must step ``env`` with BC-Z actions until the grip point is
    within :data:`REACH_TOLERANCE` of it, in at most :data:`REACH_MAX_STEPS`
    control steps. The reference solution is :func:`bcz_lib.sim.motion.move_to`.
    """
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


__all__ = ["REACH_MAX_STEPS", "REACH_TARGETS", "REACH_TOLERANCE", "check_knocked_over", "check_reach"]
