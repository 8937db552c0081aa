"""Adaptive state differences and action targets (chapter 3; paper §5.2, App. C).

Property tests of :func:`bcz_lib.labels.adaptive_horizons` (the horizon is the
*first* future state past a threshold, and 0 exactly where there is none), the
fixed-N ablation, a tiny episode whose targets are computed by hand, the
axis-angle convention against the controller that executes actions, and the
exercise checks of chapter 3.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bcz_lib import labels
from bcz_lib.exercises import ch3
from bcz_lib.exercises.ch3 import check_action_targets, check_adaptive_horizons, check_state_difference
from bcz_lib.labels import (ActionTargets, action_targets, adaptive_horizons, delta_axis_angle, fixed_horizons,
                            labels_for_episode, state_difference)
from bcz_lib.sim.controller import _rotvec_to_mat, rotation_error

SETTINGS = settings(max_examples=150, deadline=None)
STEP = 1 / 64  # dyadic values: every difference, square and sum below is exact, so ties are real ties


@st.composite
def episodes(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(joints, gripper, joint_threshold, gripper_threshold) with pauses, drifts, jumps and exact ties."""
    T = draw(st.integers(1, 30))
    J = draw(st.integers(1, 7))
    steps = st.sampled_from([0, 0, 0, 1, -1, 2, 3, -4, 8])  # in units of STEP; zeros are pauses
    joints = np.cumsum(np.array(draw(st.lists(st.lists(steps, min_size=J, max_size=J), min_size=T, max_size=T)),
                                dtype=np.float64), axis=0) * STEP
    grip_steps = draw(st.lists(st.sampled_from([0, 0, 0, 1, -1, 2, 64, -64]), min_size=T, max_size=T))
    gripper = np.cumsum(np.array(grip_steps, dtype=np.float64)) * STEP / 2
    joint_threshold = draw(st.sampled_from([0, 1, 2, 3, 5])) * STEP
    gripper_threshold = draw(st.sampled_from([0, 1, 2, 3])) * STEP / 2
    return joints, gripper, joint_threshold, gripper_threshold


def moved(joints: np.ndarray, gripper: np.ndarray, t: int, u: int, jt: float, gt: float) -> bool:
    """App. C's test, written out: has state u moved away from state t?"""
    return bool(np.linalg.norm(joints[u] - joints[t]) > jt or abs(gripper[u] - gripper[t]) > gt)


# --------------------------------------------------------------------------- adaptive horizons
@SETTINGS
@given(episodes())
def test_horizon_is_the_first_state_past_a_threshold(episode):
    joints, gripper, jt, gt = episode
    T = len(gripper)
    h = adaptive_horizons(joints, gripper, jt, gt)
    assert h.shape == (T,) and h.dtype.kind == "i"
    for t in range(T):
        assert 0 <= h[t] <= T - 1 - t
        if h[t] > 0:
            assert moved(joints, gripper, t, t + h[t], jt, gt), "threshold must be exceeded at t + N"
            assert not any(moved(joints, gripper, t, u, jt, gt) for u in range(t + 1, t + h[t])), \
                "no earlier offset may exceed a threshold"
        else:
            assert not any(moved(joints, gripper, t, u, jt, gt) for u in range(t + 1, T)), \
                "0 only where no later state moves enough"


@SETTINGS
@given(episodes())
def test_zero_thresholds_give_one_wherever_the_next_state_differs(episode):
    joints, gripper, _, _ = episode
    h = adaptive_horizons(joints, gripper, 0.0, 0.0)
    T = len(gripper)
    for t in range(T - 1):
        differs = bool(np.any(joints[t + 1] != joints[t]) or gripper[t + 1] != gripper[t])
        assert (h[t] == 1) == differs
    assert h[T - 1] == 0


