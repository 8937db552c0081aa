"""Resumable, parallel collection of expert demonstrations, ``bcz collect`` (chapter 2; paper §4, App. B).

BC-Z began with an expert-only phase: operators demonstrated each task from
start to finish (§4), with the task drawn at random at the start of every
episode -- letting operators choose biased the data towards easy scenes (App. B,
"Robotic Teleoperation"). :func:`collect` does the same in simulation:

* **Schedule** (:func:`schedule`): from ``--seed``, a random permutation of
  ``episodes_per_task`` copies of every task (uniform, not operator-chosen),
  and per episode an operator (one of 7), a robot (one of 12) and an env seed.
  Episode ``i`` is a pure function of the arguments and ``i``; it is written to
  ``<out>/episodes/<i:06d>.npz``.
* **Workers**: ``--workers W`` processes (``spawn``, the pool of :mod:`bcz_lib.pool`) each run whole episodes
  (a scripted operator driving a :class:`~bcz_lib.teleop.TeleopSession`) and
  write the episode file atomically (:func:`bcz_lib.episodes.write_episode`);
  the parent alone writes the catalog (``<out>/catalog.sqlite``), one
  transaction per episode, after the file is complete. ``W = 1`` runs in-process.
* **Resumable**: killed at any moment (even ``SIGKILL``), the same command
  again skips catalogued episodes, catalogues complete files the parent had
  not yet recorded, deletes stray temp files and unreadable files, and
  collects the rest (and re-collects a catalogued episode whose file was
  deleted); ``bcz db check`` is then clean. The arguments that define
  the dataset are stored in ``<out>/collect.json``; a rerun with different
  ones is refused (use another ``--out``).
* **Fixed scene** (``--scene-seed S``): every episode starts from the one
  object layout of env seed ``S`` (operators, robots and the operator's noise
  still vary): App. B's check of single-task BC without scene randomisation.
* **Splits**: training tasks go to ``train`` (or ``--split val``); held-out
  tasks may be collected only as ``heldout-eval`` (evaluation scenes, human
  videos) -- never for training.
* Unknown task sentences fail before any work starts
  (:class:`~bcz_lib.tasks.UnknownTaskError` naming the closest tasks).

``--expert oracle`` records DART demonstrations (:class:`bcz_lib.corrective.DartDemonstrator`):
the oracle's label of each state plus per-episode noise (std uniform in 0 .. ``--dart-noise``)
is executed, and the oracle's trajectory label of every state is kept in the episode file
(``oracle_trajectory``), which the dataset then trains on (operator ``oracle`` in the catalog).
``--expert scripted`` (default) uses :func:`bcz_lib.experts.expert_for`;
``--expert stand-in`` uses :class:`StandInExpert`, a trivial "move above the
first object and close the gripper" operator for tests and benchmarks that
must not depend on expert quality (its episodes are mostly failures).
``--max-steps`` caps episode length (tests); ``--mislabel-rate p`` makes the
scripted operator press the wrong label button with probability ``p``, as the
paper's operators occasionally did (App. G; the file's ``detector_success``
keeps the truth, chapter 2's re-annotation exercise uses it).

The command line, and its benchmark ``bcz bench collect``, is
:mod:`bcz_lib.commands.collect`.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from bcz_lib.episodes import CorruptEpisodeError, read_metadata
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.operators import OPERATORS
from bcz_lib.pool import BACKENDS, remove_debris, run_jobs, shared_camera
from bcz_lib.sim.variation import N_ROBOTS
from bcz_lib.tasks import Task, get_task

EXPERTS: tuple[str, ...] = ("scripted", "stand-in", "oracle")
MANIFEST = "collect.json"
EPISODE_DIR = "episodes"


class CollectArgumentsError(ValueError):
    """Arguments that cannot start (or resume) a collection; raised before any work."""


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that determines one scheduled episode."""

    index: int
    task: str
    operator: str
    robot: int
    seed: int
    split: str
    mislabel: bool = False
    scene_seed: int | None = None  # the env seed of a fixed-scene collection, else ``seed``

    @property
    def world_seed(self) -> int:
        """The env seed: the object layout of this episode."""
        return self.seed if self.scene_seed is None else self.scene_seed

    @property
    def relpath(self) -> str:
        """The episode file, relative to the output directory."""
        return f"{EPISODE_DIR}/{self.index:06d}.npz"


def default_split(task: Task, split: str = "train") -> str:
    """``heldout-eval`` for a held-out task, else ``split`` (``train`` / ``val``)."""
    return "heldout-eval" if task.family == "heldout" else split


