"""Behaviour cloning of the FiLM ResNet-18 policy, resumable bit for bit: ``bcz train`` (chapter 4; paper §5.3, App. D).

The recipe of App. D: states of successful demonstrations labelled with
adaptive state differences (:mod:`bcz_lib.dataset`), random crop, downsample
and photometric augmentation on the batch, N(0, 0.1) noise on the task
embedding, the weighted Huber / log loss over the masked 10-step trajectory
(:func:`bcz_lib.policy.bc_loss`), Adam.

Read top to bottom:

1. :class:`TrainConfig` -- everything a run depends on (stored as
   ``config.json``); ``bcz train --config FILE`` and flags fill it
   (:mod:`bcz_lib.commands.train`).
2. :func:`train` -- the Python API the chapters use: build the dataset, split
   it by episode, train with a tqdm bar, validate every ``val_every`` steps,
   checkpoint every ``checkpoint_every``; returns a :class:`RunResult`.
   :func:`resume` continues an interrupted (or finished) run.
3. Checkpoints: ``checkpoints/step_NNNNNN.safetensors`` is a policy
   (:func:`bcz_lib.policy.save_policy`, loadable by
   :func:`~bcz_lib.policy.load_policy` and ``bcz eval``);
   ``step_NNNNNN.trainer.safetensors`` beside it holds the Adam state and the
   torch RNG state; ``checkpoint.json`` names the latest pair and is written
   last, so an interruption at any moment leaves a consistent checkpoint.

Why a resumed run reproduces the uninterrupted one exactly: the weights,
batch-norm statistics and Adam moments are restored bit for bit, and batch
``k`` (its states, crops, jitter and embedding noise) is a pure function of
``(seed, k)`` (:class:`bcz_lib.batches.Loader`), so there is no data-order
state to lose. Validation runs in eval mode without randomness and changes
nothing. Ctrl-C saves a checkpoint of the last finished step before stopping.

The run folder::

    config.json        the TrainConfig and the PolicyConfig
    metrics.jsonl      one JSON object per step ({"step", "loss", "xyz", ...})
                       and per validation ({"step", "val_loss", ...})
    run.json           the provenance of :func:`bcz_lib.runs.stamp` (commit,
                       dirty flag, command, written_at), dataset summary, wall
                       time (summed over sessions), status
    checkpoint.json    the latest checkpoint
    checkpoints/       step_NNNNNN.safetensors + step_NNNNNN.trainer.safetensors
    policy.safetensors the final policy
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from dataclasses import asdict, dataclass, field, fields, replace
from datetime import datetime
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from bcz_lib.conditioning import TaskVectors, check_conditioning, embedding_table
from bcz_lib.batches import Loader
from bcz_lib.dataset import COLLECT_HINT, TrainingSet
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.runs import git_commit, now, stamp, truncate_metrics, write_json

TRAINER_FORMAT = "bcz-trainer/1"
#: Fields that may change when a run is resumed (they do not change the numbers it computes, beyond the float
#: rounding of another device).
LR_SCHEDULES: tuple[str, ...] = ("constant", "cosine")
RESUMABLE_OVERRIDES: tuple[str, ...] = ("steps", "val_every", "checkpoint_every", "keep_checkpoints", "progress",
                                        "threads", "prefetch", "device")


class TrainError(RuntimeError):
    """A run that cannot start or resume; the message says what to do."""


# --------------------------------------------------------------------------- 1. the config
@dataclass
class TrainConfig:
    """One training run (chapter 4; paper §5.3, App. D). Stored as the run's ``config.json``.

    Data: ``catalog`` (a ``.sqlite`` or its directory, made by ``bcz
    collect``), ``tasks`` (sentences) or ``family`` (``"21-task"``,
    ``"79-task"``; neither = every training task in the catalog), ``kind``,
    ``success`` (``None``: failures too), ``failed_kinds`` (kinds whose failed
    episodes are kept all the same: HG-DAgger's take-overs), ``split``, ``labels`` / ``n``
    (adaptive, or the fixed-N ablation), ``episodes_per_task`` (only the
    first so many episodes of each task: the demo-count ablation), ``val_fraction`` (episodes held out
    for the validation loss, per task), ``balanced`` (task-balanced sampling), ``takeover_share`` (that
    share of every batch drawn from the HG-DAgger take-over states, chapter 5; ``None``: no such quota).

    Model and optimisation: ``conditioning`` (``"language"``: the frozen
    sentence encoder; ``"onehot"``: task ids), ``width``, ``image_size``,
    ``batch_size``, ``steps``, ``lr`` (Adam's peak rate), ``lr_schedule``
    (``"constant"``, or ``"cosine"``: linear warm-up over ``warmup_steps``,
    then a cosine decay to ``min_lr_fraction`` of ``lr`` at ``steps``; see
    :func:`learning_rate`), ``embedding_noise`` (std of the Gaussian noise on
    the embedding, App. D: 0.1), ``seed``.

    Initialisation and task vectors: ``init_from`` (a policy checkpoint whose
    weights start the run instead of random ones: HG-DAgger's fine-tuning,
    chapter 5; the architecture must match), ``task_vectors`` (a
    :class:`~bcz_lib.conditioning.TaskVectors` file: the policy trains on
    these frozen video-derived vectors, ``conditioning="video"``, chapter 6).

    Bookkeeping: ``val_every`` / ``val_samples`` (validation loss every so many
    steps, on at most so many states; 0 = never), ``checkpoint_every`` (0 =
    only at the end), ``keep_checkpoints``, ``out`` (the run folder; default
    ``runs/train-<time>``), ``threads``, ``prefetch``, ``progress``, ``device`` (``"cpu"`` or
    ``"cuda"``; under ``torchrun``, each process trains on its share of every batch:
    :mod:`bcz_lib.distributed`).
    """

    catalog: str = "data/demos"
    tasks: list[str] | None = None
    family: str | None = None
    kind: list[str] = field(default_factory=lambda: ["expert", "hgdagger"])
    success: bool | None = True
    failed_kinds: list[str] = field(default_factory=list)
    split: str = "train"
    labels: str = "adaptive"
    n: int = 1
    episodes_per_task: int | None = None
    val_fraction: float = 0.1
    balanced: bool = False
    takeover_share: float | None = None
    conditioning: str = "language"
    width: int = 32
    image_size: int = IMAGE_SIZE
    batch_size: int = 32
    steps: int = 1000
    lr: float = 1e-3
    lr_schedule: str = "constant"
    warmup_steps: int = 0
    min_lr_fraction: float = 0.05
    embedding_noise: float = 0.1
    init_from: str | None = None
    task_vectors: str | None = None
    seed: int = 0
    val_every: int = 100
    val_samples: int = 512
    checkpoint_every: int = 500
    keep_checkpoints: int = 2
    out: str | None = None
    threads: int | None = None
    prefetch: int = 2
    progress: bool = True
    device: str = "cpu"

    def __post_init__(self) -> None:
        try:
            check_conditioning(self.conditioning)
        except ValueError as err:
            raise TrainError(str(err)) from None
        if (self.conditioning == "video") != (self.task_vectors is not None):
            raise TrainError("video conditioning needs task vectors and task vectors need conditioning='video' "
                             "(`bcz train --conditioning video --task-vectors FILE`; make FILE with "
                             "`bcz train-video vectors`)")
        if self.lr_schedule not in LR_SCHEDULES:
            raise TrainError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if self.tasks is not None and self.family is not None:
            raise TrainError("give tasks or family, not both")
        if self.takeover_share is not None and not 0.0 < float(self.takeover_share) < 1.0:
            raise TrainError(f"takeover_share must be in (0, 1), got {self.takeover_share}")
        for name in ("batch_size", "steps"):
            if int(getattr(self, name)) < 1:
                raise TrainError(f"{name} must be at least 1, got {getattr(self, name)}")
        if isinstance(self.kind, str):
            self.kind = [self.kind]
        if isinstance(self.failed_kinds, str):
            self.failed_kinds = [self.failed_kinds]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise TrainError(f"unknown training config keys {unknown}; known: {sorted(known)}")
        return cls(**d)

    @classmethod
    def from_file(cls, path: str | os.PathLike, **overrides: Any) -> "TrainConfig":
        """A JSON config file (any subset of the fields), then ``overrides`` (``None`` values ignored)."""
        try:
            d = json.loads(Path(path).read_text())
        except FileNotFoundError:
            raise TrainError(f"no training config file {str(path)!r}") from None
        except json.JSONDecodeError as e:
            raise TrainError(f"training config {str(path)!r} is not valid JSON: {e}") from None
        d = d.get("train", d)  # a run's config.json holds {"train": ..., "policy": ...}
        return cls.from_dict({**d, **{k: v for k, v in overrides.items() if v is not None}})

    def policy_config(self, embedding_dim: int, render_size: int | None = None) -> Any:
        """The policy this config trains; ``render_size``: the side its demonstrations were rendered at."""
        from bcz_lib.policy import PolicyConfig

        return PolicyConfig(width=self.width, image_size=self.image_size, embedding_dim=int(embedding_dim),
                            render_size=render_size)


@dataclass
class RunResult:
    """What :func:`train` returns: the run folder, per-step losses of this session, the last validation."""

    run_dir: Path
    step: int
    steps: int
    losses: list[float]
    val_loss: float | None
    checkpoint: Path | None
    wall_s: float
    samples_per_s: float
    interrupted: bool = False
    dataset: dict[str, Any] = field(default_factory=dict)

    @property
    def policy_path(self) -> Path:
        """The final policy (or, if interrupted, the latest checkpoint)."""
        final = self.run_dir / "policy.safetensors"
        return final if final.exists() and not self.interrupted else (self.checkpoint or final)

    def metrics(self) -> list[dict[str, Any]]:
        return read_metrics(self.run_dir)


def read_metrics(run_dir: str | os.PathLike, kind: str | None = None) -> list[dict[str, Any]]:
    """The rows of ``metrics.jsonl``; ``kind="train"`` (rows with ``loss``) or ``"val"`` (rows with ``val_loss``)."""
    path = Path(run_dir) / "metrics.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []
    if kind == "train":
        return [r for r in rows if "loss" in r]
    if kind == "val":
        return [r for r in rows if "val_loss" in r]
    return rows


# --------------------------------------------------------------------------- helpers: the run folder
# --------------------------------------------------------------------------- 3. checkpoints
def save_checkpoint(run_dir: Path, step: int, model: Any, optimizer: torch.optim.Optimizer,
                    extra: dict[str, Any], keep: int = 2) -> Path:
    """Write the policy and trainer state of ``step``, then point ``checkpoint.json`` at them; return the policy file."""
    from safetensors.torch import save_file

    from bcz_lib.policy import save_policy

    ckpt_dir = run_dir / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    name = f"step_{step:06d}"
    policy_path = save_policy(ckpt_dir / f"{name}.safetensors", model, extra={**extra, "step": step})
    state = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {"rng.torch": torch.get_rng_state()}
    scalars: dict[str, dict[str, Any]] = {}
    for pid, entries in state["state"].items():
        for key, value in entries.items():
            if torch.is_tensor(value):
                tensors[f"optimizer.{pid}.{key}"] = value.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(pid), {})[key] = value
    trainer_path = ckpt_dir / f"{name}.trainer.safetensors"
    tmp = trainer_path.with_name(trainer_path.name + f".tmp{os.getpid()}")
    save_file(tensors, str(tmp), metadata={"format": TRAINER_FORMAT, "step": str(step),
                                           "param_groups": json.dumps(state["param_groups"]),
                                           "scalars": json.dumps(scalars)})
    os.replace(tmp, trainer_path)
    write_json(run_dir / "checkpoint.json", {"step": step, "policy": f"checkpoints/{name}.safetensors",
                                             "trainer": f"checkpoints/{name}.trainer.safetensors"}, indent=2, sort_keys=True)
    older = sorted(p for p in ckpt_dir.glob("step_*.safetensors") if not p.name.endswith(".trainer.safetensors"))
    for p in older[:-max(1, keep)]:  # the newest `keep` checkpoints stay
        p.unlink(missing_ok=True)
        p.with_name(p.name.replace(".safetensors", ".trainer.safetensors")).unlink(missing_ok=True)
    return policy_path


def load_checkpoint(run_dir: Path, model: Any, optimizer: torch.optim.Optimizer) -> int:
    """Restore weights, Adam state and the torch RNG from the run's latest checkpoint; return its step."""
    from safetensors import safe_open

    from bcz_lib.policy import load_policy

    pointer = run_dir / "checkpoint.json"
    if not pointer.exists():
        return 0
    info = json.loads(pointer.read_text())
    loaded = load_policy(run_dir / info["policy"])
    model.load_state_dict(loaded.policy.state_dict())
    with safe_open(str(run_dir / info["trainer"]), framework="pt", device="cpu") as f:
        meta = f.metadata() or {}
        if meta.get("format") != TRAINER_FORMAT:
            raise TrainError(f"{run_dir / info['trainer']} is not a trainer checkpoint ({meta.get('format')!r})")
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    state: dict[Any, dict[str, Any]] = {}
    for key, value in tensors.items():
        if key.startswith("optimizer."):
            _, pid, name = key.split(".", 2)
            state.setdefault(int(pid), {})[name] = value
    for pid, entries in json.loads(meta.get("scalars", "{}")).items():
        state.setdefault(int(pid), {}).update(entries)
    optimizer.load_state_dict({"state": state, "param_groups": json.loads(meta["param_groups"])})
    torch.set_rng_state(tensors["rng.torch"])
    return int(info["step"])


# --------------------------------------------------------------------------- 2. training
class _DeferredInterrupt:
    """Ctrl-C (SIGINT, also a Jupyter "interrupt kernel") during training: finish the step, then stop.

    So an update is never cut in half and the checkpoint written on the way out
    is consistent. A second Ctrl-C stops at once, without a checkpoint.
    """

    def __init__(self) -> None:
        self.requested = self.forced = False
        self._old: Any = None

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            self.forced = True
            raise KeyboardInterrupt
        self.requested = True
        print("\ninterrupt: finishing this step, then saving a checkpoint (Ctrl-C again to stop at once)",
              file=sys.stderr)

    def __enter__(self) -> "_DeferredInterrupt":
        import threading

        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def _dataset(config: TrainConfig, augment_size: int) -> tuple[TrainingSet, TrainingSet]:
    """The training and validation states of ``config`` (split by episode), frames stored at ``augment_size``."""
    tasks = config.tasks if config.tasks is not None else config.family
    data = TrainingSet.from_catalog(config.catalog, tasks=tasks, kind=tuple(config.kind), success=config.success,
                                    failed_kinds=tuple(config.failed_kinds), split=config.split,
                                    labels=config.labels, n=config.n,  # type: ignore[arg-type]
                                    per_task=config.episodes_per_task, image_size=augment_size,
                                    progress=config.progress)
    return data.split(config.val_fraction, seed=config.seed)


def initialise_from(model: Any, checkpoint: str | os.PathLike) -> None:
    """Copy a saved policy's weights (and batch-norm statistics) into ``model``; the architectures must match."""
    from bcz_lib.policy import load_policy

    if not Path(checkpoint).exists():
        raise TrainError(f"init_from checkpoint {str(checkpoint)!r} does not exist; train one with `bcz train`")
    loaded = load_policy(checkpoint)
    if replace(loaded.config, render_size=None) != replace(model.config, render_size=None):  # data, not weights
        raise TrainError(f"init_from {str(checkpoint)!r} is a {loaded.config} policy but the run builds "
                         f"{model.config}: fine-tuning needs the same width, image size and embedding")
    model.load_state_dict({k: v.float() for k, v in loaded.policy.state_dict().items()})


def learning_rate(config: TrainConfig, step: int) -> float:
    """Adam's rate for the update that produces step ``step + 1`` (a pure function of the step, so resume is exact).

    ``"constant"``: ``lr``. ``"cosine"``: ``lr * (step + 1) / warmup_steps``
    during the warm-up, then ``lr * (f + (1 - f) * (1 + cos(pi * t)) / 2)``
    with ``t`` the fraction of the post-warm-up steps done and ``f =
    min_lr_fraction``. The paper (App. D) gives Adam but no schedule; the
    book's 2-core budget buys few epochs, and decaying the rate makes the last
    of them count (chapter 4, "what we tried"). Extending ``steps`` on resume
    stretches a cosine schedule from that step on.
    """
    if config.lr_schedule == "constant":
        return float(config.lr)
    warm = max(int(config.warmup_steps), 0)
    if step < warm:
        return float(config.lr) * (step + 1) / warm
    t = min(max((step - warm) / max(config.steps - warm, 1), 0.0), 1.0)
    f = float(config.min_lr_fraction)
    return float(config.lr) * (f + (1.0 - f) * 0.5 * (1.0 + math.cos(math.pi * t)))


@torch.no_grad()
def validation_loss(model: Any, loader: Loader, limit: int | None = None) -> dict[str, float]:
    """Mean :func:`~bcz_lib.policy.bc_loss` parts over the validation states, eval mode, weighted by valid steps."""
    from bcz_lib.policy import bc_loss

    was_training = model.training
    model.eval()
    sums: dict[str, float] = {}
    total = 0.0
    dev = next(model.parameters()).device
    for b in loader.sequential(limit):
        count = float(b.mask.sum())
        for k, v in bc_loss(model(b.images.to(dev), b.embedding.to(dev)), b.targets.to(dev), b.mask.to(dev)).items():
            sums[k] = sums.get(k, 0.0) + float(v) * count
        total += count
    model.train(was_training)
    return {f"val_{k}": v / max(total, 1.0) for k, v in sums.items()}


def train(config: TrainConfig | dict[str, Any], *, encoder: Any = None,
          on_step: Callable[[int, dict[str, float]], None] | None = None) -> RunResult:
    """Train a policy with ``config`` in a new run folder (chapter 4; paper §5.3, App. D).

    ``encoder`` replaces the default :class:`~bcz_lib.language.SentenceEncoder`
    for language conditioning (anything with ``embed(sentences) -> (K, D)``).
    ``on_step(step, losses)`` is called after every step (a notebook's live
    plot; raising ``KeyboardInterrupt`` there stops the run like Ctrl-C, with a
    checkpoint). Raises :class:`~bcz_lib.dataset.DatasetError` when the catalog
    is missing or the query finds nothing (the message names ``bcz collect``).
    """
    config = TrainConfig.from_dict(config) if isinstance(config, dict) else config
    run_dir = Path(config.out or f"runs/train-{datetime.now().strftime('%Y%m%d-%H%M%S')}")
    if (run_dir / "config.json").exists():
        raise TrainError(f"{run_dir} already holds a run: continue it with `bcz train --resume {run_dir}` "
                         f"(train.resume) or choose another --out")
    return _run(config, run_dir, encoder=encoder, on_step=on_step, resuming=False)


def resume(run_dir: str | os.PathLike, *, encoder: Any = None,
           on_step: Callable[[int, dict[str, float]], None] | None = None, **overrides: Any) -> RunResult:
    """Continue the run in ``run_dir`` from its latest checkpoint (``bcz train --resume RUN_DIR``).

    ``overrides`` may change only :data:`RESUMABLE_OVERRIDES` (e.g. ``steps=``
    to train further); the losses then match an uninterrupted run with the
    same config.
    """
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").exists():
        raise TrainError(f"{run_dir} is not a training run folder (no config.json); start one with `bcz train`")
    bad = sorted(k for k, v in overrides.items() if v is not None and k not in RESUMABLE_OVERRIDES)
    if bad:
        raise TrainError(f"cannot change {bad} when resuming (only {list(RESUMABLE_OVERRIDES)}); start a new run")
    config = TrainConfig.from_file(run_dir / "config.json", **overrides)
    config.out = str(run_dir)
    return _run(config, run_dir, encoder=encoder, on_step=on_step, resuming=True)


def _run(config: TrainConfig, run_dir: Path, *, encoder: Any, on_step: Callable | None,
         resuming: bool) -> RunResult:
    from tqdm import tqdm

    from bcz_lib import distributed
    from bcz_lib.policy import Policy, bc_loss, set_threads

    set_threads(config.threads)
    ctx = distributed.context(config.device)  # one process, or one of torchrun's (bcz_lib.distributed)
    distributed.check_batch(config.batch_size, ctx)
    torch.manual_seed(config.seed)
    augment_size = config.policy_config(1).augment_config().resize_to
    train_set, val_set = _dataset(config, augment_size)
    if config.task_vectors is not None and encoder is None:
        encoder = TaskVectors.load(config.task_vectors)
    table = embedding_table(train_set.sentences, config.conditioning, encoder)
    policy_config = config.policy_config(table.shape[1], train_set.info.get("render_size"))
    augment = policy_config.augment_config()
    model = Policy(policy_config).train()
    if config.init_from is not None and not resuming:
        initialise_from(model, config.init_from)
    net = distributed.wrap(model, ctx)  # what trains; checkpoints and validation read ``model``
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)

    if ctx.lead:
        run_dir.mkdir(parents=True, exist_ok=True)
    start = load_checkpoint(run_dir, model, optimizer) if resuming else 0
    commit, _ = git_commit()
    run_info_path = run_dir / "run.json"
    previous = json.loads(run_info_path.read_text()) if resuming and run_info_path.exists() else {}
    dataset_info = {"train_states": len(train_set), "train_episodes": train_set.num_episodes,
                    "val_states": len(val_set), "val_episodes": val_set.num_episodes,
                    "tasks": list(train_set.sentences), "stored_image_size": augment_size,
                    "episode_ids_val": sorted(int(train_set.episode_ids[e]) for e in np.unique(val_set.episode))}
    if ctx.lead and resuming:
        truncate_metrics(run_dir, start)
    elif ctx.lead:
        write_json(run_dir / "config.json", {"train": config.to_dict(), "policy": policy_config.to_dict()},
                   indent=2, sort_keys=True)
    run_info = stamp({"started_at": previous.get("started_at", now()), "sessions": previous.get("sessions", 0) + 1,
                      "dataset": dataset_info, "status": "running", "step": start,
                      "wall_s": previous.get("wall_s", 0.0), "processes": ctx.world, "device": str(ctx.device)})
    if ctx.lead:
        write_json(run_info_path, run_info, indent=2, sort_keys=True)

    loader = Loader(train_set, table, config.batch_size, augment=augment, seed=config.seed, start=start,
                    balanced=config.balanced, train=True, noise_std=config.embedding_noise,
                    takeover_share=config.takeover_share, prefetch=config.prefetch)
    val_loader = (Loader(val_set, table, config.batch_size, augment=augment, seed=config.seed, train=False,
                         prefetch=0) if len(val_set) else None)
    extra = {"seed": config.seed, "conditioning": config.conditioning, "tasks": list(train_set.sentences),
             "commit": commit, **({"init_from": config.init_from} if config.init_from else {}),
             **({"task_vectors": config.task_vectors} if config.task_vectors else {})}
    losses: list[float] = []
    val_loss: float | None = None
    checkpoint: Path | None = None
    step, interrupted = start, False
    t0 = time.perf_counter()
    bar = tqdm(total=config.steps, initial=start, desc="train", unit="step",
               disable=not config.progress or not ctx.lead, dynamic_ncols=True)
    metrics = open(run_dir / "metrics.jsonl" if ctx.lead else os.devnull, "a")
    guard = _DeferredInterrupt()
    try:
        with guard:
            while step < config.steps and not guard.requested:
                try:
                    batch = distributed.shard_batch(next(loader), ctx)
                    for group in optimizer.param_groups:
                        group["lr"] = learning_rate(config, step)
                    optimizer.zero_grad(set_to_none=True)
                    parts = bc_loss(net(batch.images, batch.embedding), batch.targets, batch.mask)
                    parts["loss"].backward()
                    optimizer.step()
                    step += 1
                    row = {"step": step, **distributed.mean_over_processes({k: float(v.detach())
                                                                             for k, v in parts.items()}, ctx),
                           "time_s": round(run_info["wall_s"] + time.perf_counter() - t0, 3)}
                    losses.append(row["loss"])
                    metrics.write(json.dumps(row) + "\n")
                    bar.update(1)
                    bar.set_postfix(loss=f"{row['loss']:.4f}",
                                    **({} if val_loss is None else {"val": f"{val_loss:.4f}"}))
                    if ctx.lead and val_loader is not None and config.val_every and (
                            step % config.val_every == 0 or step == config.steps):
                        v = validation_loss(model, val_loader, config.val_samples)
                        val_loss = v["val_loss"]
                        metrics.write(json.dumps({"step": step, **v}) + "\n")
                    metrics.flush()
                    if ctx.lead and config.checkpoint_every and step % config.checkpoint_every == 0 \
                            and step < config.steps:
                        checkpoint = save_checkpoint(run_dir, step, model, optimizer, extra, config.keep_checkpoints)
                    if on_step is not None:
                        on_step(step, row)
                except KeyboardInterrupt:  # from on_step, or a second Ctrl-C (then no checkpoint: re-raised)
                    if guard.forced:
                        raise
                    guard.requested = True
                if ctx.distributed:  # every process stops after the same step
                    guard.requested = distributed.any_process(guard.requested, ctx)
        interrupted = guard.requested and step < config.steps
        metrics.flush()
        if ctx.lead and (step > start or not (run_dir / "checkpoint.json").exists() or interrupted):
            checkpoint = save_checkpoint(run_dir, step, model, optimizer, extra, config.keep_checkpoints)
        if ctx.lead and not interrupted:
            from bcz_lib.policy import save_policy

            save_policy(run_dir / "policy.safetensors", model, extra={**extra, "step": step,
                                                                       "val_loss": val_loss})
    finally:
        metrics.close()
        bar.close()
        loader.close()
        elapsed = time.perf_counter() - t0
        run_info.update(status="interrupted" if interrupted else ("finished" if step >= config.steps else "failed"),
                        step=step, wall_s=round(run_info["wall_s"] + elapsed, 3), updated_at=now())
        if ctx.lead:
            write_json(run_info_path, stamp(run_info), indent=2, sort_keys=True)
        distributed.close(ctx)
    if interrupted:
        print(f"interrupted at step {step}; checkpoint saved. Continue with: bcz train --resume {run_dir}",
              file=sys.stderr)
    done = step - start
    return RunResult(run_dir=run_dir, step=step, steps=config.steps, losses=losses, val_loss=val_loss,
                     checkpoint=checkpoint, wall_s=run_info["wall_s"],
                     samples_per_s=done * config.batch_size / elapsed if elapsed > 0 else 0.0,
                     interrupted=interrupted, dataset=dataset_info)


__all__ = ["COLLECT_HINT", "LR_SCHEDULES", "RunResult", "TrainConfig", "TrainError", "initialise_from", "learning_rate", "load_checkpoint",
           "read_metrics", "resume", "save_checkpoint", "train", "validation_loss"]