@SETTINGS
@given(st.integers(1, 40), st.integers(1, 5), st.floats(-1, 1), st.floats(0, 1))
def test_random_float_episodes_and_the_last_state(T, J, offset, grip):
    rng = np.random.default_rng(T * 7 + J)
    joints = offset + np.cumsum(rng.normal(0, 0.03, (T, J)) * (rng.random((T, 1)) < 0.6), axis=0)
    gripper = np.full(T, grip)
    h = adaptive_horizons(joints, gripper)
    assert h[-1] == 0
    assert np.all(h <= np.arange(T)[::-1])
    # a recorded (T, 1) gripper column gives the same horizons
    assert np.array_equal(h, adaptive_horizons(joints.astype(np.float32), gripper[:, None].astype(np.float32)))


def test_known_episode():
    joints = np.array([[0.0], [0.03], [0.06], [0.06], [0.06], [0.2], [0.2]])
    gripper = np.array([0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5])
    #   t=0: 0.03, 0.06 > 0.05 -> 2;  t=1: 0.03, 0.03, gripper at 4 -> 3;  t=2, t=3: gripper at 4
    #   t=4: joints at 5 -> 1;  t=5: nothing later moves -> 0;  t=6: last -> 0
    assert adaptive_horizons(joints, gripper).tolist() == [2, 3, 2, 1, 1, 0, 0]


def test_thresholds_are_strict():
    joints = np.array([[0.0], [0.05], [0.1]])
    assert adaptive_horizons(joints, np.zeros(3), 0.05, 0.01).tolist() == [2, 0, 0]
    assert adaptive_horizons(np.zeros((2, 1)), np.array([0.0, 0.25]), 0.05, 0.25).tolist() == [0, 0]


