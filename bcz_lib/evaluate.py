"""Closed-loop evaluation of a policy: success per task over seeded episodes (chapters 4 and 7; paper §6).

The paper scores a policy by running it on the robot and counting successes:
for each task, N episodes; the rate is reported as ``mean (std)``, the std
being one standard deviation of the estimated mean (:mod:`bcz_lib.stats`);
with 1 or 4-5 distractor objects on the table; conditioned on a one-hot task
id, a sentence embedding or a human-video embedding (``table:traintasks``,
``table:holdouttasks``). Here the robot is the MuJoCo tabletop and the judge is
the task's success detector (:mod:`bcz_lib.success`).

Read top to bottom:

1. :func:`~bcz_lib.stats.wilson_interval` (from :mod:`bcz_lib.stats`) -- a 95% interval for a rate
   that, unlike ``mean ± 2 std``, never leaves [0, 1] and is not empty at 0/N or N/N.
2. :func:`episode_schedule` -- which episodes to run. Episode ``k`` of task
   ``t`` gets its env seed, robot variant (one of 12) and distractor count from
   ``SeedSequence([seed, t, k])``, with ``t`` the task's stable index in the
   registry: the same episode whatever else is evaluated, in whatever order.
3. :func:`evaluate_policy` -- the closed loop at 10 Hz. ``n_envs``
   environments step in lockstep in one process; their head-camera images are
   stacked into one forward pass, and only the *first* predicted action of
   each 10-step trajectory is executed (§5.3). An environment whose episode
   ends is reset to the next episode of the schedule. Because every episode
   is seeded on its own and the network is in eval mode (no batch
   statistics), outcomes do not depend on ``n_envs``: the same run twice is
   identical bit for bit; ``n_envs=4`` vs ``1`` differ only by the float
   rounding of batched convolutions (about 1e-7 on an action).
4. :class:`EvalResult` -- per-task rates (:class:`TaskResult`), per-episode
   records for failure analysis (:class:`EpisodeRecord`: seed, robot, length,
   final distances, ...), and a few :class:`~bcz_lib.rollout_recording.Recording` s
   (qpos + camera frames) that become a filmstrip PNG and a meshcat animation
   (:mod:`bcz_lib.rollout_recording`).
5. ``bcz eval`` -- the command line (:mod:`bcz_lib.commands.eval`).

Heavy imports (torch, mujoco) happen inside the functions, so ``bcz --help``
stays fast.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bcz_lib import runs
from bcz_lib.artifacts import MissingArtifactError, data_path
from bcz_lib.conditioning import Conditioning, EmbeddingSource, embedding_table
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.object_sets import TABLE_SURFACE
from bcz_lib.rollout_recording import Recording
from bcz_lib.sim.variation import N_ROBOTS
from bcz_lib.stats import format_rate, success_rate, wilson_interval
from bcz_lib.tasks import Task, all_tasks, get_task
from bcz_lib.temporal_ensemble import TemporalEnsemble


#: The shipped language-conditioned policy (``bcz eval`` without ``--checkpoint``).
DEFAULT_CHECKPOINT = "checkpoints/policy100_language.safetensors"  # chapter 7's policy: all 100 training tasks

_TASK_UID: dict[str, int] = {t.sentence: i for i, t in enumerate(all_tasks())}


# --------------------------------------------------------------------------- 1. intervals
# wilson_interval lives in bcz_lib.stats (every chapter's rates share it); imported above.


# --------------------------------------------------------------------------- 2. the schedule
@dataclass(frozen=True)
class EpisodeSpec:
    """One evaluation episode: episode ``episode`` of ``task``, in world ``seed`` with ``robot``, ``distractors``."""

    index: int  # position in the schedule
    task: str
    episode: int
    seed: int
    robot: int
    distractors: int


def episode_schedule(tasks: Sequence[str | Task], episodes: int, seed: int = 0,
                     distractors: int | str = 1, scene_seed: int | None = None) -> list[EpisodeSpec]:
    """The seeded episodes of an evaluation, task by task (chapter 7; paper §6).

    Episode ``k`` of task ``t`` draws its env seed, its robot variant (one of
    :data:`~bcz_lib.sim.variation.N_ROBOTS`) and its number of distractors
    (within ``distractors``: 1, ``"4-5"``, an int 0-5) from
    ``SeedSequence([seed, uid(t), k])``, ``uid`` being the task's index among
    all 128: evaluating a subset of tasks, or in another order, runs the same
    episodes. ``scene_seed`` replaces every env seed (one fixed object layout,
    as a ``bcz collect --scene-seed`` collection; the robots still vary), and
    needs a fixed number of distractors.
    """
    from bcz_lib.sim.env import parse_distractors

    if int(episodes) < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes!r}")
    lo, hi = parse_distractors(distractors)
    if scene_seed is not None and lo != hi:
        raise ValueError(f"a fixed scene (scene_seed) needs a fixed number of distractors, got {distractors!r}")
    specs: list[EpisodeSpec] = []
    for task in dict.fromkeys(get_task(t).sentence for t in tasks):
        for k in range(int(episodes)):
            rng = np.random.default_rng(np.random.SeedSequence([int(seed), _TASK_UID[task], k]))
            env_seed, robot, n = int(rng.integers(2**31 - 1)), int(rng.integers(N_ROBOTS)), int(rng.integers(lo, hi + 1))
            if scene_seed is not None:
                env_seed = int(scene_seed)
            specs.append(EpisodeSpec(len(specs), task, k, env_seed, robot, n))
    return specs


# --------------------------------------------------------------------------- 3. results
@dataclass
class EpisodeRecord:
    """What happened in one episode (for failure analysis: ``last-centimetre`` errors, §6.2).

    Distances are in metres, at the last step; ``None`` where the task has no
    such object (the arm-only circle task has no object; only tasks with an
    object target have ``object_to_target``). ``object`` is the task's first
    object (the grasped one, or the wiping tool).
    """

    index: int
    task: str
    episode: int
    seed: int
    robot: int
    distractors: int
    objects: list[str]
    success: bool
    length: int  # control steps taken (10 Hz)
    unstable: bool
    ee_to_object: float | None
    object_to_target: float | None  # xy distance, object to target object
    initial_object_to_target: float | None
    object_displacement: float | None  # how far the object moved from its start
    final_gripper: float  # measured closure, 1 = closed
    closest_ee_to_object: float | None = None  # the nearest the grip came to the object, over the episode
    other_displacement: float | None = None  # the most any other object moved from its start (wrong object?)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class TaskResult:
    """One task's success rate: mean, std of the mean (paper's parentheses), Wilson 95% interval."""

    task: str
    successes: int
    episodes: int
    success: float
    std: float
    wilson: tuple[float, float]
    mean_length: float

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["wilson"] = list(self.wilson)
        return d


@dataclass
class EvalResult:
    """The outcome of :func:`evaluate_policy`: per-task rates, per-episode records, recordings, timing."""

    tasks: dict[str, TaskResult]
    episodes: list[EpisodeRecord]
    recordings: list[Recording]
    config: dict[str, Any]
    wall_time_s: float
    env_steps: int

    @property
    def mean_success(self) -> float:
        """The average of the per-task rates (how the paper averages a table)."""
        return float(np.mean([r.success for r in self.tasks.values()]))

    @property
    def steps_per_s(self) -> float:
        return self.env_steps / self.wall_time_s if self.wall_time_s > 0 else float("nan")

    def summary(self) -> dict[str, dict[str, float | int]]:
        """``{sentence: {"success", "std", "episodes"}}`` -- what ``bcz eval --json`` prints."""
        return {s: {"success": r.success, "std": r.std, "episodes": r.episodes} for s, r in self.tasks.items()}

    def table(self) -> str:
        """A plain-text table: task, success (std) as the paper writes it, Wilson 95% interval, episodes."""
        width = max([len(s) for s in self.tasks] + [4])
        head = f"{'task':<{width}}  {'success (std)':>13}  {'Wilson 95%':>11}  {'episodes':>8}"
        lines = [head, "-" * len(head)]
        for s, r in self.tasks.items():
            lo, hi = r.wilson
            lines.append(f"{s:<{width}}  {format_rate(r.success, r.std):>13}  "
                         f"{f'{100 * lo:.0f}-{100 * hi:.0f}%':>11}  {r.episodes:>8}")
        lines.append("-" * len(head))
        lines.append(f"{'mean over tasks':<{width}}  {100 * self.mean_success:>12.0f}%")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able: config, per-task results, per-episode records and timing (recordings left out)."""
        return {"config": self.config, "mean_success": self.mean_success,
                "tasks": {s: r.to_dict() for s, r in self.tasks.items()},
                "episodes": [e.to_dict() for e in self.episodes],
                "wall_time_s": self.wall_time_s, "env_steps": self.env_steps, "steps_per_s": self.steps_per_s}