def schedule(tasks: Sequence[str | Task], episodes_per_task: int, seed: int = 0, *, split: str = "train",
             mislabel_rate: float = 0.0, scene_seed: int | None = None) -> list[EpisodeSpec]:
    """The seeded episode sequence: ``episodes_per_task`` of each task in uniformly random order (App. B).

    Operators, robots, env seeds and mislabels are drawn per episode from the
    same generator, so the whole dataset is a function of the arguments.
    ``scene_seed`` fixes every episode's env seed (one object layout); the
    operator's own randomness still comes from the episode's seed.
    """
    resolved = [get_task(t) for t in tasks]
    rng = np.random.default_rng(seed)
    order = rng.permutation(np.repeat(np.arange(len(resolved)), int(episodes_per_task)))
    n = len(order)
    operators = rng.integers(len(OPERATORS), size=n)
    robots = rng.integers(N_ROBOTS, size=n)
    seeds = rng.integers(2**31 - 1, size=n)
    mislabels = rng.random(n) < float(mislabel_rate)
    return [EpisodeSpec(i, resolved[k].sentence, OPERATORS[operators[i]].name, int(robots[i]), int(seeds[i]),
                        default_split(resolved[k], split), bool(mislabels[i]),
                        None if scene_seed is None else int(scene_seed)) for i, k in enumerate(order)]


class StandInExpert:
    """A trivial operator for tests and benchmarks: go above the first object, descend, close the gripper."""

    def __init__(self, task: Task | str, operator: Any = None, seed: int = 0) -> None:
        self.task = get_task(task)
        self.seed = seed
        self._t = 0

    def reset(self, env: Any) -> None:
        self._t = 0

    def act(self, env: Any) -> np.ndarray:
        from bcz_lib.sim.controller import MAX_DXYZ

        self._t += 1
        grip = env.data.site_xpos[env.scene.grip_site]
        objects = env.world_state().objects
        name = self.task.objects[0] if self.task.objects and self.task.objects[0] in objects else next(iter(objects))
        goal = np.asarray(objects[name].pos, float) + np.array([0.0, 0.0, 0.12 if self._t < 8 else 0.02])
        delta = goal - grip
        norm = float(np.linalg.norm(delta))
        if norm > MAX_DXYZ:
            delta *= MAX_DXYZ / norm
        return np.r_[delta, 0.0, 0.0, 0.0, 1.0 if norm < 0.02 else 0.0].astype(np.float32)


def make_expert(kind: str, task: str, operator: str, seed: int, dart_noise: float | None = None) -> Any:
    """The operator that drives one episode: a scripted expert, the stand-in, or the oracle with DART noise
    (:class:`bcz_lib.corrective.DartDemonstrator`, std up to ``dart_noise`` metres)."""
    if kind == "stand-in":
        return StandInExpert(task, operator, seed)
    if kind == "scripted":
        from bcz_lib.experts import expert_for

        return expert_for(task, operator, seed)
    if kind == "oracle":
        from bcz_lib.corrective import DART_NOISE, DART_OPERATOR, DartDemonstrator

        return DartDemonstrator(task, DART_OPERATOR, seed, DART_NOISE if dart_noise is None else dart_noise)
    raise ValueError(f"expert must be one of {EXPERTS}, got {kind!r}")


# --------------------------------------------------------------------------- worker side
def _collect_one(job: tuple[EpisodeSpec, dict, str]) -> tuple[int, str, float]:
    """Run and write one episode (in a worker); return ``(index, relpath, cpu seconds)``. Never touches the catalog."""
    from bcz_lib.sim.env import make_env
    from bcz_lib.teleop import TeleopSession, record_scripted

    spec, cfg, out = job
    cpu0 = time.process_time()
    env = make_env(spec.task, distractors=cfg["distractors"], robot=spec.robot, seed=spec.world_seed,
                   image_size=cfg["image_size"], max_steps=cfg["max_steps"], camera=shared_camera())
    try:
        expert = make_expert(cfg["expert"], spec.task, spec.operator, spec.seed, cfg.get("dart_noise"))
        operator = expert.operator if cfg["expert"] == "oracle" else spec.operator  # DART: the oracle drives
        session = TeleopSession(env, operator=operator, kind="expert", split=spec.split)
        record_scripted(session, expert, seed=spec.world_seed, path=Path(out) / spec.relpath, mislabel=spec.mislabel)
    except Exception as e:  # noqa: BLE001 - name the episode; the finished ones stay catalogued
        raise RuntimeError(f"episode {spec.index} ({spec.task!r}, operator {spec.operator}, robot {spec.robot}, "
                           f"seed {spec.seed}) failed: {type(e).__name__}: {e}. Episodes finished so far are "
                           f"kept; rerun the same command to resume.") from None
    finally:
        env.close()  # the shared camera outlives the env
    return spec.index, spec.relpath, time.process_time() - cpu0


