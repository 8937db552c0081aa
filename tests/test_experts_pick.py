"""Tests of the scripted pick experts (chapter 2; paper §4, App. B): grasp, pick-place, stack.

Each representative task succeeds on a fixed seed with 4-5 distractors; an
expert whose object is knocked out of its hand re-grasps it; the same seed
gives the same actions.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bcz_lib.experts.base import yaw_for_axis  # noqa: E402
from bcz_lib.experts.grasping import clearance  # noqa: E402
from bcz_lib.experts.pick import EXPERTS, GraspExpert, PickPlaceExpert, StackExpert  # noqa: E402
from bcz_lib.operators import OPERATORS, get_operator  # noqa: E402
from bcz_lib.sim.env import make_env  # noqa: E402
from bcz_lib.tasks import get_task  # noqa: E402


def _run(sentence: str, seed: int, operator: str | None = None, hook=None) -> tuple[bool, list[np.ndarray], object]:
    task = get_task(sentence)
    env = make_env(task, distractors="4-5", robot=seed % 12, seed=seed, render_images=False)
    env.reset(seed=seed)
    expert = EXPERTS[task.skill](task, get_operator(operator or OPERATORS[seed % 7].name), seed)
    expert.reset(env)
    actions, info = [], {"success": False}
    for t in range(env.max_steps):
        if hook is not None:
            hook(env, expert, t)
        action = expert.act(env)
        actions.append(action)
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    env.close()
    return bool(info["success"]), actions, expert


@pytest.mark.parametrize("sentence,seed", [
    ("pick up apple", 0),  # top-down pick of a small object
    ("pick up the ceramic bowl", 1),  # rim grasp of a bowl
    ("place the pepper in the ceramic cup", 2),  # into a narrow cup
    ("place the eraser on the white sponge", 3),  # on an object
    ("place the ceramic cup over the eraser", 4),  # the cup over the eraser
    ("place banana in table surface", 5),  # a long object moved on the table
    ("stack bowls on top of each other", 6),  # one stack
])
def test_representative_tasks_succeed(sentence: str, seed: int) -> None:
    ok, actions, _ = _run(sentence, seed)
    assert ok, f"{sentence!r} failed on seed {seed} after {len(actions)} steps"


def test_expert_classes_by_skill() -> None:
    assert EXPERTS == {"grasp": GraspExpert, "pick-place": PickPlaceExpert, "stack": StackExpert}
    assert abs(yaw_for_axis(np.array([0.0, 1.0, 0.0]))) < 1e-9  # home closes along world y
    assert -np.pi / 2 <= yaw_for_axis(np.array([1.0, 0.0, 0.0])) < np.pi / 2


def test_regrasp_after_the_object_is_knocked_out_of_the_hand() -> None:
    """Teleport the held object away mid-carry: the expert notices and picks it up again."""
    events: dict[str, object] = {}

    def knock(env, expert, t: int) -> None:
        if "knocked" not in events and expert.phase == "carry":
            ws = env.world_state()
            spots = [np.array([x, y, 0.0]) for x in (0.4, 0.5, 0.6) for y in (-0.25, -0.1, 0.1, 0.25)]
            far = [p for p in spots if np.linalg.norm(p[:2] - ws.objects["pepper"].pos[:2]) > 0.12]
            spot = max(far, key=lambda p: clearance(ws, p, ("pepper",)))
            events["knocked"] = t
            env.set_object_pose("pepper", [spot[0], spot[1], ws.objects["pepper"].half_size[2] + 0.003])
        if "knocked" in events and "regrasp" not in events and expert.phase == "close":
            events["regrasp"] = t

    ok, actions, _ = _run("place the pepper in the ceramic bowl", 0, operator="ada", hook=knock)
    assert "knocked" in events and "regrasp" in events, events
    assert ok, f"no success after the knock (steps {len(actions)}, events {events})"


def test_same_seed_same_actions() -> None:
    _, first, _ = _run("place sponge in purple bowl", 3)
    _, second, _ = _run("place sponge in purple bowl", 3)
    assert len(first) == len(second)
    assert all(np.array_equal(a, b) for a, b in zip(first, second))
