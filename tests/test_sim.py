"""Tests of the MuJoCo scene, objects and IK controller (chapter 1; paper App. B)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bcz_lib.sim import scene as S  # noqa: E402
from bcz_lib.sim.controller import MAX_DAA, MAX_DXYZ, DiffIKController, clip_action, rotation_error  # noqa: E402
from bcz_lib.sim.objects import ALL_OBJECTS, OBJECT_SPECS  # noqa: E402
from bcz_lib.sim.state import world_state  # noqa: E402
from bcz_lib.sim.variation import N_ROBOTS, robot_variant, sample_layout  # noqa: E402


def _scene(objects, robot=0):
    sc = S.build_scene(objects, robot)
    d = mujoco.MjData(sc.model)
    S.reset_robot(sc, d)
    return sc, d


def _steps(sc, d, n):
    for _ in range(n):
        mujoco.mj_step(sc.model, d)


def test_every_object_has_geometry_with_centred_bbox():
    assert set(OBJECT_SPECS) == set(ALL_OBJECTS) and len(ALL_OBJECTS) == 19
    for spec in OBJECT_SPECS.values():
        lows, highs = zip(*(g.aabb() for g in spec.geoms))
        assert np.allclose(np.min(lows, 0), -spec.half_size, atol=1e-9)
        assert np.allclose(np.max(highs, 0), spec.half_size, atol=1e-9)
    for name in ("ceramic cup", "ceramic bowl", "purple bowl", "red bowl", "tray", "metal cup", "plastic cup",
                 "paper cup"):
        assert OBJECT_SPECS[name].container is not None, name


def test_panda_joint_order_home_and_grip_site():
    sc, d = _scene(["apple"])
    assert [sc.model.joint(i).name for i in range(9)] == list(S.ARM_JOINTS + S.FINGER_JOINTS)
    mujoco.mj_forward(sc.model, d)
    z_axis = d.site_xmat[sc.grip_site].reshape(3, 3)[:, 2]
    assert z_axis[2] < -0.99  # gripper points down at home
    assert 0.25 < d.site_xpos[sc.grip_site][0] < 0.4 and d.site_xpos[sc.grip_site][2] > 0.3
    assert S.gripper_opening(sc, d) == pytest.approx(0.08)
    assert sc.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and sc.model.opt.timestep == 0.002


def test_every_object_spawns_without_explosion():
    """All 19 objects, seeded non-overlapping poses, settle with small velocities and stay upright."""
    rng = np.random.default_rng(0)
    for chunk in (ALL_OBJECTS[:7], ALL_OBJECTS[7:13], ALL_OBJECTS[13:]):
        sc, d = _scene(chunk)
        layout = sample_layout({n: OBJECT_SPECS[n].half_size for n in chunk}, rng)
        for n, (p, q) in layout.items():
            S.set_object_pose(sc, d, n, p, q)
        _steps(sc, d, 500)
        ws = world_state(sc, d)
        for n in chunk:
            dof = sc.obj_dof[n]
            assert np.abs(d.qvel[dof:dof + 6]).max() < 0.05, n
            assert ws.objects[n].tilt < 0.1, n
            assert abs(ws.objects[n].pos[2] - OBJECT_SPECS[n].half_size[2]) < 0.004, n  # resting on the table
            assert ws.touching(n, "table"), n


def test_containers_hold_what_is_teleported_inside():
    sc, d = _scene(["apple", "ceramic bowl", "tray", "sponge", "paper cup", "grapes"])
    S.set_object_pose(sc, d, "ceramic bowl", [0.5, -0.2, 0.03])
    S.set_object_pose(sc, d, "tray", [0.5, 0.15, 0.016])
    S.set_object_pose(sc, d, "paper cup", [0.65, -0.05, 0.053])  # clear of the tray (y >= 0.04)
    S.set_object_pose(sc, d, "apple", [0.5, -0.2, 0.12])
    S.set_object_pose(sc, d, "sponge", [0.52, 0.17, 0.08])
    S.set_object_pose(sc, d, "grapes", [0.65, -0.05, 0.16])
    _steps(sc, d, 1000)
    ws = world_state(sc, d)
    for item, cont in (("apple", "ceramic bowl"), ("sponge", "tray"), ("grapes", "paper cup")):
        o, c = ws.objects[item], ws.objects[cont]
        assert np.linalg.norm(o.pos[:2] - c.pos[:2]) < 0.1, item
        floor = c.pos[2] + c.container.floor_z
        assert floor - 0.002 < o.pos[2] - o.half_size[2] < floor + 0.02, item
        assert ws.touching(item, cont) and not ws.touching(item, "table"), item


def test_clip_action_rejects_nan_and_clips_range():
    with pytest.raises(ValueError, match="non-finite.*dy"):
        clip_action([0, np.nan, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="non-finite.*gripper"):
        clip_action([0, 0, 0, 0, 0, 0, np.inf])
    with pytest.raises(ValueError, match="7-vector"):
        clip_action([0.0] * 6)
    a = clip_action([1.0, 0, 0, 0, 0, -3.0, 7.0])
    assert np.allclose(a[:3], [MAX_DXYZ, 0, 0]) and np.allclose(a[3:6], [0, 0, -MAX_DAA]) and a[6] == 1.0
    small = [0.01, -0.02, 0.0, 0.1, 0.0, 0.0, 0.3]
    assert np.allclose(clip_action(small), small)


def test_ik_reaches_a_target_pose_within_5mm():
    sc, d = _scene(["apple"])
    S.set_object_pose(sc, d, "apple", [0.7, 0.3, 0.05])
    mujoco.mj_forward(sc.model, d)
    ctl = DiffIKController(sc)
    ctl.reset(d)
    goal = np.array([0.5, -0.15, 0.15])
    yaw = 0.5
    goal_rot = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]) @ \
        d.site_xmat[sc.grip_site].reshape(3, 3)
    for _ in range(30):
        cur = d.site_xmat[sc.grip_site].reshape(3, 3)
        ctl.apply(d, np.r_[goal - d.site_xpos[sc.grip_site], rotation_error(goal_rot, cur), 0.0])
        _steps(sc, d, 50)
    assert np.linalg.norm(goal - d.site_xpos[sc.grip_site]) < 0.005
    assert np.linalg.norm(rotation_error(goal_rot, d.site_xmat[sc.grip_site].reshape(3, 3))) < 0.02
    q = d.qpos[sc.arm_qpos]
    assert np.all(q >= sc.jnt_range[:, 0]) and np.all(q <= sc.jnt_range[:, 1])


def test_workspace_clip_keeps_target_above_table():
    sc, d = _scene(["apple"])
    mujoco.mj_forward(sc.model, d)
    ctl = DiffIKController(sc)
    ctl.reset(d)
    for _ in range(20):
        ctl.apply(d, [0, 0, -0.05, 0, 0, 0, 0])
        _steps(sc, d, 50)
    assert ctl.target_pos[2] >= 0.005 and d.site_xpos[sc.grip_site][2] > 0.0


def test_grasp_and_lift():
    sc, d = _scene(["pepper"])
    S.set_object_pose(sc, d, "pepper", [0.5, 0.05, OBJECT_SPECS["pepper"].half_size[2] + 0.001])
    _steps(sc, d, 100)
    ctl = DiffIKController(sc)
    ctl.reset(d)
    start = d.xpos[sc.body["pepper"]].copy()

    def go(p, g, n):
        for _ in range(n):
            ctl.apply(d, np.r_[p - d.site_xpos[sc.grip_site], 0, 0, 0, g])
            _steps(sc, d, 50)

    go(start + [0, 0, 0.12], 0.0, 12)
    go(start, 0.0, 12)
    go(start, 1.0, 8)
    go(start + [0, 0, 0.15], 1.0, 10)
    ws = world_state(sc, d)
    assert ws.objects["pepper"].pos[2] - start[2] > 0.12
    assert ws.held("pepper") and 0.03 < ws.gripper_opening < 0.07


def test_robot_variants_deterministic_and_distinct():
    assert robot_variant(3) == robot_variant(3)
    assert len({robot_variant(i).camera_pos for i in range(N_ROBOTS)}) == N_ROBOTS
    with pytest.raises(ValueError):
        robot_variant(12)


def test_scene_cache_and_unknown_object():
    assert S.build_scene(["apple"]) is S.build_scene(["apple"])
    with pytest.raises(KeyError, match="unknown object"):
        S.build_scene(["unicorn"])
