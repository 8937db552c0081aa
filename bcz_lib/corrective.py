"""Corrective labels: DART demonstrations and DAgger with the scripted supervisor (chapter 3; paper §4, App. B).

A behaviour-cloned policy is only ever taught on the expert's states; its own
small errors take it to states no demonstration visits, where nobody told it
what to do. Two classic cures both need a supervisor that labels *any* state
(:class:`bcz_lib.oracle.Oracle`):

* **DART** (Laskey et al. 2017): while demonstrating, the operator's executed
  action is perturbed (here Gaussian noise on the translation, a fresh scale
  per episode), so the recording wanders off the ideal path and back; every
  recorded state is labelled with the oracle's clean action, so the data
  contains the *corrections*.
* **DAgger** (Ross et al. 2011): the policy drives, the oracle labels the states
  it visits, the data is aggregated and the policy retrained. A β-mixture lets
  the oracle drive a share of the steps, which keeps early rollouts near states
  that can still be recovered. States after the task object has been lost (a
  pick's object tipped over) are not recorded: they teach nothing about the
  task and crowd out the states that matter. This is the non-gated cousin of
  the paper's HG-DAgger (chapter 5), where a human decides when to take over.
* **HG-DAgger** (Kelly et al. 2019; §4): the policy drives and a supervisor
  (:class:`bcz_lib.supervisor.Supervisor` with the oracle, chapter 5's gate)
  takes over when it is about to fail; only the states it drives are labelled
  and learned from. Chapter 5's equal-data ablation uses it.

:func:`oracle_episode` runs one episode of any kind and returns what it
recorded: the policy's inputs (state features, or camera images) and the
oracle's 10-step trajectory labels with their masks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bcz_lib.labels import TRAJECTORY_LENGTH
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.oracle import Oracle
from bcz_lib.sim.env import make_env
from bcz_lib.sim.variation import CAMERA_FOVY
from bcz_lib.state_policy import state_features

LOST_TILT = 0.3  # radians: a picked object tipped this far over is lost (recording stops)
PICK_SKILLS = ("grasp", "pick-place", "stack")

Driver = Callable[[dict, np.ndarray], np.ndarray]  # (observation, state features) -> action


@dataclass
class Recording:
    """What one episode recorded: inputs and oracle labels, one row per labelled state."""

    success: bool
    steps: int
    features: list[np.ndarray] = field(default_factory=list)  # state features (the state policy's input)
    images: list[np.ndarray] = field(default_factory=list)  # camera images (the pixel policy's input)
    trajectories: list[np.ndarray] = field(default_factory=list)  # (10, 7) oracle labels
    masks: list[np.ndarray] = field(default_factory=list)  # (10,) which rows are valid
    grip_positions: list[np.ndarray] = field(default_factory=list)  # (3,) the grip point there, world frame
    oracle_steps: int = 0  # steps the oracle drove (all of them in a demonstration)
    takeovers: int = 0  # HG-DAgger: how often the supervisor took over
    task: str = ""  # the episode's task sentence

    @property
    def labels(self) -> np.ndarray:
        """(S, 7) step-0 labels."""
        return np.array([t[0] for t in self.trajectories], np.float32).reshape(-1, 7)


def object_lost(env, initial_tilt: float) -> bool:  # noqa: ANN001
    """True when a pick task's object has tipped over (its tilt grew by more than :data:`LOST_TILT`)."""
    if env.task.skill not in PICK_SKILLS or not env.task.objects:
        return False
    return env.world_state().objects[env.task.objects[0]].tilt - initial_tilt > LOST_TILT


