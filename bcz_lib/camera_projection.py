"""World points into a MuJoCo camera image: draw trajectories on the head camera (chapter 3; paper §5.3).

The policy of BC-Z predicts, besides the current action, a 10-step open-loop
trajectory of future end-effector poses (paper §5.3). Chapter 3 draws those
waypoints (``ee_pos[trajectory_index]`` of :class:`bcz_lib.labels.ActionTargets`)
into the head-camera image the policy sees. This module is the pinhole model
that does it, with MuJoCo's camera conventions:

* ``data.cam_xpos[c]`` is the camera's position and ``data.cam_xmat[c]`` its
  orientation (3x3, row-major), both world frame and current after
  ``mj_forward`` / ``mj_kinematics``. The camera's own axes are the columns of
  that matrix: x to the right of the image, y up, and the camera looks along
  **-z**.
* ``model.cam_fovy[c]`` is the **vertical** field of view in degrees; the
  horizontal one follows from the image's aspect ratio (square pixels).
  Cameras defined by physical intrinsics (``model.cam_sensorsize`` non-zero)
  are refused rather than projected wrongly.

Pixel coordinates are returned in matplotlib's ``imshow`` convention for an
image of ``height`` rows and ``width`` columns: ``u`` grows to the right,
``v`` grows **down**, and the centre of pixel ``image[i, j]`` is at
``(u, v) = (j, i)``; the image spans ``[-0.5, width - 0.5] x [-0.5, height - 0.5]``.
So ``plt.imshow(image); plt.plot(u, v)`` lines up with no extra arguments.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class Projection:
    """Image positions of projected world points (see the module docstring for the pixel convention).

    Attributes
    ----------
    uv
        (K, 2) float64 ``(u, v)``: column and row, ``v`` down; NaN for points
        behind the camera.
    depth
        (K,) float64, distance along the viewing axis in metres (> 0 in front
        of the camera).
    visible
        (K,) bool, in front of the camera and inside the image.
    """

    uv: np.ndarray
    depth: np.ndarray
    visible: np.ndarray

    @property
    def u(self) -> np.ndarray:
        """(K,) columns."""
        return self.uv[:, 0]

    @property
    def v(self) -> np.ndarray:
        """(K,) rows (down)."""
        return self.uv[:, 1]


def _camera_id(model: mujoco.MjModel, camera: int | str) -> int:
    cam = model.camera(camera).id if isinstance(camera, str) else int(camera)
    if not 0 <= cam < model.ncam:
        raise ValueError(f"camera id {cam} is not in this model (it has {model.ncam} cameras)")
    return cam


def focal_length_px(model: mujoco.MjModel, height: int, camera: int | str = "head") -> float:
    """The camera's focal length in pixels for an image ``height`` rows tall: ``(height / 2) / tan(fovy / 2)``."""
    cam = _camera_id(model, camera)
    if np.any(np.asarray(model.cam_sensorsize[cam]) > 0):
        raise ValueError(f"camera {cam} is defined by sensor size / intrinsics, not fovy; not supported here")
    return 0.5 * float(height) / np.tan(np.deg2rad(float(model.cam_fovy[cam])) / 2.0)


def project_points(model: mujoco.MjModel, data: mujoco.MjData, points: np.ndarray, width: int,
                   height: int | None = None, camera: int | str = "head") -> Projection:
    """Project world points into the image of a fixed or moving MuJoCo camera (chapter 3).

    Parameters
    ----------
    model, data
        The model and a state whose camera pose is current (``mj_forward`` or
        ``mj_kinematics`` has run; the environment's ``data`` always is).
    points
        (K, 3) world-frame positions, metres (one (3,) point gives K = 1).
    width, height
        The image size in pixels the coordinates refer to (``height`` defaults
        to ``width``: the book's square images). Any size works: the same
        camera rendered at 64 or 480 pixels gives proportional coordinates.
    camera
        A camera name or id (default the head camera the policy sees).

    Returns
    -------
    Projection
        ``uv`` in ``imshow`` pixel coordinates (v down, pixel centres at
        integers), ``depth`` along the viewing axis, ``visible`` mask.
    """
    height = int(width if height is None else height)
    width = int(width)
    if width < 1 or height < 1:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    p = np.atleast_2d(np.asarray(points, dtype=np.float64))
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (K, 3) or (3,), got {np.asarray(points).shape}")
    cam = _camera_id(model, camera)
    f = focal_length_px(model, height, cam)
    rot = np.asarray(data.cam_xmat[cam], dtype=np.float64).reshape(3, 3)  # columns: camera x, y, z in world
    local = (p - np.asarray(data.cam_xpos[cam], dtype=np.float64)) @ rot  # = rot.T @ (p - pos), per row
    depth = -local[:, 2]  # the camera looks along its -z
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (width - 1) / 2.0 + f * local[:, 0] / depth
        v = (height - 1) / 2.0 - f * local[:, 1] / depth  # camera y is up, image rows go down
    uv = np.stack([u, v], axis=1)
    uv[depth <= 0] = np.nan
    visible = (depth > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= width - 0.5) & (uv[:, 1] >= -0.5) \
        & (uv[:, 1] <= height - 0.5)
    return Projection(uv=uv, depth=depth, visible=visible)