def test_adaptive_horizons_validates_inputs():
    with pytest.raises(ValueError, match="joint_positions must have shape"):
        adaptive_horizons(np.zeros(5), np.zeros(5))
    with pytest.raises(ValueError, match="gripper has 4 states"):
        adaptive_horizons(np.zeros((5, 7)), np.zeros(4))
    with pytest.raises(ValueError, match="gripper must have shape"):
        adaptive_horizons(np.zeros((5, 7)), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        adaptive_horizons(np.full((5, 7), np.nan), np.zeros(5))
    with pytest.raises(ValueError, match="joint_threshold"):
        adaptive_horizons(np.zeros((5, 7)), np.zeros(5), joint_threshold=-0.1)
    assert adaptive_horizons(np.zeros((0, 7)), np.zeros(0)).shape == (0,)


def test_adaptive_horizons_is_fast_for_an_episode():
    ep = ch3.synthetic_episode(np.random.default_rng(0), 500)
    started = time.perf_counter()
    adaptive_horizons(ep["joints"], ep["gripper"])
    assert time.perf_counter() - started < 0.5


# --------------------------------------------------------------------------- fixed horizons
@given(st.integers(0, 60), st.integers(1, 12))
def test_fixed_horizons(T, n):
    h = fixed_horizons(T, n)
    assert h.shape == (T,) and h.dtype.kind == "i"
    assert np.all(h[: max(T - n, 0)] == n) and np.all(h[max(T - n, 0):] == 0)


def test_fixed_n_1_labels_all_but_the_last_state():
    assert fixed_horizons(4, 1).tolist() == [1, 1, 1, 0]
    for bad in ((4, 0), (-1, 1), (4, 1.5)):
        with pytest.raises(ValueError):
            fixed_horizons(*bad)


# --------------------------------------------------------------------------- targets by hand
def pointing_down(yaw: float) -> list[float]:
    """Quaternion (w, x, y, z) of Rz(yaw) @ Rx(pi), the gripper pointing down, worked out by hand.

    (cos(yaw/2), 0, 0, sin(yaw/2)) * (0, 1, 0, 0) = (0, cos(yaw/2), sin(yaw/2), 0).
    """
    return [0.0, math.cos(yaw / 2), math.sin(yaw / 2), 0.0]


def test_targets_of_a_hand_computed_episode():
    # 5 states: the gripper points down and turns about the world z axis, moves along x, then closes.
    yaw = [0.0, 0.1, 0.3, 0.6, 0.6]
    ee_pos = np.array([[0.50, 0.0, 0.2], [0.51, 0.0, 0.2], [0.53, 0.0, 0.2], [0.56, 0.0, 0.2], [0.56, 0.0, 0.2]])
    ee_quat = np.array([pointing_down(a) for a in yaw])
    gripper = np.array([0.0, 0.0, 0.5, 1.0, 1.0])
    horizons = np.array([2, 1, 1, 0, 0])
    out = action_targets(ee_pos, ee_quat, gripper, horizons, trajectory_length=3)
    assert isinstance(out, ActionTargets)
    assert out.keep.tolist() == [True, True, True, False, False]
    # A world-frame turn about +z stays (0, 0, +dyaw) although the gripper's own z axis points down
    # (a body-frame delta would read (0, 0, -dyaw)).
    expected = np.array([
        [0.03, 0, 0, 0, 0, 0.3, 0.5],  # t=0 -> 2
        [0.02, 0, 0, 0, 0, 0.2, 0.5],  # t=1 -> 2
        [0.03, 0, 0, 0, 0, 0.3, 1.0],  # t=2 -> 3
        [0, 0, 0, 0, 0, 0, 0],  # no label
        [0, 0, 0, 0, 0, 0, 0],
    ])
    np.testing.assert_allclose(out.action, expected, atol=1e-6)
    np.testing.assert_allclose(out.xyz, expected[:, :3], atol=1e-6)
    np.testing.assert_allclose(out.axis_angle, expected[:, 3:6], atol=1e-6)
    np.testing.assert_allclose(out.gripper, expected[:, 6], atol=1e-6)
    # chains: 0 -> 2 -> 3 (then horizon 0), 1 -> 2 -> 3, 2 -> 3
    assert out.trajectory_index.tolist() == [[2, 3, -1], [2, 3, -1], [3, -1, -1], [-1, -1, -1], [-1, -1, -1]]
    assert out.trajectory_mask.tolist() == [[True, True, False], [True, True, False], [True, False, False],
                                            [False] * 3, [False] * 3]
    np.testing.assert_allclose(out.trajectory[0, :2], expected[[0, 2]], atol=1e-6)
    np.testing.assert_allclose(out.trajectory[1, :2], expected[[1, 2]], atol=1e-6)
    assert np.all(out.trajectory[~out.trajectory_mask] == 0)
    np.testing.assert_allclose(state_difference(ee_pos, ee_quat, gripper, 0, 2), expected[0], atol=1e-6)


def test_targets_validate_horizons():
    ee_pos, ee_quat, gripper = np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)), np.zeros(3)
    with pytest.raises(ValueError, match=r"horizons\[1\] = 2"):
        action_targets(ee_pos, ee_quat, gripper, np.array([1, 2, 0]))
    with pytest.raises(ValueError, match="shape"):
        action_targets(ee_pos, ee_quat, gripper, np.array([1, 0]))
    with pytest.raises(ValueError, match="ee_quat"):
        action_targets(ee_pos, np.zeros((3, 4)), gripper, np.array([1, 1, 0]))


# --------------------------------------------------------------------------- the controller's conventions
def quat_to_mat(q: np.ndarray) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(q, float) / np.linalg.norm(q))
    return mat.reshape(3, 3)


unit_quats = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1)


@SETTINGS
@given(unit_quats, unit_quats)
def test_axis_angle_round_trip_with_the_controller(qa, qb):
    qa, qb = np.asarray(qa), np.asarray(qb)
    daa = delta_axis_angle(qa, qb)
    assert np.linalg.norm(daa) <= math.pi + 1e-9
    ra, rb = quat_to_mat(qa), quat_to_mat(qb)
    # executing the label as the controller does (target = R_delta @ current) lands on R_{t+N}
    np.testing.assert_allclose(_rotvec_to_mat(daa) @ ra, rb, atol=1e-9)
    np.testing.assert_allclose(delta_axis_angle(-qa, qb), daa, atol=1e-9)  # q and -q: one rotation
    if np.linalg.norm(daa) < math.pi - 1e-6:  # away from the half-turn, where +-axis are the same
        np.testing.assert_allclose(rotation_error(rb, ra), daa, atol=1e-7)


