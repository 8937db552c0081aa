"""Re-simulating a recorded episode: its own actions, or actions derived from its labels (chapters 2 and 3).

An episode file keeps the seed of its scene, the robot variant and every
action, so the simulator can rebuild the scene and run it again. Two places
need that:

* the episode browser's meshcat replay (:mod:`bcz_lib.browse`) runs the
  *recorded* actions and reports how far the re-run strays from the recorded
  joints (1e-7 rad: the simulation is deterministic);
* chapter 3's **retrace check** runs the *labels* instead. A label is what a
  perfect policy would output in that state; executed one after the other from
  the same start, labels that mean what the controller means retrace the demo
  and succeed. :func:`label_actions` turns an episode's labels into that action
  sequence and :func:`retrace_table` measures the success of each labelling
  over many demos (``bcz bench labels``).

The measurement that motivated it (chapter 3, "Labels that retrace the demo"):
differences of *measured* states, replayed, succeeded on 6 of 20 demos whose
recorded commands succeed on 18; the servos trail the controller's target by
up to 2 cm, so a measured difference is not what the operator commanded.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bcz_lib.episodes import Episode
from bcz_lib.modes import IMAGE_SIZE


@dataclass
class Replay:
    """One re-simulated episode (chapter 2/3)."""

    qpos: list[np.ndarray]  # full MuJoCo qpos of every state, the start included
    joints: np.ndarray  # (S, 7) arm joints of every state
    ee_pos: np.ndarray  # (S, 3) grip-site positions
    success: bool  # the success detector fired at some step
    joint_error: float  # largest |joint - recorded joint| over the recorded states (radians)
    env: Any = field(default=None, repr=False)  # the environment, when ``keep_env=True`` (close it)


def replay_episode(episode: Episode, actions: np.ndarray | None = None, *, keep_env: bool = False) -> Replay:
    """Rebuild ``episode``'s scene from its seed and run ``actions`` (default: the recorded ones) (chapters 2-3).

    Raises ``ValueError`` when the episode has no seed (its scene cannot be
    rebuilt) or ``actions`` is not a (K, 7) array. Runs every action even after
    success, so the states line up with the recording.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    from bcz_lib.sim.env import make_env

    meta = episode.metadata
    if meta.get("seed") is None:
        raise ValueError("this episode has no seed, so its scene cannot be rebuilt (human videos and "
                         "imported recordings have none)")
    acts = np.asarray(episode.actions if actions is None else actions, dtype=np.float64)
    if acts.ndim != 2 or acts.shape[1] != 7:
        raise ValueError(f"actions must have shape (K, 7), got {acts.shape}")
    env = make_env(meta["task"], distractors=meta.get("distractors") or 1, robot=int(meta.get("robot") or 0),
                   seed=int(meta["seed"]), image_size=int(meta.get("image_size") or IMAGE_SIZE), render_images=False,
                   max_steps=len(acts) + 1)
    try:
        env.reset(seed=int(meta["seed"]))
        qpos, joints, ee = [env.data.qpos.copy()], [env.data.qpos[env.scene.arm_qpos].copy()], []
        ee.append(env.data.site_xpos[env.scene.grip_site].copy())
        success = False
        for action in acts:
            _, _, terminated, _, info = env.step(action)
            success |= bool(info["success"])
            qpos.append(env.data.qpos.copy())
            joints.append(env.data.qpos[env.scene.arm_qpos].copy())
            ee.append(env.data.site_xpos[env.scene.grip_site].copy())
    except BaseException:
        env.close()
        raise
    joints_arr = np.asarray(joints)
    recorded = np.asarray(episode.joints, float)
    n = min(len(recorded), len(joints_arr))
    error = float(np.abs(joints_arr[:n] - recorded[:n]).max(initial=0.0))
    if not keep_env:
        env.close()
        env = None
    return Replay(qpos, joints_arr, np.asarray(ee), success, error, env)


def label_actions(episode: Episode, hold_steps: int = 10, **label_options: Any) -> np.ndarray:
    """The action sequence a perfect policy would send in the recorded states: each state's label (chapter 3).

    ``label_options`` go to :func:`bcz_lib.labels.labels_for_episode` (``mode``,
    ``n``, ``pose_target``, ``gripper_target``). A state without a label (nothing
    moves any more) holds still with the last labelled closure; ``hold_steps``
    such steps are appended so that a released object can settle.
    """
    from bcz_lib.labels import labels_for_episode

    targets = labels_for_episode(episode, **label_options)
    acts = np.asarray(targets.action[:-1], dtype=np.float64).copy()  # one action per recorded step
    keep = np.asarray(targets.keep[:-1], bool)
    closure = 0.0
    for t in range(len(acts)):
        if keep[t]:
            closure = acts[t, 6]
        else:
            acts[t] = np.r_[np.zeros(6), closure]
    hold = np.tile(np.r_[np.zeros(6), closure], (int(hold_steps), 1))
    return np.vstack([acts, hold])


#: The labellings chapter 3 compares: name -> options of :func:`label_actions` (``None``: the recorded commands).
LABELLINGS: dict[str, dict[str, Any] | None] = {
    "recorded commands": None,
    "measured poses, adaptive N": {"mode": "adaptive", "pose_target": "measured"},
    "commanded poses, adaptive N": {"mode": "adaptive", "pose_target": "command"},
    "commanded poses, N = 1": {"mode": "fixed", "n": 1, "pose_target": "command"},
    "commanded poses, N = 3": {"mode": "fixed", "n": 3, "pose_target": "command"},
}


def retrace_table(episodes: Sequence[Episode], labellings: dict[str, dict[str, Any] | None] | None = None,
                  progress: bool = False) -> dict[str, dict[str, float]]:
    """Replay every episode under every labelling: success rate and mean final grip-point error (chapter 3).

    Returns ``{name: {"success", "std", "episodes", "final_error_m"}}``; the
    final error is the distance between the replay's grip point and the
    recording's at the demo's last state.
    """
    from tqdm import tqdm

    from bcz_lib.stats import success_rate

    labellings = LABELLINGS if labellings is None else labellings
    out: dict[str, dict[str, float]] = {}
    for name, options in labellings.items():
        wins, errors = [], []
        for ep in tqdm(episodes, desc=name, disable=not progress):
            acts = None if options is None else label_actions(ep, **options)
            rep = replay_episode(ep, acts)
            wins.append(float(rep.success))
            errors.append(float(np.linalg.norm(rep.ee_pos[ep.length] - np.asarray(ep.ee_pos[-1], float))))
        rate, std = success_rate(wins)
        out[name] = {"success": rate, "std": std, "episodes": len(wins),
                     "final_error_m": float(np.mean(errors))}
    return out