# --------------------------------------------------------------------------- parent side
@dataclass
class CollectResult:
    """Summary of one :func:`collect` call."""

    out: str
    catalog: str
    total: int  # episodes in the schedule
    already: int  # catalogued (with their file) before this call
    recovered: int  # complete files of a killed run, catalogued now
    repaired: int  # catalogued episodes whose file was missing, collected again
    collected: int  # episodes run by this call
    steps: int  # control steps of the episodes run by this call
    workers: int
    startup_s: float  # spawning and warming the workers
    elapsed_s: float  # from workers ready to the last episode catalogued
    worker_cpu_s: float = 0.0  # CPU seconds spent running episodes (all workers)
    parent_cpu_s: float = 0.0  # CPU seconds of the parent besides that (catalog, checks)

    @property
    def episodes_per_s(self) -> float:
        return self.collected / self.elapsed_s if self.elapsed_s > 0 else 0.0

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.elapsed_s if self.elapsed_s > 0 else 0.0


def _manifest(specs_args: dict, out: Path) -> None:
    path = out / MANIFEST
    if path.exists():
        old = json.loads(path.read_text())
        if old != specs_args:
            diff = {k: (old.get(k), specs_args.get(k)) for k in sorted(set(old) | set(specs_args))
                    if old.get(k) != specs_args.get(k)}
            raise CollectArgumentsError(
                f"{str(out)!r} holds a collection made with other arguments ({diff}, as (stored, given)); "
                f"resume with the same arguments or choose another --out")
        return
    tmp = out / f".{MANIFEST}.tmp"
    tmp.write_text(json.dumps(specs_args, indent=1, sort_keys=True))
    os.replace(tmp, path)


def open_collection(out: Path, cfg: dict) -> Any:
    """The catalog of the dataset directory ``out`` for a collection made with ``cfg`` (chapters 2, 6).

    Refuses a directory collected with other arguments (its manifest), creates
    ``episodes/``, deletes the temporary files a killed writer left behind,
    and opens (or creates) the catalog.
    """
    from bcz_lib.catalog import Catalog

    _manifest(cfg, out)
    (out / EPISODE_DIR).mkdir(exist_ok=True)
    remove_debris(out / EPISODE_DIR)
    return Catalog(out)


def resume_status(cat: Any, catalogued: Mapping[str, int], out: Path, relpath: str, task: str, split: str,
                  notes: str = "") -> str:
    """What a resumed collection does with one scheduled file (chapters 2, 5 and 6).

    ``"already"``: catalogued and on disk; ``"repaired"``: catalogued but its
    file was deleted (collect it again: same seed, same episode);
    ``"recovered"``: a complete file of the right task that a killed run wrote
    but did not catalogue (added now, with ``notes``); ``"missing"``: to
    collect (a corrupt or foreign leftover is deleted first).
    """
    path = out / relpath
    if relpath in catalogued:
        return "already" if path.exists() else "repaired"
    if path.exists():
        try:
            if read_metadata(path).get("task") != task:
                raise CorruptEpisodeError(path, "it holds another task than the schedule's")
            cat.add(path, split=split, notes=notes)
            return "recovered"
        except CorruptEpisodeError:
            path.unlink()
    return "missing"


