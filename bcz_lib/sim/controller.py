"""Differential inverse kinematics: BC-Z actions to joint targets (chapter 1; paper §5.2, App. B).

BC-Z's action is an end-effector *delta*: a change of position (metres) and of
orientation (axis-angle, radians), both in the world frame, plus a gripper
closure in [0, 1] (1 = closed). It is executed at 10 Hz. A controller turns each
action into joint targets for the Panda's position servos:

1. **Validate.** A NaN or infinite component is a bug upstream: it is
   *rejected* with a ``ValueError`` naming the component. Finite values out of
   range are *clipped* (:func:`clip_action`): ``|dxyz| <= MAX_DXYZ`` and
   ``|daa| <= MAX_DAA`` as vectors (direction kept), closure to [0, 1].
2. **Target.** The new target pose is the previous target plus the delta (so
   small deltas are not lost to servo lag), re-anchored at the measured pose
   when the two have drifted apart (the arm was blocked: no wind-up); the
   position is clipped to the workspace box :data:`WORKSPACE_LOW`..:data:`WORKSPACE_HIGH`.
3. **Solve.** A few iterations of damped least squares on MuJoCo's site
   Jacobian (``mj_jacSite``), ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with the
   6-D pose error ``e``, plus an optional pull towards the home posture in
   the Jacobian's null space; joint targets are clipped to the joint ranges.
"""

from __future__ import annotations

import mujoco
import numpy as np

from bcz_lib.sim.scene import FINGER_MAX, HOME_QPOS, Scene

CONTROL_DT = 0.1  # seconds per control step (10 Hz, as the paper)
MAX_DXYZ = 0.05  # metres per control step (norm of the position delta)
MAX_DAA = 0.25  # radians per control step (norm of the axis-angle delta)
WORKSPACE_LOW = np.array([0.15, -0.45, 0.005])  # grip-site target box, metres (table top z = 0)
WORKSPACE_HIGH = np.array([0.85, 0.45, 0.6])
ACTION_NAMES = ("dx", "dy", "dz", "dax", "day", "daz", "gripper")


def clip_action(action: np.ndarray | list[float]) -> np.ndarray:
    """Validate and clip a 7-vector action (see the module docstring).

    Raises ``ValueError`` for a wrong shape or a NaN/inf component; clips
    finite out-of-range values. Returns a new float64 array.
    """
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (7,):
        raise ValueError(f"action must be a 7-vector (dx, dy, dz, dax, day, daz, gripper), got shape {a.shape}")
    bad = [ACTION_NAMES[i] for i in np.flatnonzero(~np.isfinite(a))]
    if bad:
        raise ValueError(f"action has non-finite values in {', '.join(bad)}: {a.tolist()}")
    a = a.copy()
    for sl, limit in ((slice(0, 3), MAX_DXYZ), (slice(3, 6), MAX_DAA)):
        n = np.linalg.norm(a[sl])
        if n > limit:
            a[sl] *= limit / n
    a[6] = np.clip(a[6], 0.0, 1.0)
    return a