def oracle_episode(task: str, seed: int, *, robot: int = 0, distractors: int | str = 1,
                   driver: Driver | None = None, beta: float = 0.0, noise: float = 0.0,
                   rng: np.random.Generator | None = None, images: bool = False, image_size: int = IMAGE_SIZE,
                   trajectory_length: int = TRAJECTORY_LENGTH, camera=None,  # noqa: ANN001
                   start: Callable | None = None, camera_fovy: float = CAMERA_FOVY,
                   supervisor: Any = None) -> Recording:
    """One episode labelled by the oracle (at every state, or with a ``supervisor`` at its take-overs; see the
    module docstring).

    ``driver=None`` is a demonstration: the oracle's own action is executed,
    plus N(0, ``noise``) metres on each translation axis (DART). With a
    ``driver`` (DAgger), the driver's action is executed, except on a
    ``beta`` share of the steps where the oracle's is; the driver is asked on
    every step either way, so that one with a memory sees consecutive frames. ``images`` records the
    camera frames at ``image_size`` (for a pixel policy) as well as the state
    features. ``start(env)``, if given, moves the arm after the reset and before the first
    recorded state (the fixed arm's jittered start, :func:`bcz_lib.single_task.jitter_start`).
    ``camera_fovy``: the head camera's field of view (:func:`bcz_lib.sim.env.make_env`).
    With a ``supervisor`` (HG-DAgger, with a ``driver``; a :class:`bcz_lib.supervisor.Supervisor`): it decides every step whether
    the driver's action goes through or it takes over (``beta`` is unused), and only the states it
    drives are labelled, by its own planner; the driver still sees every frame.
    """
    if supervisor is not None and driver is None:
        raise ValueError("an HG-DAgger episode needs a driver for the supervisor to watch")
    rng = np.random.default_rng(seed) if rng is None else rng
    env = make_env(task, distractors=distractors, robot=robot, seed=seed, render_images=images,
                   image_size=image_size, camera=camera, camera_fovy=camera_fovy)
    try:
        obs, _ = env.reset(seed=seed)
        if start is not None:
            start(env)
            obs = env._obs()
        oracle = Oracle(env) if supervisor is None else None
        if supervisor is not None:
            supervisor.reset(env)
            if not getattr(supervisor.expert, "labels_any_state", False) or supervisor.labels_policy_steps:
                raise ValueError("an HG-DAgger episode needs the oracle at the clutch, labelling only its take-overs: "
                                 "make_supervisor('oracle', ...), not 'expert' (it cannot label) or 'oracle-dagger'")
        start_tilt = env.world_state().objects[env.task.objects[0]].tilt if env.task.objects else 0.0
        rec = Recording(False, 0, task=task)
        recording = True
        for t in range(env.max_steps):
            feats = state_features(env)
            recording = recording and not object_lost(env, start_tilt)
            if supervisor is None:
                traj, mask = oracle.trajectory(env, trajectory_length)
            else:
                action, intervening = supervisor.step(env, obs, _watched(driver, feats))
                traj, mask = (supervisor.expert.trajectory(env, trajectory_length) if intervening
                              else (None, np.zeros(1, bool)))  # HG-DAgger: the policy's own steps are not labelled
                action = np.asarray(action, np.float64).copy()
                rec.oracle_steps += int(intervening)
            if recording and mask[0]:
                rec.features.append(feats)
                rec.trajectories.append(traj)
                rec.masks.append(mask)
                rec.grip_positions.append(obs["ee_pos"].copy())
                if images:
                    rec.images.append(obs["image"].copy())
            if supervisor is None:
                expert_action = traj[0].astype(np.float64) if mask[0] else np.zeros(7)
                # The driver sees every frame, also those the oracle drives: an actor with a memory (a
                # temporal ensemble) must not skip frames, or its memory would not be of consecutive steps.
                driven = None if driver is None else np.asarray(driver(obs, feats), np.float64).copy()
                if driven is None or rng.random() < beta:
                    action = expert_action.copy()
                    rec.oracle_steps += 1
                else:
                    action = driven
            if noise:
                action[:3] += rng.normal(0.0, noise, 3)
            obs, _, term, trunc, info = env.step(action)
            rec.success |= bool(info["success"])
            if term or trunc:
                break
        rec.steps = t + 1
        rec.takeovers = 0 if supervisor is None else len(supervisor.takeovers)
        return rec
    finally:
        env.close()


