"""Tests of the teleoperation session: the App. A buttons, clutch, trigger, autonomy (chapter 2; paper §4, App. A)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bcz_lib.catalog import Catalog  # noqa: E402
from bcz_lib.episodes import read_episode  # noqa: E402
from bcz_lib.sim.env import make_env  # noqa: E402
from bcz_lib.teleop import TeleopSession, record_scripted, teleop_widgets  # noqa: E402
from bcz_lib.tasks import heldout_tasks  # noqa: E402

TASK = "pick up the ceramic cup"
UP = np.array([0, 0, 0.01, 0, 0, 0, 0.3], np.float32)  # the person's command: up, gripper 0.3
POLICY = np.array([0.01, 0, 0, 0, 0, 0, 0.0], np.float32)  # the policy's action: +x, open


class ToPoint:
    """A tiny stand-in expert: move the grip point toward a fixed point, gripper open."""

    def __init__(self, goal):
        self.goal = np.asarray(goal, float)
        self.resets = 0

    def reset(self, env):
        self.resets += 1

    def act(self, env):
        d = self.goal - env.data.site_xpos[env.scene.grip_site]
        return np.r_[np.clip(d, -0.02, 0.02), 0, 0, 0, 0].astype(np.float32)


@pytest.fixture()
def env():
    e = make_env(TASK, seed=0, image_size=32, max_steps=12, distractors=1)
    yield e
    e.close()


def test_who_drives(env, tmp_path):
    s = TeleopSession(env, kind="hgdagger", operator="ada", policy=lambda obs: POLICY)
    s.reset(seed=1)
    s.press_a()  # start recording
    assert s.recording
    s.set_trigger(0.7)
    executed = s.step()  # manual mode, no clutch: the robot stays still, the gripper follows the trigger
    np.testing.assert_allclose(executed, [0, 0, 0, 0, 0, 0, 0.7], atol=1e-6)
    assert s.press_y() is True  # autonomy engaged
    np.testing.assert_allclose(s.step(), POLICY, atol=1e-6)
    np.testing.assert_allclose(s.step(policy_action=lambda obs: 2 * POLICY), 2 * POLICY, atol=1e-6)
    s.hold_clutch()  # the person overrides the policy
    np.testing.assert_allclose(s.step(UP), UP, atol=1e-6)
    assert s.trigger == pytest.approx(0.3)  # a 7-vector command carries the trigger
    np.testing.assert_allclose(s.step(UP[:6] * 2), np.r_[UP[:6] * 2, 0.3], atol=1e-6)  # 6-vector + trigger
    s.release_clutch()
    s.step()  # policy again
    s.hold_clutch()
    s.step(UP)  # second take-over
    s.release_clutch()
    s.press_y()
    assert not s.engaged
    rec = s.press_a()  # mark success
    assert rec is not None and rec.success and not s.recording and rec.path is None  # kept in memory
    e = rec.episode
    assert e.length == 7 and e.images.shape == (8, 32, 32, 3)
    np.testing.assert_array_equal(e.interventions, [0, 0, 0, 1, 1, 0, 1])
    np.testing.assert_array_equal(e.engaged, [0, 1, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(e.actions[3], UP)  # the commanded action
    assert rec.interventions == 2 and e.metadata["kind"] == "hgdagger" and e.metadata["seed"] == 1
    np.testing.assert_allclose(e.timestamps, np.arange(8) * 0.1)
    assert e.ee_pos[5, 2] > e.ee_pos[3, 2]  # the person's "up" moved the arm up
    with pytest.raises(ValueError, match="7-vector"):
        s.hold_clutch() or s.step(np.zeros(3))
    s.release_clutch()
    s.engage()
    s.policy = None
    with pytest.raises(RuntimeError, match="no policy"):
        s.step()


def test_buttons_write_to_catalog(env, tmp_path):
    cat = Catalog(tmp_path)
    s = TeleopSession(env, cat, operator="reader", kind="human")
    with pytest.raises(RuntimeError, match="reset"):
        s.step()
    assert s.press_x() is None  # nothing to stop
    s.press_a()  # not reset yet: A resets and starts
    s.hold_clutch()
    for _ in range(3):
        s.step(UP)
    rec = s.press_x()  # stop, failure
    assert rec is not None and not rec.success and rec.episode_id == 1 and rec.path.exists()
    s.press_a()
    s.step(UP)
    first_seed = s.seed
    rec = s.press_b()  # failure, then reset to a new scene
    assert rec is not None and not rec.success and s.seed != first_seed and not s.recording
    s.press_a()
    s.step(UP)
    s.step(UP)
    rec = s.press_a()  # success
    assert rec.success and rec.length == 2
    rows = cat.query("SELECT id, success, length, kind, operator, split, interventions FROM episodes ORDER BY id")
    assert rows == [(1, 0, 3, "human", "reader", "train", 0), (2, 0, 1, "human", "reader", "train", 0),
                    (3, 1, 2, "human", "reader", "train", 0)]
    assert read_episode(rec.path).interventions.all()  # every step was the person's
    assert cat.check().ok
    cat.close()


def test_record_scripted_and_heldout_split(tmp_path):
    task = heldout_tasks()[0].sentence
    env = make_env(task, seed=3, image_size=32, max_steps=6)
    cat = Catalog(tmp_path)
    s = TeleopSession(env, cat, operator="ada", kind="expert")
    assert s.split == "heldout-eval"
    expert = ToPoint([0.5, 0.0, 0.3])
    rec = record_scripted(s, expert, seed=5)
    assert expert.resets == 1 and rec.length == 6 and s.done
    assert rec.success == rec.episode.metadata["detector_success"]
    rec2 = record_scripted(s, expert, seed=5, mislabel=True)
    assert rec2.success != rec2.episode.metadata["detector_success"]
    np.testing.assert_array_equal(rec.episode.actions, rec2.episode.actions)  # same seed, same demo
    assert cat.query("SELECT DISTINCT split, task FROM episodes") == [("heldout-eval", task)]
    env.close()
    cat.close()


def test_widgets_drive_the_session(env, tmp_path):
    s = TeleopSession(env, Catalog(tmp_path), operator="reader")
    box = teleop_widgets(s)
    c = box.controls
    c["B"].click()  # reset
    c["A"].click()  # record
    c["clutch"].value = True
    c["dz"].value = 0.01
    c["trigger"].value = 1.0
    c["step"].click()
    c["step"].click()
    assert s.clutch_held and s.trigger == 1.0 and s.steps_recorded == 2
    c["A"].click()  # success
    assert s.last.success and s.last.length == 2 and s.last.episode_id == 1
    assert s.last.episode.actions[0][2] == pytest.approx(0.01) and s.last.episode.actions[0][6] == 1.0
    c["Y"].click()
    assert s.engaged