def test_tiny_and_zero_rotations():
    q = np.array([0.3, -0.5, 0.1, 0.8])
    assert np.all(delta_axis_angle(q, q) == 0)
    turned = np.array([math.cos(5e-9), math.sin(5e-9), 0, 0])  # 1e-8 rad about x
    np.testing.assert_allclose(delta_axis_angle(np.array([1.0, 0, 0, 0]), turned), [1e-8, 0, 0], rtol=1e-6)


@SETTINGS
@given(st.integers(0, 2**31 - 1), st.integers(2, 40), st.integers(1, 10))
def test_trajectory_steps_chain_back_to_the_recorded_poses(seed, T, length):
    ep = ch3.synthetic_episode(np.random.default_rng(seed), T)
    out = labels_for_episode(ep, trajectory_length=length)
    mask, index = out.trajectory_mask, out.trajectory_index
    assert out.trajectory.shape == (T, length, 7) and mask.shape == (T, length)
    assert np.array_equal(mask[:, 0], out.keep) and np.array_equal(out.trajectory[:, 0], out.action)
    assert not np.any(~mask[:, :-1] & mask[:, 1:]), "a masked step is never followed by a valid one"
    assert np.array_equal(index >= 0, mask)
    for t in range(T):
        pos, rot = ep["ee_pos"][t].copy(), quat_to_mat(ep["ee_quat"][t])
        for k in np.flatnonzero(mask[t]):
            step = out.trajectory[t, k].astype(np.float64)
            pos, rot = pos + step[:3], _rotvec_to_mat(step[3:6]) @ rot
            s = index[t, k]
            np.testing.assert_allclose(pos, ep["ee_pos"][s], atol=1e-5)
            np.testing.assert_allclose(rot, quat_to_mat(ep["ee_quat"][s]), atol=1e-5)
            assert step[6] == pytest.approx(ep["gripper"][s], abs=1e-6)


def test_labels_for_a_recorded_episode():
    ep = ch3.synthetic_episode(np.random.default_rng(1), 25)
    recorded = {k: v.astype(np.float32) for k, v in ep.items()}
    recorded["gripper"] = recorded["gripper"][:, None]  # the env records a (1,) gripper per step
    adaptive = labels_for_episode(recorded)
    assert np.array_equal(adaptive.horizons, adaptive_horizons(recorded["joints"], recorded["gripper"][:, 0]))
    fixed = labels_for_episode({k: v for k, v in recorded.items() if k != "joints"}, mode="fixed", n=1)
    assert fixed.keep.sum() == 24 and fixed.action.dtype == np.float32
    as_object = labels_for_episode(SimpleNamespace(**recorded), mode="fixed", n=3)  # an Episode has attributes
    assert as_object.horizons.tolist() == [3] * 22 + [0] * 3
    with pytest.raises(ValueError, match="mode"):
        labels_for_episode(recorded, mode="random")
    with pytest.raises(KeyError, match="joints"):
        labels_for_episode({k: v for k, v in recorded.items() if k != "joints"})


# --------------------------------------------------------------------------- the exercise checks
def stub(*args):
    raise NotImplementedError


def horizons_with_ge(joint_positions, gripper, joint_threshold=0.05, gripper_threshold=0.01):
    """A subtly wrong answer: '>=' instead of '>'."""
    q, g = np.asarray(joint_positions, float), np.asarray(gripper, float)
    out = np.zeros(len(g), dtype=int)
    for t in range(len(g)):
        for n in range(1, len(g) - t):
            if np.linalg.norm(q[t + n] - q[t]) >= joint_threshold or abs(g[t + n] - g[t]) >= gripper_threshold:
                out[t] = n
                break
    return out


def horizons_against_previous_state(joint_positions, gripper, joint_threshold=0.05, gripper_threshold=0.01):
    """A plausible wrong answer: step-to-step differences instead of differences to state t."""
    q, g = np.asarray(joint_positions, float), np.asarray(gripper, float)
    out = np.zeros(len(g), dtype=int)
    for t in range(len(g)):
        for n in range(1, len(g) - t):
            if (np.linalg.norm(q[t + n] - q[t + n - 1]) > joint_threshold
                    or abs(g[t + n] - g[t + n - 1]) > gripper_threshold):
                out[t] = n
                break
    return out


