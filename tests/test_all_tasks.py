"""Every one of the 128 tasks constructs, renders and reports success correctly (chapter 1).

For each task: the scene builds, the head camera renders a non-blank image, and
the success detector says "not done" at the start and after a step of doing
nothing. Then, for every skill whose goal can be *placed* by teleporting objects
(pick-place, stack, push, knock-over, stand-upright), the goal
configuration is set up in the simulator and physics must settle into a state
the detector accepts; the arm-driven skills get a short scripted motion where a
plain one suffices (grasping small objects, the arm circle). Wiping, dragging (the
bowl circle included) and rim grasps need the scripted experts and are tested with them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bcz_lib import make_env
from bcz_lib.sim import motion
from bcz_lib.sim.objects import TABLE_SURFACE, object_spec
from bcz_lib.tasks import all_tasks

ALL = all_tasks()
IDLE = np.array([0, 0, 0, 0, 0, 0, 0], np.float32)
LYING = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)  # 90 degrees about x
UPSIDE_DOWN = (0.0, 1.0, 0.0, 0.0)  # 180 degrees about x


def _idle(env, steps: int) -> bool:
    """Step with no motion and an open gripper; True if the detector fired."""
    for _ in range(steps):
        _, _, terminated, _, info = env.step(IDLE)
        if info["success"]:
            return True
        if terminated:
            return False
    return False


def _park_arm_high(env) -> None:
    motion.move_to(env, [0.45, 0.0, 0.35], 0.0, max_steps=15)


def _top_of(env, name: str) -> np.ndarray:
    obj = env.world_state().objects[name]
    return np.asarray(obj.pos, float)


def _place_inside(env, name: str, container: str) -> None:
    """Drop ``name`` into ``container``; an object longer than the opening goes in leaning."""
    spec, box = object_spec(name), object_spec(container)
    c = box.container
    base = _top_of(env, container)
    opening = c.inner_radius if c.inner_radius is not None else min(c.inner_half_xy)
    half_length = float(spec.half_size[0])
    if half_length <= opening:
        z = base[2] + c.floor_z + spec.half_size[2] + 0.01
        env.set_object_pose(name, [base[0], base[1], z])
        return
    # Longer than the opening: its foot against the inside of one wall, leaning on the far
    # rim of a bowl; standing almost upright in a tall cup (leaning on a cup's rim tips it).
    rim = c.wall_height + 0.01
    tall = c.wall_height > opening
    pitch = math.radians(80) if tall else math.atan2(rim, 2 * opening)
    offset = 0.0 if tall else -opening + half_length * math.cos(pitch) + 0.005
    z = base[2] + c.floor_z + half_length * math.sin(pitch) + spec.half_size[2] + 0.005
    quat = (math.cos(pitch / 2), 0.0, -math.sin(pitch / 2), 0.0)  # tilt the +x end up
    env.set_object_pose(name, [base[0] + offset, base[1], z], quat)


def _stack_on(env, upper: str, lower: str) -> None:
    """Put ``upper`` on ``lower`` the way StackExpert does: nested when it fits through the
    opening (the bowls), else centred on top, resting on the rim (the cups are too close in
    size to nest: the plastic cup is wider than the paper cup's opening)."""
    c = object_spec(lower).container
    outer = float(min(object_spec(upper).half_size[:2]))
    if c.inner_radius is not None and outer < c.inner_radius:
        _place_inside(env, upper, lower)
        return
    base = _top_of(env, lower)
    z = base[2] + object_spec(lower).half_size[2] + object_spec(upper).half_size[2] + 0.003
    env.set_object_pose(upper, [base[0], base[1], z])


@pytest.mark.parametrize("task", ALL, ids=[t.sentence for t in ALL])
def test_task_builds_renders_and_starts_unsolved(task):
    env = make_env(task, distractors="4-5", seed=3, image_size=64)
    try:
        obs, info = env.reset()
        image = obs["image"]
        assert image.shape == (64, 64, 3) and image.dtype == np.uint8
        assert image.std() > 5, "the head camera shows a blank image"
        assert not info["success"]
        names = set(env.world_state().objects)
        for needed in task.objects + ((task.target,) if task.target not in (None, TABLE_SURFACE) else ()):
            assert needed in names
        assert not _idle(env, 2), "a task must not be solved by doing nothing"
    finally:
        env.close()


PLACEABLE = [t for t in ALL if t.skill in ("pick-place", "stack", "push", "knock-over", "stand-upright")]


@pytest.mark.parametrize("task", PLACEABLE, ids=[t.sentence for t in PLACEABLE])
def test_goal_configuration_is_detected(task):
    env = make_env(task, distractors=0, seed=5, image_size=64)
    try:
        env.reset()
        _park_arm_high(env)
        obj = task.objects[0]
        if task.skill == "pick-place" and task.relation == "in" and task.target == TABLE_SURFACE:
            start = _top_of(env, obj)
            # "lifted once, then put down elsewhere": raise it, then drop it 15 cm away
            env.set_object_pose(obj, start + [0, 0, 0.2])
            _idle(env, 1)
            away = np.array([0.45, -0.2 if start[1] > 0 else 0.2, start[2] + 0.02])
            env.set_object_pose(obj, away)
        elif task.skill == "pick-place" and task.relation == "in":
            _place_inside(env, obj, task.target)
        elif task.skill == "pick-place" and task.relation == "on":
            base = _top_of(env, task.target)
            z = base[2] + object_spec(task.target).half_size[2] + object_spec(obj).half_size[2] + 0.005
            env.set_object_pose(obj, [base[0], base[1], z])
        elif task.skill == "pick-place" and task.relation == "over":
            base = _top_of(env, task.target)
            env.set_object_pose(obj, [base[0], base[1], object_spec(obj).half_size[2] + 0.002], UPSIDE_DOWN)
        elif task.skill == "stack":
            order = sorted(task.objects, key=lambda n: -object_spec(n).container.inner_radius)
            if task.target is not None:
                _place_inside(env, order[0], task.target)
                _idle(env, 3)
            for lower, upper in zip(order, order[1:]):
                _stack_on(env, upper, lower)
                _idle(env, 3)
        elif task.skill == "push":
            start = _top_of(env, obj)
            env.set_object_pose(obj, [start[0], start[1] + (-0.2 if start[1] > 0 else 0.2), start[2]],
                                env.world_state().objects[obj].quat)
        elif task.skill == "knock-over":
            start = _top_of(env, obj)
            env.set_object_pose(obj, [start[0], start[1], object_spec(obj).half_size[1] + 0.005], LYING)
        elif task.skill == "stand-upright":
            start = _top_of(env, obj)
            env.set_object_pose(obj, [start[0], start[1], object_spec(obj).half_size[2] + 0.002])
        assert _idle(env, 30), f"{task.sentence!r}: the goal configuration was not detected"
    finally:
        env.close()


@pytest.mark.parametrize("sentence", ["pick up apple", "pick up pepper", "pick up bottle", "pick up grapes"])
def test_scripted_pick_up_is_a_grasp_success(sentence):
    env = make_env(sentence, distractors=0, seed=1, image_size=64)
    try:
        env.reset()
        name = env.task.objects[0]
        frames = motion.pick_up(env, name)
        state = env.world_state()
        assert state.held(name)
        assert env._detector.succeeded, f"lifted {name} but the grasp detector did not fire"
        assert len(frames) < env.max_steps
    finally:
        env.close()


def test_arm_circle_is_detected():
    env = make_env("move the arm in a circular motion", distractors=0, seed=2, image_size=64)
    try:
        env.reset()
        centre = np.array([0.45, 0.0, 0.25])
        motion.move_to(env, centre + [0.08, 0, 0], 0.0)
        done = False
        for k in range(1, 60):
            angle = 2 * math.pi * k / 40
            target = centre + 0.08 * np.array([math.cos(angle), math.sin(angle), 0.0])
            frames = motion.move_to(env, target, 0.0, max_steps=2)
            done = done or env._detector.succeeded
        assert done and env._detector.succeeded
    finally:
        env.close()
