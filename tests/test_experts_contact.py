"""Scripted contact-skill experts (chapter 2; paper §4, App. B): push, drag, knock-over, stand-upright, wipe, circle.

One representative task per skill succeeds on a fixed seed with 4-5
distractors (wipe: on the table, in a bowl and in the tray); same seed -> same
actions; the drag expert re-plans when its object is teleported before the grasp.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from bcz_lib.experts import contact, contact_base
from bcz_lib.operators import OPERATORS
from bcz_lib.sim.env import make_env
from bcz_lib.tasks import get_task


def _episode(sentence: str, seed: int, disturb=None) -> tuple[bool, list[np.ndarray]]:
    task = get_task(sentence)
    env = make_env(task, distractors="4-5", robot=seed % 12, seed=seed, render_images=False)
    env.reset(seed=seed)
    expert = contact.EXPERTS[task.skill](task, OPERATORS[seed % 7], seed=seed)
    expert.reset(env)
    actions, done = [], False
    while True:
        if disturb is not None:
            disturb(env, expert)
        a = expert.act(env)
        actions.append(a)
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            return bool(term), actions


@pytest.mark.parametrize("sentence", [
    "push red bowl across the table",
    "push tray across the table",  # the hand's lead inside the tray stays within reach
    "drag the pepper across the table",
    "knock the bottle over",
    "knock the eraser over",
    "stand the bottle upright",
    "wipe table surface with eraser",
    "wipe red bowl with sponge",
    "wipe tray with towel",
    "wipe red bowl with brush",  # too long for the bowl: head inside, tilted over the rim
    "move the arm in a circular motion",
    "drag the ceramic bowl in a circle",
])
def test_representative_task_succeeds(sentence: str) -> None:
    ok, actions = _episode(sentence, seed=0)
    assert ok, f"{sentence!r} failed in {len(actions)} steps"


def test_stand_upright_heading_avoids_the_wrist_side_obstacle() -> None:
    task = get_task("stand the bottle upright")
    env = make_env(task, distractors="4-5", robot=0, seed=17, render_images=False)
    env.reset(seed=17)
    expert = contact.EXPERTS[task.skill](task, OPERATORS[17 % 7], seed=17)
    expert.reset(env)
    state = env.world_state()
    grip = state.objects["bottle"].pos.copy()
    off = expert.choose_turn(state, grip)
    assert off in expert.TURN_CANDIDATES
    assert expert.turn_scores[off] == max(expert.turn_scores.values())


def test_clear_direction_keeps_the_hands_lead_within_reach() -> None:
    env = make_env("push tray across the table", distractors="4-5", robot=5, seed=5, render_images=False)
    env.reset(seed=5)
    state = env.world_state()
    tray = state.objects["tray"]
    lead = contact_base.container_lead(tray)
    d = contact_base.clear_direction(state, "tray", 0.24, lead=lead)
    hand = tray.pos[:2] + d * (0.24 + lead)
    assert np.linalg.norm(hand) <= contact_base.HAND_REACH + 0.02


def test_experts_cover_the_contact_skills() -> None:
    assert set(contact.EXPERTS) == {"push", "drag", "knock-over", "stand-upright", "wipe", "circle"}


def test_same_seed_same_actions() -> None:
    _, first = _episode("push red bowl across the table", seed=3)
    _, second = _episode("push red bowl across the table", seed=3)
    assert len(first) == len(second)
    assert all(np.array_equal(a, b) for a, b in zip(first, second))


def test_drag_replans_after_the_object_is_teleported() -> None:
    moved = {}

    def disturb(env, expert) -> None:
        if env.steps == 8 and not moved:
            state = env.world_state()
            pepper = state.objects["pepper"]
            # the clearest 8 cm hop: the expert must notice and re-approach
            d = contact_base.clear_direction(state, "pepper", 0.08)
            new = pepper.pos.copy()
            new[:2] += d * 0.08
            env.set_object_pose("pepper", new, pepper.quat)
            moved["to"] = new

    ok, _ = _episode("drag the pepper across the table", seed=0, disturb=disturb)
    assert moved and ok