# --------------------------------------------------------------------------- 4. the closed loop
def _embedding_table(sentences: Sequence[str], conditioning: Conditioning,
                     embeddings: EmbeddingSource | None, dim: int | None) -> dict[str, np.ndarray]:
    """``{sentence: embedding}`` under ``conditioning`` (:func:`bcz_lib.conditioning.embedding_table`), checked against
    the ``dim`` the policy expects."""
    table = dict(zip(sentences, embedding_table(sentences, conditioning, embeddings)))
    if dim is not None:
        bad = [s for s, v in table.items() if v.shape != (dim,)]
        if bad:
            raise ValueError(f"the policy expects {dim}-d task embeddings but the {conditioning} embedding of "
                             f"{bad[0]!r} has shape {table[bad[0]].shape}: wrong conditioning for this checkpoint?")
    return table


GRIPPER_MODES: tuple[str, ...] = ("probability", "binary")


def _trajectories(policy: Any) -> tuple[Callable[[np.ndarray, np.ndarray], np.ndarray], Any]:
    """``(images (B,H,W,3), z (B,D)) -> (B, L, 7)`` predicted trajectories, and the config (if any), for any policy.

    Uses ``predict`` (one batched forward pass) when the policy has it, else calls
    ``act`` per image (a one-step trajectory, ``L = 1``).
    """
    policy = getattr(policy, "policy", policy)  # a LoadedPolicy (policy, config, extra)
    config = getattr(policy, "config", None)
    if hasattr(policy, "predict"):
        def batched(images: np.ndarray, z: np.ndarray) -> np.ndarray:
            out = np.asarray(policy.predict(images, z), np.float32)
            return out if out.ndim == 3 else out[:, None]
        return batched, config
    if hasattr(policy, "act"):
        return (lambda images, z: np.stack([np.asarray(policy.act(i, e), np.float32)[None]
                                            for i, e in zip(images, z)])), config
    raise TypeError(f"{type(policy).__name__} has neither predict(images, embeddings) nor act(image, embedding)")