def collect(tasks: Sequence[str | Task], episodes_per_task: int, out: str | os.PathLike, *, workers: int = 1,
            distractors: int | str = "4-5", image_size: int = IMAGE_SIZE, seed: int = 0, expert: str = "scripted",
            max_steps: int | None = None, split: str = "train", mislabel_rate: float = 0.0,
            scene_seed: int | None = None, dart_noise: float | None = None, progress: bool = True,
            backend: str = "local", address: str | None = None) -> CollectResult:
    """Collect (or resume collecting) ``episodes_per_task`` demonstrations of each task into ``out``.

    ``backend="ray"``: the episodes run as Ray tasks (:func:`bcz_lib.pool.run_ray_jobs`; ``address``: a
    cluster, whose nodes all mount ``out``), the same episodes as the local pool. See the module docstring. Raises :class:`~bcz_lib.tasks.UnknownTaskError`
    or :class:`CollectArgumentsError` before any episode is run.
    """
    from tqdm import tqdm

    from bcz_lib.sim.env import parse_distractors

    resolved = [get_task(t) for t in tasks]  # unknown sentences fail here, before any work
    if not resolved:
        raise CollectArgumentsError("no tasks given (use --tasks SENTENCE ... or --all-train)")
    if episodes_per_task < 1 or workers < 1:
        raise CollectArgumentsError("--episodes-per-task and --workers must be at least 1")
    if split not in ("train", "val"):
        raise CollectArgumentsError(f"--split is 'train' or 'val' for training tasks (held-out tasks always go "
                                    f"to 'heldout-eval'), got {split!r}")
    if expert not in EXPERTS:
        raise CollectArgumentsError(f"--expert must be one of {EXPERTS}, got {expert!r}")
    if backend not in BACKENDS or (address is not None and backend != "ray"):
        raise CollectArgumentsError(f"--backend must be one of {BACKENDS} (--address goes with --backend ray), got "
                                    f"{backend!r}{'' if address is None else f' with --address {address}'}")
    if dart_noise is not None and (expert != "oracle" or dart_noise < 0):
        raise CollectArgumentsError(f"--dart-noise (a std in metres, >= 0) goes with --expert oracle only; got "
                                    f"{dart_noise} with --expert {expert}")
    lo, hi = parse_distractors(distractors)
    if scene_seed is not None and lo != hi:
        raise CollectArgumentsError(f"a fixed scene (--scene-seed) needs a fixed number of distractors "
                                    f"(e.g. --distractors 1), got {distractors!r}")
    distractors = str(lo) if lo == hi else f"{lo}-{hi}"
    for t in resolved:  # an expert that cannot be built fails now too
        try:
            make_expert(expert, t.sentence, OPERATORS[0].name, 0, dart_noise)
        except Exception as e:  # noqa: BLE001 - reported as bad arguments, before any work
            hint = ("drop it from --tasks, or collect it with --expert scripted" if expert == "oracle" else
                    "`--expert stand-in` runs without the scripted experts")
            raise CollectArgumentsError(f"no {expert} expert for {t.sentence!r} ({type(e).__name__}: {e}); "
                                        f"{hint}") from e
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("LP_NUM_THREADS", "1")

    out = Path(out).resolve()  # the catalog reads relative paths as relative to itself, not to the cwd
    out.mkdir(parents=True, exist_ok=True)
    cfg = {"tasks": [t.sentence for t in resolved], "episodes_per_task": int(episodes_per_task), "seed": int(seed),
           "distractors": distractors, "image_size": int(image_size), "expert": expert,
           "max_steps": None if max_steps is None else int(max_steps), "split": split,
           "mislabel_rate": float(mislabel_rate)}
    if scene_seed is not None:  # only then: older collections' manifests stay valid
        cfg["scene_seed"] = int(scene_seed)
    if expert == "oracle":
        from bcz_lib.corrective import DART_NOISE

        cfg["dart_noise"] = float(DART_NOISE if dart_noise is None else dart_noise)
    specs = schedule(resolved, episodes_per_task, seed, split=split, mislabel_rate=mislabel_rate,
                     scene_seed=scene_seed)
    cat = open_collection(out, cfg)
    try:
        catalogued = cat.paths()
        already = recovered = repaired = 0
        pending: list[EpisodeSpec] = []
        for s in specs:
            status = resume_status(cat, catalogued, out, s.relpath, s.task, s.split)
            already += status == "already"
            recovered += status == "recovered"
            repaired += status == "repaired"
            if status in ("repaired", "missing"):
                pending.append(s)

        bar = tqdm(total=len(specs), initial=len(specs) - len(pending), desc="collect", unit="ep",
                   disable=not progress, dynamic_ncols=True)
        jobs = [(s, cfg, str(out)) for s in pending]
        by_index = {s.index: s for s in pending}
        steps = 0

        worker_cpu = 0.0

        def record(index: int, rel: str, cpu_s: float) -> None:
            nonlocal steps, worker_cpu
            worker_cpu += cpu_s
            if rel not in catalogued:  # (a repaired file keeps its catalog row, labels and edits)
                cat.add(out / rel, split=by_index[index].split)  # one transaction, after the file is complete
            steps += int(read_metadata(out / rel)["length"])
            bar.update(1)

        n_workers, startup, elapsed, parent_cpu = run_jobs(jobs, _collect_one, record, workers, backend, address)
        parent_cpu -= worker_cpu if n_workers == 1 and backend == "local" else 0.0
        bar.close()
        return CollectResult(str(out), str(cat.path), len(specs), already, recovered, repaired, len(jobs), steps,
                             n_workers, round(startup, 3), round(elapsed, 3), round(worker_cpu, 3),
                             round(parent_cpu, 3))
    finally:
        cat.close()
