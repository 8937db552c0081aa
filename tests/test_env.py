"""Tests of the Gymnasium environment, rendering and benchmarks (chapter 1; paper App. B)."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bcz_lib.sim.env import STEP_LIMITS, make_env, parse_distractors  # noqa: E402
from bcz_lib.tasks import Task  # noqa: E402

TASK = "place the bottle in the ceramic bowl"


@pytest.fixture(scope="module")
def env():
    e = make_env(TASK, seed=0, image_size=64)
    yield e
    e.close()


def test_check_env():
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    import bcz_lib

    made = gymnasium.make(bcz_lib.ENV_ID, task=TASK, seed=0, image_size=64)  # with its spec: every check runs
    try:
        check_env(made.unwrapped, skip_render_check=False)
    finally:
        made.close()


def test_observation_contents(env):
    obs, info = env.reset(seed=3)
    assert obs["image"].shape == (64, 64, 3) and obs["image"].dtype == np.uint8
    assert obs["image"].std() > 10  # not blank
    assert obs["ee_pos"].shape == (3,) and obs["ee_quat"].shape == (4,) and obs["joints"].shape == (7,)
    assert obs["gripper"][0] == pytest.approx(0.0, abs=0.01)  # open at reset
    assert set(info["objects"]) >= {"bottle", "ceramic bowl"} and len(info["objects"]) == 3
    big = env.render_frame(200, 150)
    assert big.shape == (150, 200, 3) and big.std() > 10


def test_same_seed_same_world():
    a, b = make_env(TASK, distractors="4-5", seed=7, image_size=64), make_env(TASK, distractors="4-5", seed=7,
                                                                              image_size=64)
    oa, ia = a.reset()
    ob, ib = b.reset()
    assert ia["objects"] == ib["objects"]
    assert np.array_equal(oa["image"], ob["image"])
    assert np.array_equal(a.data.qpos, b.data.qpos)
    act = np.array([0.02, -0.01, -0.03, 0.0, 0.0, 0.1, 0.5], np.float32)
    assert np.array_equal(a.step(act)[0]["image"], b.step(act)[0]["image"])
    oc, _ = a.reset(seed=8)
    assert not np.array_equal(oc["image"], oa["image"])
    a.close()
    b.close()


def test_nan_action_rejected_and_out_of_range_clipped(env):
    env.reset(seed=1)
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([np.nan, 0, 0, 0, 0, 0, 0], np.float32))
    _, _, _, _, info = env.step(np.array([0.5, 0, 0, 0, 0, 0, 2.0], np.float32))
    assert np.allclose(info["action"][:3], [0.05, 0, 0]) and info["action"][6] == 1.0


def test_distractor_counts_and_initial_conditions():
    assert parse_distractors(1) == (1, 1) and parse_distractors("4-5") == (4, 5)
    with pytest.raises(ValueError):
        parse_distractors(9)
    e = make_env(TASK, distractors="4-5", seed=2, image_size=64)
    _, info = e.reset()
    assert len(info["objects"]) in (6, 7)
    e.close()
    stand = Task("stand the bottle upright", "heldout", "stand-upright", ("bottle",))
    e = make_env(stand, distractors=0, seed=0, image_size=64)
    e.reset()
    assert e.world_state().objects["bottle"].tilt > 1.3  # lying on its side
    e.close()
    knock = Task("knock the bottle over", "heldout", "knock-over", ("bottle",))
    e = make_env(knock, distractors=0, seed=0, image_size=64)
    e.reset()
    assert e.world_state().objects["bottle"].tilt < 0.1 and e.max_steps == STEP_LIMITS["knock-over"]
    e.close()


def test_teleport_and_success_flag():
    e = make_env(TASK, distractors=0, seed=0, image_size=64)
    e.reset()
    bowl = e.world_state().objects["ceramic bowl"]
    e.set_object_pose("bottle", bowl.pos + [0.0, 0.0, 0.12])
    success = False
    for _ in range(10):
        _, _, terminated, _, info = e.step(np.array([0, 0, 0, 0, 0, 0, 0], np.float32))
        success |= info["success"]
        if terminated:
            break
    ws = e.world_state()
    assert np.linalg.norm(ws.objects["bottle"].pos[:2] - ws.objects["ceramic bowl"].pos[:2]) < 0.07
    assert success
    e.close()


def test_random_actions_no_nan(env):
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    lo, hi = env.action_space.low, env.action_space.high
    for _ in range(40):
        _, _, term, trunc, info = env.step(lo + rng.random(7) * (hi - lo))
        assert np.all(np.isfinite(env.data.qpos)) and not info["unstable"]
        if term or trunc:
            env.reset()


def test_pick_up_helper():
    from bcz_lib.sim.motion import pick_up

    e = make_env("pick up apple", distractors=0, seed=1, image_size=64)
    e.reset()
    z0 = e.world_state().objects["apple"].pos[2]
    pick_up(e, "apple")
    ws = e.world_state()
    assert ws.objects["apple"].pos[2] - z0 > 0.04 and ws.held("apple")
    e.close()


def test_bench_cli_json(capsys):
    from bcz_lib.commands import main

    assert main(["bench", "env", "--json", "--steps", "5", "--sizes", "64"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(res["ratio_to_ceiling"]) == {"64"} and res["steps_per_s"]["64"] > 0
    assert main(["bench", "stability", "--json", "--steps", "30", "--episode-steps", "15"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["nan"] == 0 and res["unstable"] == 0 and res["steps"] == 30


def test_a_narrower_head_camera_puts_more_pixels_on_the_table() -> None:
    from bcz_lib.camera_projection import project_points
    from bcz_lib.sim.variation import SPAWN_X, SPAWN_Y

    corners = np.array([[x, y, 0.0] for x in SPAWN_X for y in SPAWN_Y])
    spans, images = {}, {}
    for fovy in (50.0, 40.0):
        env = make_env("place the bottle in the ceramic bowl", distractors=1, robot=3, seed=5, image_size=72,
                       camera_fovy=fovy)
        obs, _ = env.reset(seed=5)
        uv = project_points(env.model, env.data, corners, 72).uv
        spans[fovy], images[fovy] = np.ptp(uv, axis=0), obs["image"]
        env.close()
    np.testing.assert_allclose(spans[40.0] / spans[50.0], np.tan(np.radians(25)) / np.tan(np.radians(20)), rtol=0.1)
    assert not np.array_equal(images[40.0], images[50.0])
    with pytest.raises(ValueError, match="camera_fovy must be in 10..90 degrees"):
        make_env("place the bottle in the ceramic bowl", camera_fovy=120)


def test_gymnasium_make_builds_every_task_sentence_with_a_spec_and_check_env_is_silent():
    import warnings

    import gymnasium
    from gymnasium.utils.env_checker import check_env

    import bcz_lib
    from bcz_lib.tasks import all_tasks

    sentences = [t.sentence for t in all_tasks()]
    assert len(sentences) == 128 and bcz_lib.ENV_ID in gymnasium.registry
    for i, sentence in enumerate(sentences):  # no rendering: no GL context is made
        env = gymnasium.make(bcz_lib.ENV_ID, task=sentence, distractors=i % 6, robot=i % 12, seed=i,
                             render_images=False)
        obs, info = env.reset(seed=i)
        assert env.spec.id == bcz_lib.ENV_ID and env.unwrapped.task.sentence == sentence
        assert obs in env.observation_space and len(info["objects"]) >= len(env.unwrapped.task_objects)
        assert env.unwrapped._camera is None
        env.close()
    env = gymnasium.make("bcz_lib:bcz/Tabletop-v0", task=sentences[0], seed=0, image_size=64)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    env.close()
    assert not [str(w.message) for w in caught]  # no missing spec, nothing else
    with pytest.raises(KeyError, match="pick up the ceramic kettle"):
        gymnasium.make(bcz_lib.ENV_ID, task="pick up the ceramic kettle")