def executed_action(ensemble: TemporalEnsemble, trajectory: np.ndarray, binary_gripper: bool = False) -> np.ndarray:
    """The action (float64) one frame's predicted ``trajectory`` executes through the episode's ``ensemble``.

    ``TemporalEnsemble(1)`` executes step 0 alone (the paper's rule); ``binary_gripper``
    thresholds the (averaged) closure at 0.5: the fingers close or open, never half-close on an object.
    """
    action = ensemble(trajectory)
    if binary_gripper:
        action[6] = float(action[6] > 0.5)
    return action


def _pos(state: Any, name: str | None) -> np.ndarray | None:
    if name is None or name not in state.objects:
        return None
    return np.asarray(state.objects[name].pos, float)


def _dist(a: np.ndarray | None, b: np.ndarray | None, dims: slice = slice(None)) -> float | None:
    return None if a is None or b is None else float(np.linalg.norm(a[dims] - b[dims]))


class _Running:
    """One environment slot's current episode."""

    def __init__(self, spec: EpisodeSpec, task: Task, image_size: int, max_steps: int | None, record: bool,
                 ensemble: int = 1) -> None:
        from bcz_lib.sim.env import make_env

        self.spec, self.task = spec, task
        self.ensemble = TemporalEnsemble(ensemble)  # this episode's memory of predicted trajectories
        self.env = make_env(task, distractors=spec.distractors, robot=spec.robot, seed=spec.seed,
                            image_size=image_size, max_steps=max_steps)
        self.obs, info = self.env.reset(seed=spec.seed)
        self.objects = list(info["objects"])
        self.initial = self.env.world_state()
        self.length, self.unstable, self.success = 0, False, False
        self.qpos = [self.env.data.qpos.copy()] if record else None
        self.images = [self.obs["image"]] if record else None
        obj = task.objects[0] if task.objects else None
        self._body = self.env.scene.body.get(obj) if obj is not None else None
        self.closest = self._ee_to_object()

    def _ee_to_object(self) -> float | None:
        if self._body is None:
            return None
        scene, data = self.env.scene, self.env.data
        return float(np.linalg.norm(data.site_xpos[scene.grip_site] - data.xpos[self._body]))

    def step(self, action: np.ndarray) -> bool:
        """Execute one action; True when the episode is over."""
        self.obs, _, terminated, truncated, info = self.env.step(action)
        self.length += 1
        if self._body is not None:
            self.closest = min(self.closest, self._ee_to_object())
        self.success = self.success or bool(info["success"])
        self.unstable = self.unstable or bool(info["unstable"])
        if self.qpos is not None:
            self.qpos.append(self.env.data.qpos.copy())
            self.images.append(self.obs["image"])
        return bool(terminated or truncated)

    def finish(self) -> tuple[EpisodeRecord, Recording | None]:
        state, t = self.env.world_state(), self.task
        obj = t.objects[0] if t.objects else None
        target = t.target if t.target not in (None, TABLE_SURFACE) else None
        start = _pos(self.initial, obj)
        record = EpisodeRecord(
            index=self.spec.index, task=t.sentence, episode=self.spec.episode, seed=self.spec.seed,
            robot=self.spec.robot, distractors=self.spec.distractors, objects=self.objects, success=self.success,
            length=self.length, unstable=self.unstable,
            ee_to_object=_dist(np.asarray(state.ee_pos, float), _pos(state, obj)),
            object_to_target=_dist(_pos(state, obj), _pos(state, target), slice(0, 2)),
            initial_object_to_target=_dist(start, _pos(self.initial, target), slice(0, 2)),
            object_displacement=_dist(_pos(state, obj), start),
            final_gripper=float(self.obs["gripper"][0]), closest_ee_to_object=self.closest,
            other_displacement=max((_dist(_pos(state, o), _pos(self.initial, o)) or 0.0
                                    for o in self.objects if o != obj), default=None))
        recording = None
        if self.qpos is not None:
            recording = Recording(t.sentence, self.spec.episode, self.spec.seed, self.success,
                                  np.stack(self.qpos), np.stack(self.images), self.env.model)
        self.env.close()
        return record, recording


