"""HG-DAgger: iterations of shared-autonomy collection and retraining (chapter 5; paper §4, §6.3, App. K).

After an expert-only phase, BC-Z kept collecting data in *shared autonomy*
(§4, "Shared Autonomy Data Collection"): the current policy drives the robot
while a person watches and, holding the clutch (the "override" switch of
App. A), takes full control whenever the policy is about to fail, then lets go.
The take-overs are aggregated with the existing data and the policy retrained
-- human-gated DAgger (HG-DAgger, Kelly et al. 2019) -- for 16 iterations in the
paper. The number of take-overs per episode, the *intervention rate*, is a free,
live estimate of how good the deployed policy is (§4 "Shared Autonomy
Evaluation", fig:success-vs-autonomy), and §6.3 / App. K show that at equal data
50% expert + 50% HG-DAgger episodes beat 100% expert demonstrations.

Here the person is a scripted supervisor, and the pieces are one module each:

1. **The gating rule** (:mod:`bcz_lib.gate`): when the supervisor takes over
   and when it hands back, pure functions of what it sees at each step (and
   their offline replay, the chapter's exercises).
2. **The supervisor** (:mod:`bcz_lib.supervisor`): senses the situation from
   privileged simulator state, asks the gate, drives with a fresh expert plan
   while intervening.
3. **Shared-autonomy rollouts** (:mod:`bcz_lib.shared_autonomy`): one episode
   through the App. A controls, catalogued with kind ``hgdagger``, and the
   parallel, seeded, resumable collection of an iteration.
4. **The live metric** (:mod:`bcz_lib.live_metric`): intervention rate and
   autonomous success, and Pearson's r between them over the evaluated policies.
5. **The aggregated dataset** (:mod:`bcz_lib.aggregate`): the run's own
   catalog of the expert episodes and the HG-DAgger episodes.
6. **Iterations** (this module: :func:`run_dagger`, :func:`run_iteration`):
   per iteration, collect N episodes per task with the latest policy, aggregate
   them with the expert data, retrain, and append a row to
   ``iterations.json``. Training on an ``hgdagger`` episode uses its
   **intervention steps only** (HG-DAgger aggregates the supervisor's
   corrections, not the policy's own actions; :mod:`bcz_lib.dataset`) --
   except with ``supervisor="oracle-dagger"``, full DAgger: the oracle also
   labels every state the policy drives, and training uses them all.

The command line, ``bcz dagger``, is :mod:`bcz_lib.commands.dagger`.

Retraining: **fine-tuned from the previous policy** by default. Each iteration
trains on the *aggregated* dataset (all expert and all HG-DAgger episodes so
far, so nothing is forgotten), starting from the weights of the policy that was
just deployed. On two CPU cores a from-scratch run of the chapter 4 recipe
costs about an hour, four of them would not fit a ``bcz reproduce`` stage;
fine-tuning for a fraction of the steps gives the next policy to deploy in
minutes. ``init="scratch"`` retrains from random weights each time, and
``final_steps`` trains one policy from scratch on the final aggregate -- what
the equal-data ablation (§6.3, App. K) compares, with the same recipe as its
100%-expert arm. Fine-tuning is ``bcz train --init-from CHECKPOINT``
(``TrainConfig.init_from``: the previous policy's weights, a fresh Adam state),
so the run folder, metrics and resumability are exactly ``bcz train``'s.

Iteration ``k``'s intervention rate and autonomous success measure the policy
*deployed* in iteration ``k`` (the initial one for ``k = 1``), as in the
paper's figure, where "each point represents a policy evaluated during
HG-DAgger data collection".
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from bcz_lib.aggregate import DATASET_DIR, DaggerError, dataset_counts, prepare_dataset, resolve_tasks
from bcz_lib.conditioning import embedding_table, infer_conditioning
from bcz_lib.gate import DEFAULT_RULE, GatingRule
from bcz_lib.labels import TRAJECTORY_LENGTH
from bcz_lib.live_metric import iteration_points
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.runs import now, run_commit, stamp, write_json
from bcz_lib.shared_autonomy import ORACLE_SUPERVISORS, collect_iteration, iteration_seed, iteration_summary

MANIFEST = "dagger.json"
ITERATIONS = "iterations.json"
INITS: tuple[str, ...] = ("previous", "scratch")


def retrain(config: Any, init_from: str | os.PathLike | None = None) -> Path:
    """Train ``config`` (a :class:`~bcz_lib.train.TrainConfig` with ``out`` set) or finish it; return the policy.

    ``init_from``: start from these weights (``TrainConfig.init_from``) instead
    of random ones. A finished run is reused, an interrupted one resumed.
    """
    from bcz_lib.train import resume, train

    run_dir = Path(config.out)
    final = run_dir / "policy.safetensors"
    status = {}
    if (run_dir / "run.json").exists():
        status = json.loads((run_dir / "run.json").read_text())
    if final.exists() and status.get("status") == "finished":
        return final
    if (run_dir / "config.json").exists() and not (run_dir / "checkpoint.json").exists():
        for name in ("config.json", "metrics.jsonl", "run.json"):  # killed before its first checkpoint: start over
            (run_dir / name).unlink(missing_ok=True)
    if (run_dir / "checkpoint.json").exists():
        result = resume(run_dir, progress=config.progress)
    else:
        if init_from is not None:
            config.init_from = str(init_from)
        result = train(config)
    if result.interrupted:
        raise KeyboardInterrupt(f"training interrupted; rerun the same command to continue ({run_dir})")
    return final


def train_config(dataset: str | os.PathLike, tasks: Sequence[str], policy_config: Any, conditioning: str, steps: int,
                 seed: int, out: str | os.PathLike, *, fine_tune: bool, overrides: dict[str, Any] | None = None,
                 progress: bool = True) -> Any:
    """The :class:`~bcz_lib.train.TrainConfig` of one retraining: chapter 4's recipe on the aggregated dataset.

    Task-balanced batches, cosine schedule with a warm-up of a tenth of the
    steps (at most 500); peak rate 1e-3 from scratch, 3e-4 when fine-tuning
    (the weights are already good: a smaller step keeps them). ``overrides``
    replace any field (tests use tiny batches).
    """
    from bcz_lib.train import TrainConfig

    base = dict(catalog=str(dataset), tasks=list(tasks), kind=["expert", "hgdagger"], success=True,
                conditioning=conditioning, width=int(policy_config.width), image_size=int(policy_config.image_size),
                balanced=True, steps=int(steps), lr=3e-4 if fine_tune else 1e-3, lr_schedule="cosine",
                warmup_steps=min(500, max(int(steps) // 10, 0)), seed=int(seed), val_every=max(int(steps) // 4, 1),
                checkpoint_every=500, out=str(out), progress=progress)
    return TrainConfig(**{**base, **(overrides or {})})


@dataclass
class DaggerConfig:
    """Everything an HG-DAgger run depends on (stored as ``<out>/dagger.json``; a rerun must match it).

    ``episodes``: shared-autonomy episodes per task per iteration.
    ``expert_episodes``: expert episodes per task kept from the source
    catalog (``None``: all). ``init``: ``"previous"`` (fine-tune) or
    ``"scratch"``. ``final_steps``: if > 0, train one more policy from scratch
    on the final aggregate for that many steps (the ablation's policy).
    ``iterations`` may grow between runs (more iterations continue the run).
    ``failed_takeovers``: train on the take-overs of the shared-autonomy episodes
    that failed as well (the oracle's labels are right however the episode
    ended; by default only successful episodes are trained on, as demonstrations are).
    ``ensemble``: the deployed policy drives through a temporal ensemble of its
    last so many predicted trajectories, as chapter 4 evaluates it (1: step 0 alone).
    """

    catalog: str
    tasks: list[str]
    out: str
    policy: str
    iterations: int = 4
    episodes: int = 10
    seed: int = 0
    train_steps: int = 2000
    init: str = "previous"
    expert_episodes: int | None = None
    final_steps: int = 0
    distractors: str = "1-5"
    image_size: int = IMAGE_SIZE
    max_steps: int | None = None
    rule: dict[str, Any] = field(default_factory=lambda: asdict(DEFAULT_RULE))
    train_overrides: dict[str, Any] = field(default_factory=dict)
    supervisor: str = "expert"  # bcz_lib.shared_autonomy.SUPERVISORS: "oracle" plans, judges and labels with the oracle
    # ("oracle-dagger": and labels the policy's own states too)
    failed_takeovers: bool = False  # train on the take-overs of episodes that failed too (else successes only)
    ensemble: int = 1  # the deployed policy drives through a temporal ensemble of this many predictions (1: step 0)

    #: Fields that may differ when a run is continued (they do not change its data).
    RESUMABLE = ("iterations",)

    def defining(self) -> dict[str, Any]:
        """The fields a rerun must repeat (all but :attr:`RESUMABLE`). Fields added since, at their off value,
        are left out (``supervisor`` "expert", ``failed_takeovers`` off, ``ensemble`` 1, the rule's
        ``max_phase_steps`` 0), so that runs made before them continue."""
        off = {"supervisor": "expert", "failed_takeovers": False, "ensemble": 1}
        out = {k: v for k, v in asdict(self).items() if k not in self.RESUMABLE and not (k in off and v == off[k])}
        out["rule"] = {k: v for k, v in out["rule"].items() if not (k == "max_phase_steps" and not v)}
        return out


def _overrides(config: DaggerConfig) -> dict[str, Any]:
    """The run's training overrides, with ``failed_kinds`` when its failed episodes' take-overs are kept."""
    return {**({"failed_kinds": ["hgdagger"]} if config.failed_takeovers else {}), **config.train_overrides}


def _check_manifest(config: DaggerConfig, out: Path) -> None:
    path = out / MANIFEST
    given = json.loads(json.dumps(config.defining()))
    if path.exists():
        stored = json.loads(path.read_text())
        diff = {k: (stored.get(k), given.get(k)) for k in sorted(set(stored) | set(given)) if stored.get(k) != given.get(k)}
        if diff:
            raise DaggerError(f"{str(out)!r} holds an HG-DAgger run made with other arguments ({diff}, as (stored, "
                              f"given)); continue it with the same arguments (only --iterations may grow) or choose "
                              f"another --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    write_json(path, given, sort_keys=True)


def _iteration_dir(out: Path, k: int) -> Path:
    return out / f"iter_{k:02d}"


def run_iteration(config: DaggerConfig, k: int, deployed: str | os.PathLike, *, workers: int = 1,
                  embeddings: dict[str, np.ndarray] | None = None, progress: bool = True) -> dict[str, Any]:
    """Iteration ``k``: collect with ``deployed``, aggregate, retrain; return its ``iterations.json`` row.

    Resumable: the collection skips catalogued episodes, the training resumes
    its run folder (``<out>/iter_kk/train``). Collection wall time is summed
    over sessions in ``<out>/iter_kk/state.json``.
    """
    from bcz_lib.policy import load_policy

    out = Path(config.out)
    dataset = out / DATASET_DIR
    folder = _iteration_dir(out, k)
    folder.mkdir(parents=True, exist_ok=True)
    state_path = folder / "state.json"
    state = json.loads(state_path.read_text()) if state_path.exists() else {"collect_wall_s": 0.0, "collected": 0,
                                                                             "started_at": now()}
    loaded = load_policy(deployed)
    conditioning = infer_conditioning(loaded.config, loaded.extra)
    if embeddings is None:
        embeddings = dict(zip(config.tasks, embedding_table(config.tasks, conditioning)))
    stats = collect_iteration(dataset, k, config.tasks, config.episodes, deployed, seed=config.seed,
                              distractors=config.distractors, image_size=config.image_size,
                              max_steps=config.max_steps, rule=GatingRule(**config.rule), workers=workers,
                              embeddings=embeddings, supervisor=config.supervisor, ensemble=config.ensemble,
                              progress=progress)
    state["collect_wall_s"] = round(state["collect_wall_s"] + stats.wall_s, 3)
    state["collected"] += stats.collected
    write_json(state_path, state, sort_keys=True)
    summary, per_task = iteration_summary(dataset, k)

    fine_tune = config.init == "previous"
    tcfg = train_config(dataset, config.tasks, loaded.config, conditioning, config.train_steps, config.seed + k,
                        folder / "train", fine_tune=fine_tune, overrides=_overrides(config), progress=progress)
    t0 = time.perf_counter()
    policy = retrain(tcfg, init_from=deployed if fine_tune else None)
    run_info = json.loads((folder / "train" / "run.json").read_text())
    commit, dirty = run_commit()
    return {
        "iteration": k, "policy_deployed": str(deployed), "policy_trained": str(policy),
        "train_run": str(folder / "train"), "init": config.init, "seed": iteration_seed(config.seed, k),
        **summary.to_dict(), "per_task": per_task,
        "seconds_per_episode": round(state["collect_wall_s"] / max(state["collected"], 1), 3),  # wall / episode, all workers
        "collect_wall_s": state["collect_wall_s"], "train_wall_s": run_info.get("wall_s"),
        "wall_s": round(state["collect_wall_s"] + float(run_info.get("wall_s") or 0.0), 3),
        "train_this_session_s": round(time.perf_counter() - t0, 3),
        "dataset": dataset_counts(dataset), "train_states": run_info.get("dataset", {}).get("train_states"),
        "commit": commit, "dirty": dirty, "finished_at": now(),
    }


@dataclass
class DaggerResult:
    """What :func:`run_dagger` returns: the run folder, the rows of ``iterations.json``, the latest policy."""

    out: Path
    iterations: list[dict[str, Any]]
    policy: Path
    final: dict[str, Any] | None = None
    skipped: list[int] = field(default_factory=list)  # iterations finished by an earlier call

    def points(self) -> tuple[list[float], list[float]]:
        """(intervention rates, autonomous success) per iteration, for the correlation figure."""
        return iteration_points({"iterations": self.iterations})


def _load_doc(path: Path, config: DaggerConfig) -> dict[str, Any]:
    if path.exists():
        return json.loads(path.read_text())
    return stamp({"config": json.loads(json.dumps(asdict(config))), "seed": config.seed, "started_at": now(),
                  "iterations": []})


def run_dagger(config: DaggerConfig, *, workers: int = 1, progress: bool = True) -> DaggerResult:
    """Run (or continue) HG-DAgger: ``config.iterations`` iterations, then the optional from-scratch final policy.

    A finished iteration (a row in ``iterations.json``) is skipped; an
    interrupted one continues (:func:`run_iteration`). See the module docstring.
    """
    from bcz_lib.info import ensure_headless_gl

    ensure_headless_gl()
    from bcz_lib.policy import load_policy

    config = replace(config, tasks=resolve_tasks(config.tasks))  # normalised sentences; unknown ones fail here
    out = Path(config.out)
    if config.init not in INITS:
        raise DaggerError(f"init must be one of {INITS}, got {config.init!r}")
    if int(config.iterations) < 0 or int(config.episodes) < 1 or int(config.train_steps) < 1:
        raise DaggerError("need --iterations >= 0, --episodes >= 1 and --train-steps >= 1")
    if not 1 <= int(config.ensemble) <= TRAJECTORY_LENGTH:
        raise DaggerError(f"--ensemble is the number of predicted trajectories averaged, 1 to the policy's "
                          f"{TRAJECTORY_LENGTH} steps; got {config.ensemble}")
    if config.failed_takeovers and config.supervisor not in ORACLE_SUPERVISORS:
        raise DaggerError("--failed-takeovers keeps the take-overs of failed episodes because the oracle's labels are "
                          "right however the episode ended; the recording expert's are its own commands there: use "
                          "--supervisor oracle (or oracle-dagger), or leave --failed-takeovers out")
    if config.failed_takeovers and "failed_kinds" in config.train_overrides:
        raise DaggerError("give failed_takeovers or train_overrides['failed_kinds'], not both")
    loaded = load_policy(config.policy)  # a missing or corrupt checkpoint fails here, before any work
    _check_manifest(config, out)
    prepare_dataset(config.catalog, out / DATASET_DIR, config.tasks, expert_episodes=config.expert_episodes)
    doc_path = out / ITERATIONS
    doc = _load_doc(doc_path, config)
    doc["config"]["iterations"] = int(config.iterations)
    done = {int(r["iteration"]): r for r in doc["iterations"]}
    embeddings = dict(zip(config.tasks, embedding_table(config.tasks, infer_conditioning(loaded.config, loaded.extra))))
    deployed = Path(config.policy)
    skipped = []
    for k in range(1, int(config.iterations) + 1):
        if k in done:
            skipped.append(k)
            deployed = Path(done[k]["policy_trained"])
            continue
        row = run_iteration(config, k, deployed, workers=workers, embeddings=embeddings, progress=progress)
        doc["iterations"].append(row)
        doc["updated_at"] = now()
        write_json(doc_path, stamp(doc), sort_keys=True)
        deployed = Path(row["policy_trained"])
    final = doc.get("final")
    if config.final_steps and not final:
        final = doc["final"] = train_final(config, loaded, progress=progress)
    write_json(doc_path, stamp(doc), sort_keys=True)
    return DaggerResult(out, doc["iterations"], Path(final["policy"]) if final else deployed, final, skipped)


def train_final(config: DaggerConfig, loaded: Any, *, progress: bool = True) -> dict[str, Any]:
    """Train one policy from scratch on the final aggregate (the equal-data ablation's policy, §6.3 / App. K)."""
    out = Path(config.out)
    tcfg = train_config(out / DATASET_DIR, config.tasks, loaded.config, infer_conditioning(loaded.config, loaded.extra),
                        config.final_steps, config.seed, out / "final", fine_tune=False,
                        overrides=_overrides(config), progress=progress)
    policy = retrain(tcfg)
    run_info = json.loads((out / "final" / "run.json").read_text())
    return {"policy": str(policy), "train_run": str(out / "final"), "steps": int(config.final_steps),
            "dataset": dataset_counts(out / DATASET_DIR), "train_states": run_info.get("dataset", {}).get("train_states"),
            "wall_s": run_info.get("wall_s"), "finished_at": now()}


__all__ = ["DaggerConfig", "DaggerResult", "INITS", "ITERATIONS", "MANIFEST", "retrain", "run_dagger",
           "run_iteration", "train_config", "train_final"]