def _watched(driver: Driver, feats: np.ndarray) -> Callable[[dict], np.ndarray]:
    """``driver`` as the supervisor's ``policy(obs)``, shown every frame (its temporal ensemble's memory)."""
    def policy(obs: dict) -> np.ndarray:
        return np.asarray(driver(obs, feats), np.float32)

    policy.sees_every_frame = True  # type: ignore[attr-defined]
    return policy


DART_NOISE = 0.01  # metres: the largest per-episode std of the executed translation noise (bench learn's recipe)
DART_OPERATOR = "oracle"  # the catalog's operator of the oracle's episodes: DART demonstrations, its HG-DAgger take-overs


class DartDemonstrator:
    """DART's operator for ``bcz collect --expert oracle`` (chapter 3; Laskey et al. 2017; App. C).

    Built like a scripted expert, ``DartDemonstrator(task, operator, seed)``; every step it labels
    the current state with the oracle (:meth:`bcz_lib.oracle.Oracle.trajectory`), keeps that
    label in :attr:`last_label` (the session records it as the episode's ``oracle_trajectory``),
    and returns the label's step 0 plus N(0, :attr:`scale`) metres on each translation axis:
    the executed path wanders off the clean one and back, and every state on it carries the
    clean label. :attr:`scale` is drawn per episode, uniform in 0 .. ``noise``, from ``seed``
    (as in ``bcz bench learn``). Once a pick's object has tipped over (:func:`object_lost`) the
    states are still driven but masked out: they teach nothing about the task.
    """

    def __init__(self, task, operator: str = DART_OPERATOR, seed: int = 0, noise: float = DART_NOISE) -> None:  # noqa: ANN001
        from bcz_lib.tasks import get_task

        if noise < 0:
            raise ValueError(f"the DART noise is a standard deviation in metres, >= 0; got {noise}")
        from bcz_lib.oracle import RESUMABLE_SKILLS, resumable

        self.task = get_task(task)
        if not resumable(self.task):
            raise NotImplementedError(f"no DART demonstrations of {self.task.sentence!r}: the oracle cannot label its "
                                      f"{self.task.skill} states (it labels {', '.join(RESUMABLE_SKILLS)})")
        self.operator, self.seed = operator, int(seed)
        self.rng = np.random.default_rng([self.seed, 0xDA27])
        self.scale = float(self.rng.uniform(0.0, noise)) if noise else 0.0
        self.oracle: Oracle | None = None
        self.last_label: tuple[np.ndarray, np.ndarray] | None = None
        self._start_tilt = 0.0
        self._lost = False

    @property
    def episode_notes(self) -> dict:
        """What the episode's metadata records about its making."""
        return {"labels": "oracle", "dart_noise": self.scale}

    def reset(self, env) -> None:  # noqa: ANN001
        self.oracle = Oracle(env)
        objects = env.task.objects
        self._start_tilt = env.world_state().objects[objects[0]].tilt if objects else 0.0
        self._lost = False
        self.last_label = None

    def act(self, env) -> np.ndarray:  # noqa: ANN001
        if self.oracle is None:
            raise RuntimeError("call reset(env) after the env's reset first")
        traj, mask = self.oracle.trajectory(env)
        action = traj[0].astype(np.float64) if mask[0] else np.zeros(7)
        self._lost = self._lost or object_lost(env, self._start_tilt)
        self.last_label = (traj, np.zeros_like(mask) if self._lost else mask)
        if self.scale:
            action[:3] += self.rng.normal(0.0, self.scale, 3)
        return action


__all__ = ["DART_NOISE", "DART_OPERATOR", "LOST_TILT", "DartDemonstrator", "Recording", "object_lost",
           "oracle_episode"]