def _rotvec_to_mat(v: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_axisAngle2Quat(quat, v / (np.linalg.norm(v) or 1.0), float(np.linalg.norm(v)))
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Axis-angle (world frame) that rotates ``current`` onto ``target`` (both 3x3)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, (target @ current.T).ravel())
    vel = np.empty(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


REANCHOR_POS = 0.03  # metres: a target further than this from the grip point is re-anchored there
REANCHOR_ROT = 0.3  # radians, the same for the orientation


def next_target(target_pos: np.ndarray, target_rot: np.ndarray, cur_pos: np.ndarray, cur_rot: np.ndarray,
                action: np.ndarray, reanchor_pos: float = REANCHOR_POS,
                reanchor_rot: float = REANCHOR_ROT) -> tuple[np.ndarray, np.ndarray]:
    """Step 2 of the module docstring: the new target pose after a clipped ``action`` (chapters 1 and 3).

    ``target_*`` is the previous target (position, 3x3 rotation), ``cur_*`` the
    measured grip-site pose. The delta is added to the previous target unless
    the two have drifted apart by more than ``reanchor_*`` (the arm was
    blocked), in which case it is added to the measured pose. Pure: the
    controller calls it every step, and :func:`bcz_lib.labels.commanded_poses`
    replays it on a recorded episode to recover the poses the arm was sent to.
    """
    base_pos = target_pos if np.linalg.norm(target_pos - cur_pos) < reanchor_pos else cur_pos
    drift = np.linalg.norm(rotation_error(target_rot, cur_rot))
    base_rot = target_rot if drift < reanchor_rot else cur_rot
    pos = np.clip(base_pos + action[:3], WORKSPACE_LOW, WORKSPACE_HIGH)
    rot = _rotvec_to_mat(action[3:6]) @ base_rot if np.any(action[3:6]) else np.array(base_rot, dtype=np.float64)
    return pos, rot


class DiffIKController:
    """Damped-least-squares differential IK on the ``grip`` site of a :class:`~bcz_lib.sim.scene.Scene`."""

    def __init__(self, scene: Scene, *, damping: float = 0.05, iterations: int = 3,
                 nullspace_gain: float = 0.05, reanchor_pos: float = REANCHOR_POS,
                 reanchor_rot: float = REANCHOR_ROT) -> None:
        self.scene = scene
        self.damping = damping
        self.iterations = iterations
        self.nullspace_gain = nullspace_gain
        self.reanchor_pos = reanchor_pos
        self.reanchor_rot = reanchor_rot
        self._scratch = mujoco.MjData(scene.model)
        self._jacp = np.zeros((3, scene.model.nv))
        self._jacr = np.zeros((3, scene.model.nv))
        self.target_pos = np.zeros(3)
        self.target_rot = np.eye(3)
        lo, hi = scene.jnt_range[:, 0], scene.jnt_range[:, 1]
        self._lo, self._hi = lo + 1e-3, hi - 1e-3

    def reset(self, data: mujoco.MjData) -> None:
        """Take the current grip-site pose as the target (call after the arm is placed)."""
        s = self.scene.grip_site
        self.target_pos = data.site_xpos[s].copy()
        self.target_rot = data.site_xmat[s].reshape(3, 3).copy()

    def solve(self, data: mujoco.MjData, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """Arm joint positions that put the grip site at (``pos``, ``rot``), starting from ``data.qpos``."""
        sc, m, d = self.scene, self.scene.model, self._scratch
        d.qpos[:] = data.qpos
        q = d.qpos[sc.arm_qpos].copy()
        lam2 = self.damping ** 2
        for _ in range(self.iterations):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err = np.concatenate([pos - d.site_xpos[sc.grip_site],
                                  rotation_error(rot, d.site_xmat[sc.grip_site].reshape(3, 3))])
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, sc.grip_site)
            jac = np.vstack([self._jacp[:, sc.arm_dof], self._jacr[:, sc.arm_dof]])
            inv = np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), np.eye(6))
            pinv = jac.T @ inv
            dq = pinv @ err
            if self.nullspace_gain:
                dq += (np.eye(7) - pinv @ jac) @ (self.nullspace_gain * (HOME_QPOS - q))
            q = np.clip(q + dq, self._lo, self._hi)
            d.qpos[sc.arm_qpos] = q
        return q

    def apply(self, data: mujoco.MjData, action: np.ndarray | list[float]) -> np.ndarray:
        """Validate/clip ``action``, update the target pose, write servo targets into ``data.ctrl``.

        Returns the clipped action that was executed. The caller then steps
        physics for :data:`CONTROL_DT` seconds.
        """
        a = clip_action(action)
        sc = self.scene
        self.target_pos, self.target_rot = next_target(
            self.target_pos, self.target_rot, data.site_xpos[sc.grip_site],
            data.site_xmat[sc.grip_site].reshape(3, 3), a, self.reanchor_pos, self.reanchor_rot)
        data.ctrl[sc.arm_act] = self.solve(data, self.target_pos, self.target_rot)
        data.ctrl[sc.finger_act] = FINGER_MAX * (1.0 - a[6])
        return a
