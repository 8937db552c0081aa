"""Tests of re-simulating episodes and of the retrace check (chapter 3; paper §5.2, App. C)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import dataclasses  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bcz_lib.collect import make_expert  # noqa: E402
from bcz_lib.labels import commanded_poses, labels_for_episode  # noqa: E402
from bcz_lib.replay import label_actions, replay_episode, retrace_table  # noqa: E402
from bcz_lib.sim.controller import WORKSPACE_LOW, clip_action  # noqa: E402
from bcz_lib.sim.env import make_env  # noqa: E402
from bcz_lib.teleop import TeleopSession, record_scripted  # noqa: E402

TASK = "knock the bottle over"  # the shortest real demo of the 21-task family (about 20 steps)


@pytest.fixture(scope="module")
def demo():
    env = make_env(TASK, distractors=1, seed=11, image_size=32)
    try:
        session = TeleopSession(env, operator="finn", kind="expert")
        rec = record_scripted(session, make_expert("scripted", TASK, "finn", 11), seed=11)
    finally:
        env.close()
    assert rec.success, "the scripted expert should succeed on this seed"
    return rec.episode


def test_recorded_actions_replay_exactly(demo):
    rep = replay_episode(demo)
    assert rep.joint_error < 1e-6  # deterministic simulation: the same seed and actions give the same joints
    assert rep.success
    assert rep.joints.shape == (demo.length + 1, 7) and len(rep.qpos) == demo.length + 1 and rep.env is None


def test_commanded_poses_integrate_the_clipped_commands(demo):
    pos, quat = commanded_poses(demo.ee_pos, demo.ee_quat, demo.actions)
    assert pos.shape == (demo.length + 1, 3) and quat.shape == (demo.length + 1, 4)
    np.testing.assert_allclose(pos[0], demo.ee_pos[0], atol=1e-6)  # the controller is reset on the measured pose
    lab = labels_for_episode(demo, "fixed", n=1)  # pose_target="command" is the default
    for t in range(demo.length):
        np.testing.assert_allclose(lab.action[t, :6], clip_action(demo.actions[t])[:6], atol=2e-5)
    measured = labels_for_episode(demo, "fixed", n=1, pose_target="measured")
    lag = np.abs(measured.action[:-1, :3] - lab.action[:-1, :3]).max()
    assert lag > 2e-3  # the servos trail their target: measured differences are not the commands


def test_commanded_labels_retrace_the_demo_and_measured_ones_do_not(demo):
    cmd = replay_episode(demo, label_actions(demo, hold_steps=0, mode="fixed", n=1))
    meas = replay_episode(demo, label_actions(demo, hold_steps=0, mode="fixed", n=1, pose_target="measured"))
    assert cmd.success and cmd.joint_error < 1e-3  # float32 labels: 1e-4 rad
    final = np.asarray(demo.ee_pos[-1], float)
    assert np.linalg.norm(meas.ee_pos[-1] - final) > 10 * np.linalg.norm(cmd.ee_pos[-1] - final)


def test_label_actions_hold_the_last_closure(demo):
    acts = label_actions(demo, hold_steps=4)
    assert acts.shape == (demo.length + 4, 7)
    np.testing.assert_array_equal(acts[-4:, :6], 0.0)
    assert np.all(acts[-4:, 6] == acts[-5, 6])


def test_retrace_table_reports_each_labelling(demo):
    table = retrace_table([demo], {"recorded": None, "n1": {"mode": "fixed", "n": 1}})
    assert table["recorded"]["success"] == 1.0 and table["n1"]["success"] == 1.0
    assert table["n1"]["episodes"] == 1 and table["n1"]["final_error_m"] < 1e-3


def test_replay_refuses_an_episode_without_seed(demo):
    no_seed = dataclasses.replace(demo, metadata={k: v for k, v in demo.metadata.items() if k != "seed"})
    with pytest.raises(ValueError, match="no seed"):
        replay_episode(no_seed)
    with pytest.raises(ValueError, match=r"shape \(K, 7\)"):
        replay_episode(demo, np.zeros((3, 6)))


def test_commanded_poses_refuse_mismatched_actions(demo):
    with pytest.raises(ValueError, match="actions must have shape"):
        commanded_poses(demo.ee_pos, demo.ee_quat, demo.actions[:-1])
    assert WORKSPACE_LOW[2] > 0  # labels are not clipped to the workspace; the controller clips when executing
