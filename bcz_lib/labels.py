"""Actions as state differences: adaptive horizons and action targets (chapter 3; paper §5.2, App. C).

BC-Z does not clone the commands an operator sent at 10 Hz: those are tiny and
noisy, and a policy trained on them learns to move too slowly and to dither
(paper §5.2, "State Differences as Actions"; the N = 1 ablation of
``table:ablation-results``: 3% against 45%). Instead the label of state ``t``
is the *difference* between the end-effector pose at ``t`` and the pose a
horizon of ``N`` states ahead, with ``N`` chosen per state (App. C):

    start at N = 1 and increase N until the gripper of state t+N differs from
    that of state t by more than 0.01, or the L2 norm of the arm-joint
    difference exceeds 0.05; discard the label when nothing moves any more.

``N`` therefore grows in free space (the arm covers ground quickly, the label
is large) and shrinks near contact and around gripper changes, where a long
horizon would cut corners.

This module is read top to bottom in chapter 3:

1. :func:`adaptive_horizons` (App. C) and :func:`fixed_horizons` (the ablation);
2. :func:`delta_axis_angle` and :func:`state_difference`: the 7-D action that
   takes the robot from one recorded state to another;
3. :func:`action_targets`: the label of every state, plus the 10-step
   open-loop trajectory the policy also predicts (§5.3), with masks;
   :func:`labels_for_episode` does 1 and 3 for a recorded episode.
4. :func:`normalize_actions`: labels in the policy's units, the controller's
   per-step limits (:data:`ACTION_SCALE`, chapter 4).

Chapter 3's exercises grade a reader's function against these references
(:mod:`bcz_lib.exercises.ch3`).

Conventions (the same as the action space, :mod:`bcz_lib.sim.controller`)
---------------------------------------------------------------------------
An action is ``[dx, dy, dz, dax, day, daz, gripper]``:

* ``dx, dy, dz``: the change of the grip point's position, **world frame**,
  metres: ``ee_pos[t+N] - ee_pos[t]``.
* ``dax, day, daz``: the rotation vector (axis times angle, radians, angle in
  [0, pi]) of the **world-frame** delta ``R_delta = R[t+N] @ R[t].T``, so that
  ``R[t+N] = R_delta @ R[t]`` -- exactly how the controller composes an action
  with the current target (``target_rot = rotvec_to_mat(daa) @ base_rot``).
* ``gripper``: the *absolute* closure target in [0, 1] (1 = closed) -- not a
  difference. :func:`action_targets` takes it from whatever closure array it
  is given (``gripper[t+N]``); :func:`labels_for_episode` gives it the
  closure the operator *commanded* into state ``t+N`` (the recorded action's
  last component), not the *measured* closure. The two differ exactly when it
  matters: a hand closed on the bottle measures 0.23, because the bottle stops
  the fingers, while the operator commanded 1.0. A policy taught the measured
  value is taught a loose grip (chapter 4, "what we tried": the fix cut the
  gripper's validation loss by a third; closed-loop success did not move).
  The *horizons* still use the measured closure: a gripper change is
  detected where the fingers actually moved.

Quaternions are ``(w, x, y, z)`` as MuJoCo and the environment record them;
they need not be unit (they are normalised) and ``q`` and ``-q`` give the same
label. Labels are not clipped: the controller clips an executed action to
``MAX_DXYZ`` / ``MAX_DAA``, the labels keep the recorded motion.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

JOINT_THRESHOLD = 0.05  # radians, L2 norm over the 7 arm joints (App. C)
GRIPPER_THRESHOLD = 0.01  # closure units, [0, 1] scale (App. C)
TRAJECTORY_LENGTH = 10  # steps of the open-loop trajectory the policy predicts (§5.3)


# --------------------------------------------------------------------------- 1. horizons
def _as_gripper(gripper: Any, length: int | None = None) -> np.ndarray:
    """``gripper`` as a float64 (T,) array; a recorded (T, 1) column is accepted too."""
    g = np.asarray(gripper, dtype=np.float64)
    if g.ndim == 2 and g.shape[1] == 1:
        g = g[:, 0]
    if g.ndim != 1:
        raise ValueError(f"gripper must have shape (T,) (or (T, 1)), got shape {g.shape}")
    if length is not None and g.shape[0] != length:
        raise ValueError(f"gripper has {g.shape[0]} states but the episode has {length}")
    if not np.all(np.isfinite(g)):
        raise ValueError("gripper has non-finite values")
    return g


def adaptive_horizons(
    joint_positions: np.ndarray,
    gripper: np.ndarray,
    joint_threshold: float = JOINT_THRESHOLD,
    gripper_threshold: float = GRIPPER_THRESHOLD,
) -> np.ndarray:
    """The adaptive state-difference horizon N of every state (chapter 3; paper App. C).

    Parameters
    ----------
    joint_positions
        (T, J) arm joint positions of one episode, radians (J = 7 for the Panda).
    gripper
        (T,) measured gripper closure in [0, 1] (a (T, 1) column is accepted).
    joint_threshold, gripper_threshold
        App. C's 0.05 (L2 norm over the joints) and 0.01; must be >= 0.

    Returns
    -------
    numpy.ndarray
        (T,) int64. Entry ``t`` is the smallest ``N >= 1`` such that
        ``abs(gripper[t+N] - gripper[t]) > gripper_threshold`` or
        ``norm(joint_positions[t+N] - joint_positions[t]) > joint_threshold``
        (both inequalities strict), and 0 where no later state of the episode
        satisfies either: the label is discarded, nothing moves any more. So
        ``0 <= N[t] <= T - 1 - t``, and the last state is always 0.

    Each state compares its future with *itself* (not with the previous state),
    so a slow drift is caught once it has added up. O(T^2 J) numpy work, about
    a millisecond per 100 states.
    """
    q = np.asarray(joint_positions, dtype=np.float64)
    if q.ndim != 2:
        raise ValueError(f"joint_positions must have shape (T, J), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("joint_positions has non-finite values")
    g = _as_gripper(gripper, q.shape[0])
    for name, value in (("joint_threshold", joint_threshold), ("gripper_threshold", gripper_threshold)):
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")

    horizons = np.zeros(q.shape[0], dtype=np.int64)
    for t in range(q.shape[0] - 1):
        joint_moved = np.linalg.norm(q[t + 1:] - q[t], axis=1) > joint_threshold
        gripper_moved = np.abs(g[t + 1:] - g[t]) > gripper_threshold
        moved = joint_moved | gripper_moved  # moved[k] is about state t + 1 + k
        first = int(np.argmax(moved))
        if moved[first]:
            horizons[t] = first + 1
    return horizons


def fixed_horizons(T: int, n: int) -> np.ndarray:
    """Horizon ``n`` for every state it fits: the fixed-N ablation (chapter 3; paper §6, ``table:ablation-results``).

    Returns (T,) int64 with ``n`` where ``t + n <= T - 1`` and 0 (label
    discarded) for the last ``n`` states, whose target would lie past the end
    of the episode. In particular N = 1 -- the paper's "no adaptive state-diff"
    ablation -- labels every state with the difference to the next one, and
    the last state has no label (there is no next state; it is *not* labelled
    with a zero action).

    Unlike :func:`adaptive_horizons` this does not discard states where nothing
    moves: their labels are (near) zero actions, which is part of what the
    ablation shows.
    """
    if int(T) != T or T < 0:
        raise ValueError(f"T must be an integer >= 0, got {T!r}")
    if int(n) != n or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    T, n = int(T), int(n)
    return np.where(np.arange(T) + n <= T - 1, n, 0).astype(np.int64)


def still_fraction(joint_positions: np.ndarray, gripper: np.ndarray, joint_threshold: float = JOINT_THRESHOLD,
                   gripper_threshold: float = GRIPPER_THRESHOLD) -> float:
    """The share of an episode's N = 1 labels that say "barely move" (chapter 3's label ablation; §6.3).

    Over the labelled states ``t = 0 .. T-2``: the fraction whose next state
    moves neither the joints by more than ``joint_threshold`` (L2) nor the
    gripper by more than ``gripper_threshold`` -- exactly the states where
    :func:`adaptive_horizons` looks further ahead (N > 1) or drops the label.
    A policy cloned from N = 1 labels learns those near-zero actions too, which
    is why it "moves too slowly" (the paper's reading of its 3%).
    """
    q = np.asarray(joint_positions, dtype=np.float64)
    if q.ndim != 2 or q.shape[0] < 2:
        raise ValueError(f"joint_positions must have shape (T, J) with T >= 2, got shape {q.shape}")
    g = _as_gripper(gripper, q.shape[0])
    moved = (np.linalg.norm(np.diff(q, axis=0), axis=1) > joint_threshold) | (np.abs(np.diff(g)) > gripper_threshold)
    return float(1.0 - moved.mean())


# --------------------------------------------------------------------------- 2. one state difference
def _unit_quats(quats: Any, length: int | None = None) -> np.ndarray:
    q = np.asarray(quats, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"ee_quat must have shape (T, 4) (w, x, y, z), got shape {q.shape}")
    if length is not None and q.shape[0] != length:
        raise ValueError(f"ee_quat has {q.shape[0]} states but ee_pos has {length}")
    norms = np.linalg.norm(q, axis=1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(norms < 1e-6):
        raise ValueError("ee_quat must be finite, non-zero quaternions")
    return q / norms


def delta_axis_angle(quat_from: np.ndarray, quat_to: np.ndarray) -> np.ndarray:
    """World-frame rotation vector taking orientation ``quat_from`` to ``quat_to`` (chapter 3; paper §5.2).

    ``quat_from`` and ``quat_to`` are (..., 4) quaternions (w, x, y, z) of
    rotations ``R_a`` and ``R_b``. Returns (..., 3): axis times angle (radians,
    angle in [0, pi], the shorter way round) of ``R_b @ R_a.T``, i.e. of the
    quaternion ``q_b * conj(q_a)``. Executing it as an action rotates ``R_a``
    onto ``R_b`` (``R_b = R_delta @ R_a``, see :mod:`bcz_lib.sim.controller`).
    """
    a = np.asarray(quat_from, dtype=np.float64)
    b = np.asarray(quat_to, dtype=np.float64)
    if a.shape[-1:] != (4,) or b.shape[-1:] != (4,):
        raise ValueError(f"quaternions must have shape (..., 4) (w, x, y, z), got {a.shape} and {b.shape}")
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    aw, av = a[..., :1], -a[..., 1:]  # conj(q_a)
    bw, bv = b[..., :1], b[..., 1:]
    w = bw * aw - np.sum(bv * av, axis=-1, keepdims=True)  # Hamilton product q_b * conj(q_a)
    v = bw * av + aw * bv + np.cross(bv, av)
    sign = np.where(w < 0, -1.0, 1.0)  # q and -q are the same rotation: take w >= 0
    w, v = w * sign, v * sign
    s = np.linalg.norm(v, axis=-1, keepdims=True)  # sin(angle / 2)
    angle = 2.0 * np.arctan2(s, w)
    # axis * angle = v * angle / sin(angle / 2); for a tiny angle that ratio tends to 2 (and w to 1)
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-12), 2.0)
    return v * scale


def _differences(pos: np.ndarray, quat: np.ndarray, grip: np.ndarray,
                 src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(K, 7) actions from states ``src`` to states ``dst`` (index arrays of length K)."""
    return np.concatenate([pos[dst] - pos[src], delta_axis_angle(quat[src], quat[dst]), grip[dst, None]], axis=1)


def _check_poses(ee_pos: Any, ee_quat: Any, gripper: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = np.asarray(ee_pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"ee_pos must have shape (T, 3), got shape {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("ee_pos has non-finite values")
    return pos, _unit_quats(ee_quat, pos.shape[0]), _as_gripper(gripper, pos.shape[0])


def state_difference(ee_pos: np.ndarray, ee_quat: np.ndarray, gripper: np.ndarray,
                     t: int, t_next: int) -> np.ndarray:
    """The 7-D action from state ``t`` to state ``t_next`` of an episode (chapter 3; paper §5.2).

    ``ee_pos`` (T, 3) world-frame metres, ``ee_quat`` (T, 4) (w, x, y, z),
    ``gripper`` (T,) closure. Returns float64 ``[dx, dy, dz, dax, day, daz,
    gripper]`` = ``ee_pos[t_next] - ee_pos[t]``, :func:`delta_axis_angle` of
    the two orientations (world frame), ``gripper[t_next]``.
    """
    pos, quat, grip = _check_poses(ee_pos, ee_quat, gripper)
    T = pos.shape[0]
    if not (0 <= t < T and 0 <= t_next < T):
        raise ValueError(f"t = {t} and t_next = {t_next} must both lie in [0, {T - 1}]")
    return _differences(pos, quat, grip, np.array([t]), np.array([t_next]))[0]


# --------------------------------------------------------------------------- 3. every state's targets
@dataclass(frozen=True)
class ActionTargets:
    """The labels of one episode (chapter 3; paper §5.2, §5.3, App. C). T states, L = trajectory length.

    Attributes
    ----------
    horizons
        (T,) int64, the N of every state (0 = no label).
    keep
        (T,) bool, states that have a label (``horizons > 0``); train on these only.
    action
        (T, 7) float32 ``[dx, dy, dz, dax, day, daz, gripper]`` from state t to
        state ``t + horizons[t]`` (see the module docstring for frames); zeros
        where not ``keep``.
    trajectory
        (T, L, 7) float32, the open-loop trajectory: step k is the action from
        ``s_k`` to ``s_{k+1}``, with ``s_0 = t`` and ``s_{k+1} = s_k +
        horizons[s_k]``. Each step is *relative to its own state* ``s_k``:
        applied one after the other to the pose of state t they reproduce the
        poses of ``s_1, s_2, ...``. Step 0 is ``action``. Zeros where masked.
    trajectory_mask
        (T, L) bool, False once the chain has run out (a state with horizon 0);
        ``trajectory_mask[:, 0] == keep``, and a False is never followed by a True.
    trajectory_index
        (T, L) int64, the state ``s_{k+1}`` each step reaches, -1 where masked
        (``ee_pos[trajectory_index]`` gives the waypoints to draw).
    """

    horizons: np.ndarray
    keep: np.ndarray
    action: np.ndarray
    trajectory: np.ndarray
    trajectory_mask: np.ndarray
    trajectory_index: np.ndarray

    @property
    def xyz(self) -> np.ndarray:
        """(T, 3) delta position, world frame, metres."""
        return self.action[:, 0:3]

    @property
    def axis_angle(self) -> np.ndarray:
        """(T, 3) delta rotation vector, world frame, radians."""
        return self.action[:, 3:6]

    @property
    def gripper(self) -> np.ndarray:
        """(T,) gripper closure target."""
        return self.action[:, 6]

    def as_dict(self) -> dict[str, np.ndarray]:
        """The fields as a plain dict (what the exercise checks compare)."""
        return {"keep": self.keep, "action": self.action, "trajectory": self.trajectory,
                "trajectory_mask": self.trajectory_mask}


def _check_horizons(horizons: Any, T: int) -> np.ndarray:
    h = np.asarray(horizons)
    if h.shape != (T,):
        raise ValueError(f"horizons must have shape ({T},) like the episode, got shape {h.shape}")
    whole_floats = h.dtype.kind == "f" and np.all(np.isfinite(h)) and np.all(h == np.round(h))
    if h.dtype.kind not in "iu" and not whole_floats:
        raise ValueError(f"horizons must be integers, got dtype {h.dtype}")
    h = h.astype(np.int64)
    bad = np.flatnonzero((h < 0) | (np.arange(T) + h > T - 1))
    if bad.size:
        t = int(bad[0])
        raise ValueError(f"horizons[{t}] = {h[t]} must lie in [0, {T - 1 - t}] (0 = no label; "
                         f"the target state t + N must exist)")
    return h


def action_targets(ee_pos: np.ndarray, ee_quat: np.ndarray, gripper: np.ndarray, horizons: np.ndarray,
                   trajectory_length: int = TRAJECTORY_LENGTH) -> ActionTargets:
    """Action labels and open-loop trajectories of one episode (chapter 3; paper §5.2, App. C).

    Parameters
    ----------
    ee_pos
        (T, 3) grip-point positions, world frame, metres.
    ee_quat
        (T, 4) grip-site orientations, quaternions (w, x, y, z), world frame.
    gripper
        (T,) measured closure in [0, 1] (a (T, 1) column is accepted).
    horizons
        (T,) integers from :func:`adaptive_horizons` or :func:`fixed_horizons`:
        ``0 <= horizons[t] <= T - 1 - t``, 0 = no label.
    trajectory_length
        L, the number of chained steps (10 in the paper).

    Returns
    -------
    ActionTargets
        For every state ``t`` with ``horizons[t] = N > 0``: ``ee_pos[t+N] -
        ee_pos[t]`` (world frame), the world-frame axis-angle of ``R[t+N] @
        R[t].T``, ``gripper[t+N]``; and the L-step trajectory chained by the
        same rule, masked where it runs out. See :class:`ActionTargets`.
    """
    pos, quat, grip = _check_poses(ee_pos, ee_quat, gripper)
    T = pos.shape[0]
    h = _check_horizons(horizons, T)
    if int(trajectory_length) != trajectory_length or trajectory_length < 1:
        raise ValueError(f"trajectory_length must be an integer >= 1, got {trajectory_length!r}")
    L = int(trajectory_length)

    trajectory = np.zeros((T, L, 7), dtype=np.float32)
    mask = np.zeros((T, L), dtype=bool)
    index = np.full((T, L), -1, dtype=np.int64)
    state = np.arange(T)  # s_k of every start state t
    alive = np.ones(T, dtype=bool)  # the chain of t has not run out yet
    for k in range(L):
        alive &= h[state] > 0
        src = state[alive]
        dst = src + h[src]
        trajectory[alive, k] = _differences(pos, quat, grip, src, dst)
        mask[alive, k] = True
        index[alive, k] = dst
        state = np.where(alive, state + h[state], state)
    return ActionTargets(horizons=h, keep=h > 0, action=trajectory[:, 0].copy(), trajectory=trajectory,
                         trajectory_mask=mask, trajectory_index=index)


def labels_for_episode(episode: Mapping[str, np.ndarray] | Any, mode: Literal["adaptive", "fixed"] = "adaptive",
                       n: int = 1, *, trajectory_length: int = TRAJECTORY_LENGTH,
                       joint_threshold: float = JOINT_THRESHOLD,
                       gripper_threshold: float = GRIPPER_THRESHOLD,
                       gripper_target: Literal["command", "measured"] = "command",
                       pose_target: Literal["command", "measured"] = "command") -> ActionTargets:
    """Horizons and targets of one recorded episode (chapter 3; paper §5.2, App. C).

    ``episode`` is a mapping (a dict, an opened ``.npz``) or an object with
    attributes (:class:`bcz_lib.episodes.Episode`) holding the environment's
    per-state arrays: ``ee_pos`` (S, 3), ``ee_quat`` (S, 4), ``gripper`` (S,)
    or (S, 1), ``joints`` (S, 7) (needed for ``mode="adaptive"`` only). A
    recorded episode of T steps has S = T + 1 states; every state gets a row,
    and the final one (no future) is never kept. ``mode="adaptive"`` uses
    :func:`adaptive_horizons` with the given thresholds; ``mode="fixed"`` uses
    :func:`fixed_horizons` with ``n`` (the ablation; N = 1 is the paper's "no
    adaptive state-diff"). ``gripper_target="command"`` (default) labels the
    gripper with the closure the operator commanded (:func:`commanded_closure`,
    when the episode has ``actions``), ``"measured"`` with the measured one
    (see the module docstring for why the policy must learn the command).
    ``pose_target="command"`` (default) differences the poses the arm was
    *sent to* (:func:`commanded_poses`), ``"measured"`` the measured poses;
    the horizons always come from the measured joints and closure.
    """
    def get(name: str) -> Any:
        return episode.get(name) if isinstance(episode, Mapping) else getattr(episode, name, None)

    for name, value in (("gripper_target", gripper_target), ("pose_target", pose_target)):
        if value not in ("command", "measured"):
            raise ValueError(f"{name} must be 'command' or 'measured', got {value!r}")
    needed = ("ee_pos", "ee_quat", "gripper") + (("joints",) if mode == "adaptive" else ())
    missing = [name for name in needed if get(name) is None]
    if missing:
        raise KeyError(f"episode lacks {', '.join(missing)}")
    if mode == "adaptive":
        horizons = adaptive_horizons(get("joints"), get("gripper"), joint_threshold, gripper_threshold)
    elif mode == "fixed":
        horizons = fixed_horizons(np.asarray(get("ee_pos")).shape[0], n)
    else:
        raise ValueError(f"mode must be 'adaptive' or 'fixed', got {mode!r}")
    pos, quat, target = get("ee_pos"), get("ee_quat"), get("gripper")
    if pose_target == "command" and get("actions") is not None:
        pos, quat = commanded_poses(pos, quat, get("actions"))
    if gripper_target == "command" and get("actions") is not None:
        target = commanded_closure(get("actions"), np.asarray(get("ee_pos")).shape[0])
    return action_targets(pos, quat, target, horizons, trajectory_length)


def commanded_poses(ee_pos: np.ndarray, ee_quat: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S, 3) positions and (S, 4) quaternions the arm was *sent to* at each state (chapter 3; paper §5.2).

    The controller keeps a target pose and adds each (clipped) action to it
    (:func:`bcz_lib.sim.controller.next_target`); the servos then chase that
    target and, in this simulation, trail it by up to 2 cm at full speed. So
    the measured pose of state ``t + N`` is not where the operator sent the arm
    by then, and a difference of *measured* states, executed by the same
    controller, does not retrace the demonstration: of 20 recorded demos
    replayed with measured-state labels 6 succeeded, against 18 with the
    recorded commands (chapter 3, "Labels that retrace the demo"). This
    function replays the controller's target update on the recorded states and
    actions: state 0's target is its measured pose (the controller is reset
    there), state ``s`` holds the target after action ``s - 1``. Differences of
    these poses are the labels a stiff real arm, which reaches its target within
    the 0.1 s step, would give from its measured states.
    """
    from bcz_lib.sim.controller import clip_action

    pos_m, quat_m, _ = _check_poses(ee_pos, ee_quat, np.zeros(len(np.asarray(ee_pos))))
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 2 or a.shape != (pos_m.shape[0] - 1, 7):
        raise ValueError(f"actions must have shape ({pos_m.shape[0] - 1}, 7) for {pos_m.shape[0]} states, got {a.shape}")
    rot_m = np.array([_quat_mat(q) for q in quat_m])
    pos, rot = pos_m[0].copy(), rot_m[0].copy()
    out_pos, out_rot = [pos], [rot]
    for t in range(a.shape[0]):
        step = clip_action(a[t])
        pos, rot = pos + step[:3], _rotvec_mat(step[3:6]) @ rot
        out_pos.append(pos)
        out_rot.append(rot)
    return np.array(out_pos), np.array([_mat_quat(r) for r in out_rot])


def _rotvec_mat(v: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def _quat_mat(q: np.ndarray) -> np.ndarray:
    import mujoco

    m = np.empty(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=np.float64))
    return m.reshape(3, 3)


def _mat_quat(m: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.asarray(m, dtype=np.float64).ravel())
    return q


def commanded_closure(actions: np.ndarray, states: int) -> np.ndarray:
    """(S,) the gripper closure commanded into each state: ``actions[s - 1, 6]`` for ``s >= 1`` (chapter 3).

    State 0 (nothing commanded yet) takes the first command. ``actions`` is the
    episode's (T, 7) record and ``states`` its S = T + 1 states.
    """
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 7 or a.shape[0] != states - 1:
        raise ValueError(f"actions must have shape ({states - 1}, 7) for {states} states, got {a.shape}")
    closure = a[:, 6]
    if closure.size == 0:
        return np.zeros(states)
    return np.clip(np.r_[closure[:1], closure], 0.0, 1.0)


# --------------------------------------------------------------------------- 4. the policy's units
#: The policy predicts actions in units of the controller's per-step limits (5 cm, 0.25 rad):
#: adaptive state differences are a few centimetres, so in metres their Huber loss (~1e-4)
#: would vanish beside the gripper's log loss (~0.5) even with App. D's weights 100 / 10 / 0.5,
#: and the shared torso would learn almost nothing about where to move. Targets are divided
#: by this scale (:func:`normalize_actions`, in the training loader), predictions multiplied
#: back (:func:`bcz_lib.policy.to_actions`); the gripper closure is left as it is.
ACTION_SCALE = np.array([0.05, 0.05, 0.05, 0.25, 0.25, 0.25, 1.0], np.float32)


def normalize_actions(actions: np.ndarray) -> np.ndarray:
    """Actions ``(..., 7)`` in metres / radians -> the policy's units (:data:`ACTION_SCALE`)."""
    return (np.asarray(actions, np.float32) / ACTION_SCALE).astype(np.float32)