def evaluate_policy(policy: Any, tasks: Sequence[str | Task], *, episodes: int = 10, distractors: int | str = 1,
                    seed: int = 0, conditioning: Conditioning = "language",
                    embeddings: EmbeddingSource | None = None, image_size: int | None = None, n_envs: int = 4,
                    record: int = 0, max_steps: int | Mapping[str, int] | None = None,
                    progress: bool = False, gripper: str = "probability",
                    scene_seed: int | None = None, ensemble: int = 1) -> EvalResult:
    """Run ``policy`` closed loop on each task for ``episodes`` seeded episodes (chapters 4, 7; paper §6).

    Parameters
    ----------
    policy
        A :class:`bcz_lib.policy.Policy` (or ``load_policy``'s result), or any
        object with ``predict(images (B,H,W,3) uint8, embeddings (B,D)) -> (B, L, 7)``
        or ``act(image, embedding) -> (7,)``. Every 10 Hz step executes the first
        action of the predicted trajectory (or, with ``ensemble``, a mean over several).
    tasks
        Task sentences (or :class:`~bcz_lib.tasks.Task` s); duplicates are dropped.
    episodes, distractors, seed
        N episodes per task; 1, ``"4-5"`` or an int 0-5 distractor objects; the
        seed of :func:`episode_schedule`.
    conditioning, embeddings
        ``"language"`` (default provider: the frozen sentence encoder),
        ``"onehot"`` (task ids; training tasks only) or ``"video"`` (needs
        ``embeddings``). ``embeddings`` overrides the provider: a callable
        ``sentences -> (N, D)`` or a mapping ``sentence -> (D,)``.
    image_size
        Side of the rendered camera image; default the policy's
        ``config.render_side`` (the render size of its demonstrations, recorded in the
        checkpoint; the policy resizes and centre-crops it as in training).
    n_envs
        Environments stepped in lockstep, their images batched into one forward pass.
    record
        Record the first ``record`` episodes of each task (qpos + camera frames).
    max_steps
        Override the per-skill step limit (an int, or per sentence): for quick runs.
    progress
        Show a tqdm bar over episodes (on stderr).
    gripper
        How the predicted gripper closure is executed: ``"probability"`` (the
        sigmoid output as the closure target, the default) or ``"binary"``
        (closed when it exceeds 0.5, open otherwise: the labels are the
        operator's 0/1 commands, chapter 4's "what we tried").
    scene_seed
        Every episode in this env seed's object layout (see :func:`episode_schedule`).
    ensemble
        Temporal ensembling (:class:`~bcz_lib.temporal_ensemble.TemporalEnsemble`): each
        step executes the mean of what the last ``ensemble`` predicted trajectories say
        about it; 1 (the default) is the paper's rule, step 0 alone.

    Deterministic for a seed: the same arguments give identical results; a
    different ``n_envs`` gives the same episodes and outcomes, with distances
    equal up to float rounding (batched convolutions round differently).
    The episode schedule does not depend on ``tasks``' order or on which other
    tasks are evaluated (:func:`episode_schedule`).
    """
    from bcz_lib.info import ensure_headless_gl

    ensure_headless_gl()
    resolved = [get_task(t) for t in dict.fromkeys(get_task(t).sentence for t in tasks)]
    if not resolved:
        raise ValueError("evaluate_policy needs at least one task")
    if int(n_envs) < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs!r}")
    if gripper not in GRIPPER_MODES:
        raise ValueError(f"gripper must be one of {GRIPPER_MODES}, got {gripper!r}")
    predict, config = _trajectories(policy)
    if int(ensemble) > 1 and not hasattr(getattr(policy, "policy", policy), "predict"):
        raise ValueError(f"ensemble={ensemble} needs a policy that predicts trajectories (predict); "
                         f"{type(getattr(policy, 'policy', policy)).__name__} only acts one step")
    uses_film = getattr(getattr(policy, "policy", policy), "film_generators", True) is not None
    dim = getattr(config, "embedding_dim", None) if uses_film else None
    sentences = [t.sentence for t in resolved]
    table = _embedding_table(sentences, conditioning, embeddings, dim)
    size = int(image_size or getattr(config, "render_side", None) or getattr(config, "image_size", IMAGE_SIZE))
    schedule = episode_schedule(resolved, episodes, seed, distractors, scene_seed)
    by_sentence = {t.sentence: t for t in resolved}

    def limit(task: str) -> int | None:
        return max_steps.get(task) if isinstance(max_steps, Mapping) else max_steps

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(schedule), desc="eval", unit="ep", file=sys.stderr)
    t0 = time.perf_counter()
    queue = iter(schedule)
    records: list[EpisodeRecord] = []
    recordings: list[Recording] = []
    env_steps = 0

    def start() -> _Running | None:
        spec = next(queue, None)
        if spec is None:
            return None
        return _Running(spec, by_sentence[spec.task], size, limit(spec.task), spec.episode < int(record),
                        int(ensemble))

    slots: list[_Running | None] = [start() for _ in range(int(n_envs))]
    try:
        while any(s is not None for s in slots):
            live = [i for i, s in enumerate(slots) if s is not None]
            images = np.stack([slots[i].obs["image"] for i in live])
            z = np.stack([table[slots[i].spec.task] for i in live])
            trajectories = predict(images, z)  # one forward pass for every live environment
            for i, trajectory in zip(live, trajectories):
                env_steps += 1
                if slots[i].step(executed_action(slots[i].ensemble, trajectory, gripper == "binary")):
                    rec, recording = slots[i].finish()
                    records.append(rec)
                    if recording is not None:
                        recordings.append(recording)
                    if bar is not None:
                        bar.update(1)
                    slots[i] = start()
    finally:
        for s in slots:
            if s is not None:
                s.env.close()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0

    records.sort(key=lambda r: r.index)
    recordings.sort(key=lambda r: (sentences.index(r.task), r.episode))
    results: dict[str, TaskResult] = {}
    for s in sentences:
        mine = [r for r in records if r.task == s]
        mean, std = success_rate([r.success for r in mine])
        wins = sum(r.success for r in mine)
        results[s] = TaskResult(s, wins, len(mine), mean, std, wilson_interval(wins, len(mine)),
                                float(np.mean([r.length for r in mine])))
    cfg = {"tasks": sentences, "episodes": int(episodes), "distractors": distractors, "seed": int(seed),
           "conditioning": conditioning, "image_size": size, "n_envs": int(n_envs), "gripper": gripper,
           "scene_seed": scene_seed, "ensemble": int(ensemble),
           "max_steps": dict(max_steps) if isinstance(max_steps, Mapping) else max_steps,
           "policy": config.to_dict() if hasattr(config, "to_dict") else None}
    return EvalResult(results, records, recordings, cfg, wall, env_steps)


