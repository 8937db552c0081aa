"""Tests of projecting world points into a MuJoCo camera image (chapter 3)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bcz_lib.camera_projection import focal_length_px, project_points  # noqa: E402

# A tilted camera looking at a small red ball on a black, unlit-background world.
XML = """
<mujoco>
  <visual><global offwidth="640" offheight="480"/><headlight ambient="1 1 1" diffuse="0 0 0"/></visual>
  <worldbody>
    <camera name="cam" pos="0.3 -0.8 0.9" xyaxes="0.94 0.34 0 -0.2 0.55 0.81" fovy="45"/>
    <body name="ball" mocap="true" pos="0.1 0.05 0.2">
      <geom type="sphere" size="0.015" rgba="1 0 0 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def scene():
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _ball_centroid(image: np.ndarray) -> np.ndarray:
    red = (image[..., 0] > 100) & (image[..., 1] < 60) & (image[..., 2] < 60)
    assert red.sum() > 5, "the ball is not in the rendered image"
    rows, cols = np.nonzero(red)
    return np.array([cols.mean(), rows.mean()])


def test_optical_axis_projects_to_the_centre(scene):
    model, data = scene
    cam = model.camera("cam").id
    forward = -data.cam_xmat[cam].reshape(3, 3)[:, 2]
    p = project_points(model, data, data.cam_xpos[cam] + 2.0 * forward, 200, 120, camera="cam")
    np.testing.assert_allclose(p.uv[0], [99.5, 59.5], atol=1e-9)
    assert p.depth[0] == pytest.approx(2.0)
    assert p.visible[0]


def test_directions_fov_edge_and_behind(scene):
    model, data = scene
    cam = model.camera("cam").id
    rot = data.cam_xmat[cam].reshape(3, 3)
    right, up, forward = rot[:, 0], rot[:, 1], -rot[:, 2]
    origin = data.cam_xpos[cam]
    half = np.tan(np.deg2rad(45.0) / 2)
    points = np.stack([origin + forward + 0.1 * right, origin + forward + 0.1 * up,
                       origin + forward + half * up, origin - forward])
    p = project_points(model, data, points, 100, camera=cam)
    assert p.u[0] > 49.5 and p.v[0] == pytest.approx(49.5)  # right of centre, same row
    assert p.v[1] < 49.5 and p.u[1] == pytest.approx(49.5)  # up in the world is up in the image (smaller v)
    assert p.v[2] == pytest.approx(-0.5)  # the top edge of the vertical field of view
    assert not p.visible[3] and np.all(np.isnan(p.uv[3])) and p.depth[3] < 0  # behind the camera
    assert focal_length_px(model, 100, "cam") == pytest.approx(50 / half)


@pytest.mark.parametrize("width,height", [(160, 160), (240, 120)])
def test_matches_the_renderer(scene, width, height):
    from bcz_lib.sim.render import Camera

    model, data = scene
    renderer = Camera()
    try:
        for pos in ([0.1, 0.05, 0.2], [0.35, 0.2, 0.05], [-0.1, 0.3, 0.3]):
            data.mocap_pos[0] = pos
            mujoco.mj_forward(model, data)
            image = renderer.render(model, data, width, height, camera="cam")
            p = project_points(model, data, np.array([pos]), width, height, camera="cam")
            assert p.visible[0]
            np.testing.assert_allclose(p.uv[0], _ball_centroid(image), atol=1.0)
    finally:
        renderer.close()


def test_head_camera_sees_the_gripper():
    from bcz_lib.sim.env import make_env

    env = make_env("pick up the ceramic cup", seed=0, image_size=64)
    try:
        obs, _ = env.reset(seed=0)
        p = project_points(env.model, env.data, obs["ee_pos"][None], 64)
        assert p.visible[0] and p.depth[0] > 0.3
    finally:
        env.close()


def test_bad_arguments(scene):
    model, data = scene
    with pytest.raises(ValueError, match="shape"):
        project_points(model, data, np.zeros((2, 2)), 64, camera="cam")
    with pytest.raises(ValueError, match="positive"):
        project_points(model, data, np.zeros(3), 0, camera="cam")