def targets_in_body_frame(ee_pos, ee_quat, gripper, horizons, trajectory_length=10):
    """A subtly wrong answer: the rotation R_t^T R_{t+N} (body frame) instead of R_{t+N} R_t^T."""
    out = action_targets(ee_pos, ee_quat, gripper, horizons, trajectory_length)
    action = out.action.copy()
    for t in np.flatnonzero(out.keep):
        ra, rb = quat_to_mat(ee_quat[t]), quat_to_mat(ee_quat[t + horizons[t]])
        action[t, 3:6] = rotation_error(ra.T @ rb, np.eye(3))
    return {**out.as_dict(), "action": action}


def targets_relative_to_start(ee_pos, ee_quat, gripper, horizons, trajectory_length=10):
    """A subtly wrong answer: trajectory positions relative to state t rather than to each s_k."""
    out = action_targets(ee_pos, ee_quat, gripper, horizons, trajectory_length)
    trajectory = out.trajectory.copy()
    trajectory[..., :3] = np.cumsum(trajectory[..., :3], axis=1) * out.trajectory_mask[..., None]
    return {**out.as_dict(), "trajectory": trajectory}


def test_references_pass_their_checks():
    for check, reference in ((check_adaptive_horizons, adaptive_horizons), (check_action_targets, action_targets),
                             (check_state_difference, state_difference)):
        result = check(reference)
        assert result.passed, result.message


def test_a_stub_fails_with_a_message():
    for check in (check_adaptive_horizons, check_action_targets, check_state_difference):
        result = check(stub)
        assert not result.passed and "not attempted" in result.message


@pytest.mark.parametrize("wrong", [horizons_with_ge, horizons_against_previous_state])
def test_wrong_horizons_fail(wrong):
    result = check_adaptive_horizons(wrong)
    assert not result.passed and "Hint" in result.message


@pytest.mark.parametrize("wrong", [targets_in_body_frame, targets_relative_to_start])
def test_wrong_targets_fail(wrong):
    result = check_action_targets(wrong)
    assert not result.passed and "expected" in result.message


def test_a_dict_answer_with_other_values_under_the_mask_passes():
    def with_nan_padding(*args):
        d = action_targets(*args).as_dict()
        return {**d, "trajectory": np.where(d["trajectory_mask"][..., None], d["trajectory"], np.nan)}

    assert check_action_targets(with_nan_padding).passed


def test_the_gripper_label_is_the_commanded_closure():
    """A hand closed on an object measures less than 1 (the object stops the fingers); the label must say 'close'."""
    ep = ch3.synthetic_episode(np.random.default_rng(3), 30)
    T = ep["ee_pos"].shape[0] - 1
    command = (np.arange(T) >= 12).astype(np.float64)  # close at step 12
    ep["actions"] = np.c_[np.zeros((T, 6)), command]
    ep["gripper"] = np.clip(np.r_[0.0, np.cumsum(command)] * 0.1, 0, 0.23)  # the fingers stop at 0.23
    out = labels_for_episode(ep)
    measured = labels_for_episode(ep, gripper_target="measured")
    kept = np.flatnonzero(out.keep)
    target = kept + out.horizons[kept]
    np.testing.assert_array_equal(out.gripper[kept], command[target - 1])  # the command into state t + N
    assert set(np.unique(out.gripper[kept])) <= {0.0, 1.0} and measured.gripper.max() == pytest.approx(0.23)
    np.testing.assert_array_equal(out.horizons, measured.horizons)  # horizons still follow the measured fingers
    np.testing.assert_allclose(out.xyz, measured.xyz)
    np.testing.assert_array_equal(labels.commanded_closure(ep["actions"], T + 1)[[0, 12, 13]], [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="shape"):
        labels.commanded_closure(ep["actions"], T)
    with pytest.raises(ValueError, match="gripper_target"):
        labels_for_episode(ep, gripper_target="both")