def _evaluate_task(checkpoint: str, task: str, kwargs: dict[str, Any]) -> EvalResult:
    """One task's evaluation in a Ray worker: the checkpoint loaded there, one torch thread."""
    from bcz_lib.policy import load_policy, set_threads

    set_threads(1)
    return evaluate_policy(load_policy(checkpoint).policy, [task], **kwargs)


def evaluate_on_ray(checkpoint: str | os.PathLike, tasks: Sequence[str | Task], *, address: str | None = None,
                    workers: int | None = None, **kwargs: Any) -> EvalResult:
    """:func:`evaluate_policy` of a checkpoint file with each task a Ray task (``bcz eval --backend ray``).

    The same episodes as one process: a task's episodes do not depend on the
    other tasks evaluated (:func:`episode_schedule`), and the merged result
    numbers them as one run would. ``address``: a Ray cluster, whose nodes all
    read ``checkpoint`` at the same path; else a local instance with
    ``workers`` CPUs. ``kwargs``: :func:`evaluate_policy`'s (``progress`` is off).
    """
    from dataclasses import replace

    from bcz_lib.pool import ray_session

    sentences = list(dict.fromkeys(get_task(t).sentence for t in tasks))
    if not sentences:
        raise ValueError("evaluate_on_ray needs at least one task")
    kwargs = {**kwargs, "progress": False}
    ray = ray_session(address, workers)
    remote = ray.remote(num_cpus=1)(_evaluate_task)
    t0 = time.perf_counter()
    parts = ray.get([remote.remote(str(Path(checkpoint).resolve()), s, kwargs) for s in sentences])
    wall = time.perf_counter() - t0
    per_task = int(kwargs.get("episodes", 10))
    episodes = [replace(e, index=i * per_task + e.episode) for i, p in enumerate(parts) for e in p.episodes]
    config = {**parts[0].config, "tasks": sentences, "backend": "ray"}
    return EvalResult({s: p.tasks[s] for s, p in zip(sentences, parts)}, episodes,
                      [r for p in parts for r in p.recordings], config, wall, sum(p.env_steps for p in parts))


