"""Shared-autonomy rollouts and the collection of an HG-DAgger iteration (chapter 5; paper §4).

One episode (:func:`run_shared_autonomy`) runs through a
:class:`~bcz_lib.teleop.TeleopSession` -- autonomy engaged, the supervisor
(:mod:`bcz_lib.supervisor`) holds the clutch while intervening -- so every
step records whether it was an intervention, and the episode is written and
catalogued with kind ``hgdagger`` and its intervention count
(:mod:`bcz_lib.episodes`); :class:`AutonomyOutcome` is what it did.

An iteration's collection (:func:`collect_iteration`) runs N such episodes
per task with the latest policy -- parallel (:mod:`bcz_lib.pool`), seeded
(:func:`iteration_seed`), resumable -- into the run's aggregated dataset
(:mod:`bcz_lib.aggregate`), and :func:`iteration_summary` gives its live
metric (:mod:`bcz_lib.live_metric`), overall and per task.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bcz_lib.aggregate import DAGGER_DIR, DaggerError
from bcz_lib.conditioning import embedding_table, infer_conditioning
from bcz_lib.corrective import DART_OPERATOR
from bcz_lib.gate import DEFAULT_RULE, ORACLE_RULE, GatingRule
from bcz_lib.labels import TRAJECTORY_LENGTH
from bcz_lib.live_metric import AutonomySummary, summarize
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.supervisor import Supervisor, Takeover

if TYPE_CHECKING:
    from bcz_lib.teleop import TeleopSession


@dataclass
class AutonomyOutcome:
    """One shared-autonomy episode: its label, take-overs and cost."""

    success: bool
    interventions: int  # take-overs (runs of intervention steps), as catalogued
    intervention_steps: int
    length: int
    takeovers: list[Takeover]
    wall_s: float
    path: str | None = None
    episode_id: int | None = None

    @property
    def autonomous(self) -> bool:
        """Succeeded without any intervention (the paper's autonomous success)."""
        return self.success and self.interventions == 0

    def notes(self) -> str:
        """A catalog note listing the take-overs, e.g. ``"take-overs: stalled@4(12), dropped@40(18)"``."""
        if not self.takeovers:
            return ""
        return "take-overs: " + ", ".join(f"{t.reason}@{t.step}({t.steps})" for t in self.takeovers)


def run_shared_autonomy(session: "TeleopSession", policy: Callable[[dict], np.ndarray], supervisor: Supervisor,
                        *, seed: int | None = None, path: str | os.PathLike | None = None) -> AutonomyOutcome:
    """One shared-autonomy episode through the App. A controls (chapter 5; §4).

    Reset (B), autonomy engaged (Y), record (A); every step the supervisor
    either lets the policy's action through or holds the clutch and drives
    with the expert; at the end it labels the episode as the success detector
    says (A or X). ``session`` should be a :class:`~bcz_lib.teleop.TeleopSession`
    with ``kind="hgdagger"``; with a catalog the episode is catalogued there.
    A supervisor whose planner labels any state (the oracle, ``supervisor="oracle"``)
    records its App. C trajectory label at every step it drives (``oracle_trajectory``:
    what the policy then learns), and a masked-out row at the policy's own steps; one
    that :attr:`~bcz_lib.supervisor.Supervisor.labels_policy_steps` (``"oracle-dagger"``)
    records the label at the policy's steps as well (DAgger's labels, Ross et al. 2011).
    """
    t0 = time.perf_counter()
    session.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    supervisor.reset(session.env)
    session.engage()
    session.start_recording()
    labels = bool(getattr(supervisor.expert, "labels_any_state", False))  # the oracle: label what it drives
    everywhere = labels and supervisor.labels_policy_steps  # full DAgger: the policy's own states too
    unlabelled = (np.zeros((TRAJECTORY_LENGTH, 7), np.float32), np.zeros(TRAJECTORY_LENGTH, bool)) if labels else None
    while not session.done:
        action, intervening = supervisor.step(session.env, session.obs, policy)  # (plans; does not step the env)
        session.set_clutch(intervening)
        label = supervisor.expert.trajectory(session.env) if labels and (intervening or everywhere) else unlabelled
        if intervening:
            session.step(command=action, label=label)
        else:
            session.step(policy_action=action, label=label)  # HG-DAgger: the policy's own steps are not learned from
    session.release_clutch()
    result = session.mark_success(path) if session.detector_success else session.mark_failure(path)
    assert result is not None
    return AutonomyOutcome(bool(result.success), int(result.interventions),
                           int(np.count_nonzero(result.episode.interventions)), int(result.length),
                           list(supervisor.takeovers), time.perf_counter() - t0,
                           None if result.path is None else str(result.path), result.episode_id)


SUPERVISORS = ("expert", "oracle", "oracle-dagger")  # who plans, judges and drives a take-over (chapter 5)
ORACLE_SUPERVISORS = ("oracle", "oracle-dagger")  # those that are the oracle (one teacher, its gate, its labels)


def make_supervisor(kind: str, task: str, operator: str, seed: int, rule: GatingRule | None = None) -> Supervisor:
    """The scripted person at the clutch: ``"expert"``, the recording expert of style ``operator`` judged
    by its raw command (chapter 5's first gate, :data:`~bcz_lib.gate.DEFAULT_RULE`); ``"oracle"``, the
    oracle, judged by its App. C label and labelling what it drives (:data:`~bcz_lib.gate.ORACLE_RULE`);
    ``"oracle-dagger"``, the same oracle, that also labels every state the policy drives (full DAgger's
    labels, requested at every step; it still takes over, so that an episode does not wander far into
    states no task passes through)."""
    if kind == "expert":
        return Supervisor(task, operator, seed, DEFAULT_RULE if rule is None else rule)
    if kind in ORACLE_SUPERVISORS:  # one consistent teacher, whatever operator the schedule drew (bcz_lib.oracle.SUPERVISOR)
        from bcz_lib.oracle import SUPERVISOR, OraclePlanner

        return Supervisor(task, SUPERVISOR, seed, ORACLE_RULE if rule is None else rule, expert_factory=OraclePlanner,
                          labels_policy_steps=kind == "oracle-dagger")
    raise ValueError(f"unknown supervisor {kind!r}; the supervisors are {', '.join(SUPERVISORS)}")


class EnsembledDriver:
    """``obs -> action`` through a temporal ensemble (:mod:`bcz_lib.temporal_ensemble`): the policy
    drives in shared autonomy the way chapter 4 evaluates it. It must see every frame, also those the
    supervisor drives (:attr:`sees_every_frame`), so that its memory is of consecutive steps."""

    sees_every_frame = True

    def __init__(self, model: Any, embedding: np.ndarray, horizon: int) -> None:
        from bcz_lib.evaluate import executed_action
        from bcz_lib.temporal_ensemble import TemporalEnsemble

        self.model, self.z = model, np.asarray(embedding, np.float32)[None]
        self.ensemble, self._executed = TemporalEnsemble(int(horizon)), executed_action

    def reset(self) -> None:
        """A new episode: forget the predictions of the last one."""
        self.ensemble.reset()

    def __call__(self, obs: dict) -> np.ndarray:
        trajectory = self.model.predict(np.asarray(obs["image"])[None], self.z)[0]
        return self._executed(self.ensemble, trajectory).astype(np.float32)


def policy_function(policy: Any, embedding: np.ndarray, ensemble: int = 1) -> Callable[[dict], np.ndarray]:
    """``obs -> action`` for a :class:`~bcz_lib.policy.Policy` (or ``load_policy``'s result) and one task
    embedding: the first action of the predicted trajectory, closed loop (§5.3), or with ``ensemble`` > 1
    the mean of what the last ``ensemble`` predicted trajectories say about this step (:class:`EnsembledDriver`)."""
    model = getattr(policy, "policy", policy)
    if not 1 <= int(ensemble) <= TRAJECTORY_LENGTH:
        raise ValueError(f"ensemble is the number of predicted trajectories averaged, 1 to {TRAJECTORY_LENGTH}; "
                         f"got {ensemble}")
    if int(ensemble) > 1:
        return EnsembledDriver(model, embedding, int(ensemble))
    z = np.asarray(embedding, np.float32)
    return lambda obs: model.act(obs["image"], z)


def iteration_seed(seed: int, iteration: int) -> int:
    """The schedule seed of iteration ``iteration`` (new scenes every iteration, a pure function of both)."""
    return int(np.random.SeedSequence([int(seed), int(iteration)]).generate_state(1)[0] % (2**31 - 1))


def episode_relpath(iteration: int, index: int) -> str:
    """Where episode ``index`` of iteration ``iteration`` lives inside the dataset directory."""
    return f"{DAGGER_DIR}/iter_{iteration:02d}/{index:06d}.npz"


_POLICIES: dict[str, Any] = {}


def _cached_policy(path: str) -> Any:
    """The policy at ``path``, loaded once per process (workers run many episodes)."""
    if path not in _POLICIES:
        from bcz_lib.policy import load_policy

        _POLICIES.clear()
        _POLICIES[path] = load_policy(path)
    return _POLICIES[path]


def _dagger_one(job: tuple[Any, dict, str, str]) -> tuple[int, str, dict]:
    """Run and write one shared-autonomy episode (in a worker); never touches the catalog."""
    from bcz_lib.policy import set_threads
    from bcz_lib.pool import shared_camera
    from bcz_lib.sim.env import make_env
    from bcz_lib.teleop import TeleopSession

    spec, cfg, root, relpath = job
    set_threads(cfg["threads"])
    env = make_env(spec.task, distractors=cfg["distractors"], robot=spec.robot, seed=spec.seed,
                   image_size=cfg["image_size"], max_steps=cfg["max_steps"], camera=shared_camera())
    try:
        policy = policy_function(_cached_policy(cfg["policy"]), np.asarray(cfg["embeddings"][spec.task], np.float32),
                                 cfg.get("ensemble", 1))
        # the catalog's operator is who held the clutch: the oracle, or the scripted person of the drawn style
        operator = DART_OPERATOR if cfg.get("supervisor") in ORACLE_SUPERVISORS else spec.operator
        session = TeleopSession(env, operator=operator, kind="hgdagger", split=spec.split)
        supervisor = make_supervisor(cfg.get("supervisor", "expert"), spec.task, spec.operator, spec.seed,
                                     GatingRule(**cfg["rule"]))
        outcome = run_shared_autonomy(session, policy, supervisor, seed=spec.seed, path=Path(root) / relpath)
    except Exception as e:  # noqa: BLE001 - name the episode; the finished ones stay catalogued
        raise RuntimeError(f"shared-autonomy episode {spec.index} ({spec.task!r}, seed {spec.seed}) failed: "
                           f"{type(e).__name__}: {e}. Finished episodes are kept; rerun to resume.") from None
    finally:
        env.close()
    return spec.index, relpath, {"notes": outcome.notes(), "wall_s": outcome.wall_s, "length": outcome.length}


@dataclass
class CollectStats:
    """What one collection call did (an iteration may need several, when interrupted)."""

    total: int
    already: int
    collected: int
    wall_s: float
    steps: int

    @property
    def seconds_per_episode(self) -> float:
        return self.wall_s / self.collected if self.collected else float("nan")


def collect_iteration(dataset: str | os.PathLike, iteration: int, tasks: Sequence[str], episodes: int,
                      policy: str | os.PathLike, *, seed: int = 0, distractors: int | str = "1-5",
                      image_size: int = IMAGE_SIZE, max_steps: int | None = None, rule: GatingRule = DEFAULT_RULE,
                      workers: int = 1, embeddings: dict[str, np.ndarray] | None = None,
                      supervisor: str = "expert", ensemble: int = 1, progress: bool = True) -> CollectStats:
    """Collect (or finish collecting) iteration ``iteration``'s shared-autonomy episodes into ``dataset``.

    ``episodes`` per task, scheduled like ``bcz collect`` (:func:`bcz_lib.collect.schedule`,
    seed :func:`iteration_seed`): uniformly random task order, one of the 7
    operator styles for the supervisor, one of the 12 robots, a fresh scene
    each. Resumable like ``bcz collect``: catalogued episodes are skipped,
    complete uncatalogued files catalogued, temp files and unreadable files
    redone -- an interrupted iteration continues without duplicating episodes.
    Workers (``spawn``, :func:`bcz_lib.pool.run_jobs`) write the files; the parent alone writes the catalog.
    ``supervisor``: :func:`make_supervisor`'s kind (``rule`` is its gate). ``ensemble``: the policy
    drives through a temporal ensemble of its last so many predictions (:func:`policy_function`).
    """
    if supervisor not in SUPERVISORS:
        raise ValueError(f"unknown supervisor {supervisor!r}; the supervisors are {', '.join(SUPERVISORS)}")
    from bcz_lib.info import ensure_headless_gl

    ensure_headless_gl()
    from tqdm import tqdm

    from bcz_lib.catalog import Catalog
    from bcz_lib.collect import resume_status, schedule
    from bcz_lib.policy import load_policy
    from bcz_lib.pool import remove_debris, run_jobs

    root = Path(dataset).resolve()
    folder = root / DAGGER_DIR / f"iter_{iteration:02d}"
    folder.mkdir(parents=True, exist_ok=True)
    remove_debris(folder)
    specs = schedule(tasks, episodes, iteration_seed(seed, iteration))
    if embeddings is None:
        loaded = load_policy(policy)
        embeddings = dict(zip(tasks, embedding_table(tasks, infer_conditioning(loaded.config, loaded.extra))))
    cfg = {"distractors": distractors, "image_size": int(image_size), "max_steps": max_steps, "rule": asdict(rule),
           "policy": str(Path(policy).resolve()), "embeddings": {s: np.asarray(v).tolist() for s, v in embeddings.items()},
           "threads": 1,  # batch-1 inference gains nothing from a second thread, and oversubscription costs 10x
           "supervisor": supervisor, "ensemble": int(ensemble)}
    cat = Catalog(root)
    try:
        catalogued = cat.paths()
        pending, already = [], 0
        for s in specs:
            rel = episode_relpath(iteration, s.index)
            status = resume_status(cat, catalogued, root, rel, s.task, s.split,
                                   notes="take-overs: unknown (recovered file)")
            if status in ("already", "repaired", "recovered"):  # (a catalogued episode is never run again)
                already += 1
            else:
                pending.append((s, cfg, str(root), rel))
        bar = tqdm(total=len(specs), initial=len(specs) - len(pending), desc=f"hgdagger iter {iteration}",
                   unit="ep", disable=not progress, dynamic_ncols=True)
        splits = {episode_relpath(iteration, s.index): s.split for s in specs}
        steps = 0

        def record(_: int, rel: str, info: dict) -> None:
            nonlocal steps
            cat.add(root / rel, split=splits[rel], notes=info["notes"])  # one transaction, after the file is complete
            steps += int(info["length"])
            bar.update(1)

        t0 = time.perf_counter()
        run_jobs(pending, _dagger_one, record, workers)
        bar.close()
        return CollectStats(len(specs), already, len(pending), time.perf_counter() - t0, steps)
    finally:
        cat.close()


def iteration_summary(dataset: str | os.PathLike, iteration: int) -> tuple[AutonomySummary, dict[str, dict]]:
    """The :class:`AutonomySummary` of iteration ``iteration``'s catalogued episodes, overall and per task."""
    from bcz_lib.catalog import Catalog

    with Catalog(dataset, create=False) as cat:
        rows = cat.query("SELECT task, success, interventions, notes FROM episodes WHERE kind = 'hgdagger' AND "
                         "path LIKE ? ORDER BY id", (f"{DAGGER_DIR}/iter_{iteration:02d}/%",)).dicts()
    if not rows:
        raise DaggerError(f"no HG-DAgger episodes of iteration {iteration} in {dataset}")

    def reasons(rs: list[dict]) -> list[str]:
        out = []
        for r in rs:
            for line in str(r["notes"]).splitlines():
                if line.startswith("take-overs: ") and "unknown" not in line:
                    out += [item.split("@")[0] for item in line[len("take-overs: "):].split(", ")]
        return out

    overall = summarize([(r["success"], r["interventions"]) for r in rows], reasons(rows))
    per_task = {}
    for task in dict.fromkeys(r["task"] for r in rows):
        mine = [r for r in rows if r["task"] == task]
        per_task[task] = summarize([(r["success"], r["interventions"]) for r in mine], reasons(mine)).to_dict()
    return overall, per_task


__all__ = ["ORACLE_SUPERVISORS", "SUPERVISORS", "AutonomyOutcome", "CollectStats", "EnsembledDriver",
           "collect_iteration", "episode_relpath", "iteration_seed", "iteration_summary", "make_supervisor",
           "policy_function", "run_shared_autonomy"]
