"""Training the video encoder: App. E's losses, batches and trainer (chapter 6; paper §5.1, App. E).

The encoder (:mod:`bcz_lib.video_encoder`) is trained end to end with the
policy, or on language alone:

**Losses** (App. E pseudocode, :meth:`VideoTrainer.losses`): for a batch of
tasks sampled with replacement, one human video and one robot demo each;
``BC(pi(a | s_t, z_h)) + D_cos(z_h, z_l) + D_cos(z_e, z_l)`` with ``z_h`` /
``z_e`` the human / robot video embeddings, ``z_l`` the task's sentence
embedding and ``D_cos(a, b) = 1 - a.b`` (:func:`cosine_language_loss`); no
embedding noise on ``z_h``. Variants: ``loss="language"`` drops the BC term
(the ablation of ``table:video-batch``, with ``batch_mode`` ``"task"``,
``"50-50"`` or ``"uniform"``: :func:`sample_batch`), ``loss="tecnet"``
replaces the language terms by TecNet's contrastive hinge loss between
human and robot videos (:func:`contrastive_loss`; App. "Further Video
Embedding Comparisons"), ``loss="bc"`` keeps only the end-to-end BC term
(the paper's first attempt, §5.1).

A run (:func:`train_video_encoder`, ``bcz train-video encoder``) reads the
human and robot videos of two catalogs (:func:`load_training_data`), trains
with :class:`VideoTrainer`, validates by :func:`bcz_lib.video_embeddings.video_accuracy`
and writes its encoder (and policy, for the BC losses) with their provenance.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from bcz_lib.conditioning import embedding_table
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.runs import run_commit, stamp, truncate_metrics, write_json
from bcz_lib.video_embeddings import candidate_sentences, video_accuracy
from bcz_lib.video_encoder import (VideoEncoder, VideoEncoderConfig, VideoSet, augment_videos, clips_of,
                                   save_video_encoder)

LOSSES: tuple[str, ...] = ("bcz", "language", "tecnet", "bc", "sentence-softmax")
#: ``sentence-softmax`` (beyond the paper): the temperature of its logits, cosine / temperature.
SOFTMAX_TEMPERATURE = 0.05
BATCH_MODES: tuple[str, ...] = ("task", "50-50", "uniform")


def cosine_language_loss(video_emb: torch.Tensor | np.ndarray, lang_emb: torch.Tensor | np.ndarray) -> torch.Tensor:
    """Mean cosine distance ``1 - cos(v, l)`` over a batch of rows (App. E's ``D_cos``): 0 same direction, 2 opposite.

    Both inputs are ``(B, D)`` (or one ``(D,)`` vector each); rows are
    normalised first, so the encoder's unit vectors give ``1 - v . l`` exactly.
    """
    v = torch.as_tensor(video_emb, dtype=torch.float32)
    lang = torch.as_tensor(lang_emb, dtype=torch.float32).to(v.device)
    if v.shape != lang.shape:
        raise ValueError(f"video and language embeddings must have the same shape, got {tuple(v.shape)} and "
                         f"{tuple(lang.shape)}")
    return (1.0 - F.cosine_similarity(v.reshape(-1, v.shape[-1]), lang.reshape(-1, lang.shape[-1]), dim=-1)).mean()


def sentence_softmax_loss(video_emb: torch.Tensor, sentences: torch.Tensor, task: torch.Tensor | np.ndarray,
                          temperature: float = SOFTMAX_TEMPERATURE) -> torch.Tensor:
    """Cross-entropy of each video's own sentence (``task``, an index into ``sentences`` ``(K, D)``) among them,
    logits ``cos / temperature``; the trainer passes all 100 training sentences, video accuracy's candidates.

    Not the paper's loss: an extra arm of chapter 6's probes. The cosine regression of App. E asks each video
    to land *on* its sentence, and an encoder unsure which of several close sentences it sees is best off
    between them; this asks instead that the own sentence be the *nearest*, which is what video accuracy counts.
    """
    task = torch.as_tensor(np.asarray(task), dtype=torch.long).to(video_emb.device)
    logits = F.normalize(video_emb, dim=-1) @ F.normalize(sentences.to(video_emb), dim=-1).T / temperature
    return F.cross_entropy(logits, task)


def contrastive_loss(query: torch.Tensor, support: torch.Tensor, task: torch.Tensor | np.ndarray,
                     margin: float = 0.1) -> torch.Tensor:
    """TecNet's embedding loss (James et al. 2018), symmetric: hinge on cosine similarities, no language.

    Row ``i`` of ``query`` (e.g. robot videos) should be more similar to row
    ``i`` of ``support`` (a human video of the same task) than to every
    ``support`` row of another task, by ``margin``:
    ``mean_i sum_{j: task_j != task_i} max(0, margin - q_i.s_i + q_i.s_j)``,
    averaged with the same loss with the roles swapped. Rows of the same task
    (tasks are sampled with replacement) are never negatives.
    """
    task = torch.as_tensor(np.asarray(task), dtype=torch.long).to(query.device)
    q, s = F.normalize(query, dim=-1), F.normalize(support, dim=-1)
    negative = task[:, None] != task[None, :]

    def one_way(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        sim = a @ b.T
        hinge = F.relu(margin - sim.diagonal()[:, None] + sim)
        return (hinge * negative).sum(dim=1).mean()

    return 0.5 * (one_way(q, s) + one_way(s, q))


@dataclass
class VideoTrainConfig:
    """One video-encoder training run (chapter 6; App. E). Stored as the run's ``config.json``.

    ``loss``: ``"bcz"`` (BC + language, the paper's), ``"language"`` (no BC:
    the batch ablation), ``"tecnet"`` (BC + contrastive, no language) or
    ``"bc"`` (end-to-end only); beyond the paper, ``"sentence-softmax"`` (:func:`sentence_softmax_loss` among
    the 100 training sentences, no BC).
    ``batch_mode`` (``"task"``, ``"50-50"``,
    ``"uniform"``; the last two only with ``loss="language"``).
    ``batch_tasks``: tasks per batch (two videos each; the paper: 28).
    ``policy_width`` / ``image_size``: the co-trained FiLM policy of the BC term.
    ``human_per_task``: only the first so many human training videos of each task (``None``: all).
    ``until_step``: stop at that step (a checkpoint and ``encoder_step<N>.safetensors``) and leave the
    rest of ``steps`` to a rerun, which resumes; so one long run spans several stages of at most 90
    minutes. Like ``threads`` and ``out``, it is not part of the stored config.
    """

    robot_catalog: str = "data/demos"
    human_catalog: str = "data/human"
    tasks: list[str] | None = None
    loss: str = "bcz"
    batch_mode: str = "task"
    batch_tasks: int = 8
    steps: int = 1000
    lr: float = 3e-4
    width: int = 16
    frame_size: int = 32
    max_frames: int = 64
    policy_width: int = 16
    image_size: int = IMAGE_SIZE
    margin: float = 0.1
    human_per_task: int | None = None
    seed: int = 0
    eval_every: int = 0
    checkpoint_every: int = 250
    threads: int | None = None
    out: str | None = None
    progress: bool = True
    until_step: int | None = None

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        if self.batch_mode not in BATCH_MODES:
            raise ValueError(f"batch_mode must be one of {BATCH_MODES}, got {self.batch_mode!r}")
        if self.batch_mode != "task" and self.loss != "language":
            raise ValueError("batch modes other than 'task' are the language-loss-only ablation "
                             "(table:video-batch): use loss='language' (BC needs paired human/robot videos)")
        if self.batch_tasks < 2 or self.steps < 1:
            raise ValueError("batch_tasks must be >= 2 and steps >= 1")
        if self.human_per_task is not None and self.human_per_task < 1:
            raise ValueError(f"human_per_task must be >= 1 (or None: all), got {self.human_per_task}")
        if self.until_step is not None and not 1 <= self.until_step < self.steps:
            raise ValueError(f"until_step must be between 1 and steps - 1 ({self.steps - 1}), got {self.until_step} "
                             f"(leave it out to train all {self.steps} steps)")

    @property
    def uses_bc(self) -> bool:
        return self.loss in ("bcz", "tecnet", "bc")

    def encoder_config(self) -> VideoEncoderConfig:
        return VideoEncoderConfig(width=self.width, frame_size=self.frame_size)


def _step_rng(seed: int, step: int) -> tuple[np.random.Generator, torch.Generator]:
    ss = np.random.SeedSequence([int(seed), int(step), 6])
    a, b = ss.generate_state(2, np.uint64)
    return np.random.default_rng(int(a)), torch.Generator().manual_seed(int(b >> np.uint64(1)))


def sample_batch(mode: str, human_task: np.ndarray, robot_task: np.ndarray, n_tasks: int, batch_tasks: int,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(human rows, robot rows)`` of one batch (App. E; ``table:video-batch``).

    ``human_task`` / ``robot_task``: the task slot of every human / robot
    video. ``"task"``: ``batch_tasks`` tasks with replacement, then one human
    and one robot video of each (pairs; every task equally often, 50% human).
    ``"50-50"``: ``batch_tasks`` human videos and as many robot videos, each
    uniformly over all videos of that kind. ``"uniform"``: ``2 * batch_tasks``
    videos uniformly over all of them (the returned human/robot split is
    whatever the draw gave).
    """
    if mode == "task":
        both = np.intersect1d(np.unique(human_task), np.unique(robot_task))
        if len(both) == 0:
            raise ValueError("no task has both a human video and a robot demo")
        tasks = both[rng.integers(len(both), size=batch_tasks)]
        h = np.array([rng.choice(np.flatnonzero(human_task == t)) for t in tasks], np.int64)
        r = np.array([rng.choice(np.flatnonzero(robot_task == t)) for t in tasks], np.int64)
        return h, r
    if mode == "50-50":
        return (rng.integers(len(human_task), size=batch_tasks).astype(np.int64),
                rng.integers(len(robot_task), size=batch_tasks).astype(np.int64))
    if mode == "uniform":
        pick = rng.integers(len(human_task) + len(robot_task), size=2 * batch_tasks)
        return pick[pick < len(human_task)].astype(np.int64), (pick[pick >= len(human_task)] - len(human_task)).astype(np.int64)
    raise ValueError(f"batch mode must be one of {BATCH_MODES}, got {mode!r}")


class VideoTrainer:
    """The model, the data and one optimisation step of :class:`VideoTrainConfig` (chapter 6; App. E pseudocode).

    Built from in-memory data so tests and notebooks can use it without a
    catalog: ``human`` / ``robot`` :class:`VideoSet` s, ``language`` (sentence
    -> vector mapping or an encoder), and for the BC term ``states``, a
    :class:`bcz_lib.dataset.TrainingSet` of the same robot episodes (matched by
    catalog id: ``robot.ids`` vs ``states.episode_ids``).
    """

    def __init__(self, config: VideoTrainConfig, human: VideoSet, robot: VideoSet, language: Any,
                 states: Any = None) -> None:
        from bcz_lib.policy import Policy, PolicyConfig
        from bcz_lib.tasks import is_heldout

        self.config = config
        sentences = [s for s in dict.fromkeys(human.sentences + robot.sentences)]
        heldout = [s for s in sentences if is_heldout(s)]
        if heldout:
            raise ValueError(f"held-out task(s) {heldout[:3]} among the training videos: the 28 held-out tasks "
                             f"only condition the policy at test time (split heldout-eval)")
        self.sentences = sentences
        slot = {s: i for i, s in enumerate(sentences)}
        self.human, self.robot = human, robot
        self.human_task = np.array([slot[t] for t in human.tasks], np.int64)
        self.robot_task = np.array([slot[t] for t in robot.tasks], np.int64)
        self.language = torch.as_tensor(embedding_table(sentences, "language", language))
        if config.loss == "sentence-softmax":
            every = candidate_sentences(language)  # the videos' own sentences are among them (self.language)
            self.candidates = torch.as_tensor(embedding_table(every, "language", language))
            self.candidate_of = torch.as_tensor([every.index(s) for s in sentences])
        torch.manual_seed(config.seed)
        self.encoder = VideoEncoder(config.encoder_config()).train()
        params = list(self.encoder.parameters())
        self.policy = None
        if config.uses_bc:
            if states is None:
                raise ValueError(f"loss={config.loss!r} needs the robot demos' labelled states (states=TrainingSet)")
            from bcz_lib.labels import normalize_actions

            self.states = states
            self.policy = Policy(PolicyConfig(width=config.policy_width, image_size=config.image_size,
                                              embedding_dim=self.encoder.config.embedding_dim)).train()
            params += list(self.policy.parameters())
            rows_of = {int(e): np.flatnonzero(states.episode == k) for k, e in enumerate(states.episode_ids)}
            self.state_rows = [rows_of.get(int(i), np.zeros(0, np.int64)) for i in robot.ids]
            keep = np.array([len(r) > 0 for r in self.state_rows])
            if not keep.any():
                raise ValueError("no robot video has labelled states: the robot VideoSet and the TrainingSet "
                                 "must come from the same episodes")
            self.robot_task = np.where(keep, self.robot_task, -1)  # videos without states are never drawn
            self.targets = torch.from_numpy(normalize_actions(states.trajectory))
            self.masks = torch.from_numpy(states.mask)
            self.images = torch.from_numpy(states.images)
        self.optimizer = torch.optim.Adam(params, lr=config.lr)
        self.step = 0

    def modules(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder, **({"policy": self.policy} if self.policy is not None else {})}

    def losses(self, step: int) -> dict[str, torch.Tensor]:
        """The loss parts of batch ``step`` (a pure function of the seed and ``step``)."""
        cfg = self.config
        rng, gen = _step_rng(cfg.seed, step)
        h, r = sample_batch(cfg.batch_mode, self.human_task, self.robot_task, len(self.sentences), cfg.batch_tasks,
                            rng)
        videos = [self.human.videos[i] for i in h] + [self.robot.videos[i] for i in r]
        tiles = augment_videos(clips_of(videos, self.encoder.config.frames, train=True, rng=rng),
                               self.encoder.config, train=True, generator=gen)
        z = self.encoder(tiles)  # human and robot videos in one batch (batch norm sees both)
        z_h, z_e = z[:len(h)], z[len(h):]
        task_h = torch.as_tensor(self.human_task[h])
        task_r = torch.as_tensor(self.robot_task[r])
        parts: dict[str, torch.Tensor] = {}
        if cfg.loss in ("bcz", "language"):
            if cfg.batch_mode == "task":
                parts["lang_human"] = cosine_language_loss(z_h, self.language[task_h])
                parts["lang_robot"] = cosine_language_loss(z_e, self.language[task_r])
            else:  # every video of the (unpaired) batch, averaged over the batch
                parts["lang"] = cosine_language_loss(z, self.language[torch.cat([task_h, task_r])])
        if cfg.loss == "sentence-softmax":  # among all 100 training sentences, the candidates of video accuracy
            parts["softmax_human"] = sentence_softmax_loss(z_h, self.candidates, self.candidate_of[task_h])
            parts["softmax_robot"] = sentence_softmax_loss(z_e, self.candidates, self.candidate_of[task_r])
        if cfg.loss == "tecnet":
            parts["contrastive"] = contrastive_loss(z_e, z_h, task_h, cfg.margin)
        if cfg.uses_bc:
            from bcz_lib.augment import augment_batch
            from bcz_lib.policy import bc_loss

            rows = torch.as_tensor([int(rng.choice(self.state_rows[i])) for i in r])
            raw = self.images.index_select(0, torch.as_tensor(self.states.image_index)[rows])
            images = augment_batch(raw, self.policy.config.augment_config(), train=True, generator=gen)
            parts["bc"] = bc_loss(self.policy(images, z_h), self.targets[rows], self.masks[rows])["loss"]
        parts["loss"] = sum(parts.values())
        return parts

    def train_step(self) -> dict[str, float]:
        """One Adam step on batch ``self.step``; returns the loss parts (floats)."""
        parts = self.losses(self.step)
        self.optimizer.zero_grad(set_to_none=True)
        parts["loss"].backward()
        self.optimizer.step()
        self.step += 1
        return {k: float(v.detach()) for k, v in parts.items()}

    def state_dict(self) -> dict[str, Any]:
        return {"step": self.step, "optimizer": self.optimizer.state_dict(),
                **{k: m.state_dict() for k, m in self.modules().items()}, "rng": torch.get_rng_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for k, m in self.modules().items():
            m.load_state_dict(state[k])
        self.optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["rng"])
        self.step = int(state["step"])


def term_gradients(trainer: VideoTrainer, batches: int = 4, first: int = 1_000_000) -> dict[str, float]:
    """The size of each loss term's pull on the encoder: the L2 norm of its gradient on the encoder's
    weights, averaged over ``batches`` batches (numbered from ``first``, so unseen in training). Which term
    moves the encoder most (chapter 6): the BC term's, back through the policy, or the language terms'."""
    params = [p for p in trainer.encoder.parameters() if p.requires_grad]
    buffers = {name: {k: b.clone() for k, b in m.named_buffers()} for name, m in trainer.modules().items()}
    sums: dict[str, float] = {}
    try:
        for k in range(batches):
            parts = trainer.losses(first + k)
            for name, value in parts.items():
                if name == "loss":
                    continue
                grads = torch.autograd.grad(value, params, retain_graph=True, allow_unused=True)
                norm = torch.sqrt(sum((g ** 2).sum() for g in grads if g is not None))
                sums[name] = sums.get(name, 0.0) + float(norm) / batches
    finally:  # the batch-norm statistics these forward passes moved go back: nothing is trained
        for name, m in trainer.modules().items():
            for k, b in m.named_buffers():
                b.copy_(buffers[name][k])
    return {name: round(v, 5) for name, v in sums.items()}


def load_training_data(config: VideoTrainConfig, *, progress: bool = True) -> tuple[VideoSet, VideoSet, Any]:
    """The training videos (human: split train; robot: successful expert / HG-DAgger demos, split train) and,
    for the BC term, the robot demos' labelled states."""
    from bcz_lib.dataset import TrainingSet
    from bcz_lib.tasks import is_heldout

    enc = config.encoder_config()
    tasks = config.tasks
    human = VideoSet.from_catalog(config.human_catalog, kind="human", tasks=tasks, split="train",
                                  frame_size=enc.resize_to, max_frames=config.max_frames,
                                  per_task=config.human_per_task, progress=progress)
    human = human.subset([i for i, t in enumerate(human.tasks) if not is_heldout(t)])
    robot_tasks = list(tasks) if tasks is not None else list(human.sentences)
    robot = VideoSet.from_catalog(config.robot_catalog, kind=("expert", "hgdagger"), tasks=robot_tasks,
                                  split="train", frame_size=enc.resize_to, max_frames=config.max_frames,
                                  progress=progress)
    states = None
    if config.uses_bc:
        from bcz_lib.policy import PolicyConfig

        size = PolicyConfig(width=config.policy_width, image_size=config.image_size).augment_config().resize_to
        states = TrainingSet.from_catalog(config.robot_catalog, tasks=list(robot.sentences), split="train",
                                          image_size=size, progress=progress)
    if not len(human) or not len(robot):
        raise ValueError(f"need human videos ({len(human)} in {config.human_catalog}, split train) and robot demos "
                         f"({len(robot)} in {config.robot_catalog}) of the same training tasks: make them with "
                         f"`bcz human-videos` and `bcz collect`")
    return human, robot, states


def held_out_videos(config: VideoTrainConfig) -> VideoSet | None:
    """What a run measures its video accuracy on: the human catalog's split ``val``, of ``config.tasks`` where it
    names them (a probe on ten tasks is measured on those ten), or ``None`` with no catalog there."""
    try:
        return VideoSet.from_catalog(config.human_catalog, kind="human", split="val", tasks=config.tasks,
                                     frame_size=config.encoder_config().resize_to, max_frames=config.max_frames)
    except FileNotFoundError:
        return None


@dataclass
class VideoRunResult:
    run_dir: Path
    step: int
    losses: list[float]
    accuracy: float | None
    wall_s: float
    snapshot: Path | None = None  # a run stopped at ``until_step``: its encoder so far

    @property
    def encoder_path(self) -> Path:
        return self.snapshot or self.run_dir / "encoder.safetensors"


def train_video_encoder(config: VideoTrainConfig | dict[str, Any], *, language: Any = None,
                        data: tuple[VideoSet, VideoSet, Any] | None = None,
                        val: VideoSet | None = None) -> VideoRunResult:
    """Train (or resume) a video encoder with ``config`` in ``config.out`` (chapter 6; App. E).

    Writes ``config.json``, ``metrics.jsonl`` (one row per step, and
    ``{"step", "video_accuracy"}`` rows), ``checkpoint.pt`` (every
    ``checkpoint_every`` steps; a rerun resumes from it: batch ``k`` is a pure
    function of ``(seed, k)``), and at the end ``encoder.safetensors``, the
    co-trained ``policy.safetensors`` (BC losses) and ``result.json``. With
    ``config.until_step``, it stops there instead: a checkpoint and
    ``encoder_step<N>.safetensors``, no result. ``val``:
    held-out videos of training tasks for :func:`video_accuracy` (default: the
    human catalog's split ``val``, of ``config.tasks`` where it names them).
    """
    from tqdm import tqdm

    from bcz_lib.policy import save_policy, set_threads

    config = VideoTrainConfig(**config) if isinstance(config, dict) else config
    set_threads(config.threads)
    run_dir = Path(config.out or f"runs/video-{time.strftime('%Y%m%d-%H%M%S')}")
    cfg_path = run_dir / "config.json"
    stored = {k: v for k, v in config.__dict__.items() if k not in ("progress", "threads", "out", "until_step")}
    if cfg_path.exists():
        old = json.loads(cfg_path.read_text())
        if {k: old.get(k) for k in stored} != stored:
            raise ValueError(f"{run_dir} holds a run with another config; resume with the same one or choose "
                             f"another --out")
    ckpt = run_dir / "checkpoint.pt"
    state = torch.load(ckpt, weights_only=True) if ckpt.exists() else None
    stop = config.until_step or config.steps
    snapshot = run_dir / f"encoder_step{stop}.safetensors"
    at = -1 if state is None else int(state["step"])
    if at > stop or (at == stop < config.steps and snapshot.exists()):  # a part already done: no data to load
        if not snapshot.exists():
            raise ValueError(f"{run_dir} is at step {int(state['step'])}, past --until-step {stop}, and has no "
                             f"{snapshot.name}: rerun without --until-step to finish the run")
        return VideoRunResult(run_dir, int(state["step"]), [], None, 0.0, snapshot)
    if at >= config.steps and (run_dir / "result.json").exists():  # finished: nothing to redo, no data to load
        done = json.loads((run_dir / "result.json").read_text())
        return VideoRunResult(run_dir, at, [], done.get("video_accuracy"), float(done.get("wall_s", 0.0)))
    human, robot, states = data if data is not None else load_training_data(config, progress=config.progress)
    run_dir.mkdir(parents=True, exist_ok=True)
    if not cfg_path.exists():
        write_json(cfg_path, stored)
    if language is None:
        from bcz_lib.language import SentenceEncoder

        language = SentenceEncoder()
    trainer = VideoTrainer(config, human, robot, language, states)
    wall_before = 0.0  # the run's wall time in earlier sessions (parts)
    if state is not None:
        trainer.load_state_dict(state)
        wall_before = float(state.get("wall_s", 0.0))
        truncate_metrics(run_dir, trainer.step)  # rows after the checkpoint are written again
    if val is None:
        val = held_out_videos(config)
    cands = candidate_sentences(language)
    if val is not None:
        val = val.subset([i for i, t in enumerate(val.tasks) if t in cands])

    def accuracy() -> float | None:
        if val is None or not len(val):
            return None
        return video_accuracy(trainer.encoder, val, language, cands)["accuracy"]

    losses: list[float] = []
    t0 = time.perf_counter()
    acc = None
    with open(run_dir / "metrics.jsonl", "a") as metrics:
        bar = tqdm(total=stop, initial=min(trainer.step, stop), desc="train video encoder", unit="step",
                   disable=not config.progress, dynamic_ncols=True)
        while trainer.step < stop:
            row = trainer.train_step()
            losses.append(row["loss"])
            metrics.write(json.dumps({"step": trainer.step, **row}) + "\n")
            bar.update(1)
            bar.set_postfix(loss=f"{row['loss']:.3f}")
            if config.eval_every and trainer.step % config.eval_every == 0:
                acc = accuracy()
                metrics.write(json.dumps({"step": trainer.step, "video_accuracy": acc}) + "\n")
            if (config.checkpoint_every and trainer.step % config.checkpoint_every == 0) or trainer.step == stop:
                tmp = ckpt.with_name(f"checkpoint.pt.tmp{os.getpid()}")
                torch.save({**trainer.state_dict(), "wall_s": wall_before + time.perf_counter() - t0}, tmp)
                os.replace(tmp, ckpt)
            metrics.flush()
        bar.close()
        if stop < config.steps:  # a part of a longer run: its snapshot, and the rest to a rerun
            snapshot = run_dir / f"encoder_step{trainer.step}.safetensors"
            save_video_encoder(snapshot, trainer.encoder, {"step": trainer.step, "of_steps": config.steps,
                                                           "commit": run_commit()[0]})
            return VideoRunResult(run_dir, trainer.step, losses, None, wall_before + time.perf_counter() - t0, snapshot)
        acc = accuracy()
        metrics.write(json.dumps({"step": trainer.step, "video_accuracy": acc}) + "\n")
    commit, dirty = run_commit()
    extra = {"step": trainer.step, "loss": config.loss, "batch_mode": config.batch_mode, "seed": config.seed,
             "tasks": trainer.sentences, "commit": commit, "dirty": dirty, "video_accuracy": acc,
             "encoder_gradients": term_gradients(trainer)}
    save_video_encoder(run_dir / "encoder.safetensors", trainer.encoder, extra)
    if trainer.policy is not None:
        save_policy(run_dir / "policy.safetensors", trainer.policy, extra={**extra, "conditioning": "video"})
    wall = wall_before + time.perf_counter() - t0  # every session (part) of the run
    write_json(run_dir / "result.json", stamp({**extra, "wall_s": round(wall, 2), "human_videos": len(human),
                                               "robot_videos": len(robot), "val_videos": 0 if val is None else len(val)}))
    return VideoRunResult(run_dir, trainer.step, losses, acc, wall)


__all__ = ["BATCH_MODES", "LOSSES", "VideoRunResult", "VideoTrainConfig", "VideoTrainer", "contrastive_loss",
           "cosine_language_loss", "load_training_data", "sample_batch", "sentence_softmax_loss", "term_gradients",
           "train_video_encoder"]