# --------------------------------------------------------------------------- 5. checkpoints
def git_commit() -> str:
    """The commit alone, for ``bcz bench`` until it stamps its records (:func:`bcz_lib.runs.stamp`)."""
    return runs.git_commit()[0]


def default_checkpoint() -> Path:
    """The shipped 100-task language-conditioned policy, ``data/checkpoints/policy100_language.safetensors`` (ch 7).

    Raises :class:`~bcz_lib.artifacts.MissingArtifactError` naming the commands
    that make it when it is not there.
    """
    try:
        return data_path(DEFAULT_CHECKPOINT)
    except MissingArtifactError as err:
        raise MissingArtifactError(
            f"data/{DEFAULT_CHECKPOINT} (the shipped 100-task language-conditioned policy) is missing. It is not "
            "downloaded: regenerate it with `bcz reproduce --stage train-100-language`, or train one with "
            "`bcz train` and pass "
            "`--checkpoint <run>/...safetensors`.") from err


def run_train_config(checkpoint: str | Path) -> dict[str, Any] | None:
    """The training config of the run a checkpoint came from (its folder's ``config.json``), or None.

    A policy exported into ``data/`` records its ``bcz train`` command; one evaluated straight from its run
    folder (``runs/<name>/policy.safetensors``) has only this, so ``bcz eval --out`` copies it (chapter 4).
    """
    path = Path(checkpoint).parent / "config.json"
    if not path.is_file():
        return None
    return json.loads(path.read_text()).get("train")
