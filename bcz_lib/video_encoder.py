"""The video task encoder: a human video in, a task embedding out (chapter 6; paper §5.1, App. E, App. F).

BC-Z can be conditioned on a video of a person doing the task instead of a
sentence (§5.1). The video encoder ``q(z | w_h)`` of App. E, read top to bottom:

1. **Frames.** :func:`subsample_indices` picks 20 frames, keeping the first
   and the last: at random during training, at a uniform frame rate at test
   time (short videos repeat frames).
2. **Tiling.** :func:`tile_frames` lays them out 4 x 5 in one image (row by
   row, first frame top left), "so the 2D convolutions in the ResNet perform
   several layers of temporal convolution" (App. E).
3. **Augmentation** (:func:`augment_videos`), training only, drawn *once per
   video* and applied to all its frames: the policy's random crop and
   downsample (:mod:`bcz_lib.augment`, the same crop offset for every frame),
   random reflections along the x and y axes, and the photometric jitter (one
   draw per tiled image). Test time: the centre crop, nothing random.
4. **Network** (:class:`VideoEncoder`): a ResNet-18 built from the policy's
   pre-activation blocks (:class:`bcz_lib.policy.FiLMBlock` without FiLM), batch
   norm, ReLU, mean pool, FC 32 + ReLU, a linear layer to the language
   dimension (384), L2-normalised. The 32-unit layer "restricts the
   expressivity of the embedding".
5. **Losses** (App. E pseudocode, :func:`encoder_losses`): for a batch of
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
6. **Task vectors** (BC-Z's second stage, App. D/E pseudocode):
   :func:`compute_task_vectors` averages the embeddings of 10 videos per task
   and L2-normalises them; a policy is then trained on these frozen vectors
   (plus the usual N(0, 0.1) noise, :mod:`bcz_lib.train`), see
   :func:`train_video_policy`. They are a :class:`bcz_lib.conditioning.TaskVectors`
   (which owns their file format): both a mapping sentence -> vector
   (``embeddings=`` of :func:`bcz_lib.evaluate.evaluate_policy`) and an
   ``encoder=`` for :func:`bcz_lib.train.train`.
7. **Metrics**: :func:`video_accuracy` (a held-out video of a training task is
   right when its embedding is closest to its own task's sentence among the
   100 training tasks; ``table:video-batch``) and :func:`similarity_matrix`
   (App. F's task-by-task cosine similarity of mean video embeddings, ordered
   by :func:`appendix_f_order`); :func:`nearest_agreement` says whether a
   task's nearest neighbour shares its skill or only its family.

Sizes. The paper tiles full-size frames into a full-width ResNet-18 on 18 GPUs.
The book's default (:class:`VideoEncoderConfig`) tiles 32 px frames (a 128 x
160 image) into a width-16 ResNet-18: one video costs about as much as two
64 px policy images at half width, so encoder training fits the 2-core machine.

CLI: ``bcz train-video encoder|vectors|accuracy`` (:mod:`bcz_lib.commands.train_video`); the policy on the
vectors is ``bcz train --conditioning video --task-vectors FILE``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from bcz_lib.augment import AugmentConfig, crop, photometric, resize, resize_frames, to_float_chw
from bcz_lib.conditioning import TaskVectors, embedding_table
from bcz_lib.language import EMBEDDING_DIM
from bcz_lib.policy import BLOCKS_PER_STAGE, FiLMBlock
from bcz_lib.runs import git_commit, stamp, write_json

FRAMES = 20
ROWS, COLS = 4, 5
ENCODER_FORMAT = "bcz-video-encoder/1"
LOSSES: tuple[str, ...] = ("bcz", "language", "tecnet", "bc")
BATCH_MODES: tuple[str, ...] = ("task", "50-50", "uniform")


# --------------------------------------------------------------------------- 1-2. frames and tiles
def subsample_indices(n: int, k: int = FRAMES, train: bool = False,
                      rng: np.random.Generator | None = None) -> np.ndarray:
    """``k`` sorted frame indices of an ``n``-frame video, always including the first (0) and last (n - 1).

    ``train=True``: the ``k - 2`` inner frames at random (``rng``), without
    replacement when the video has enough of them, else with replacement.
    ``train=False``: a uniform frame rate, ``round(linspace(0, n - 1, k))``.
    A video shorter than ``k`` frames repeats some.
    """
    n, k = int(n), int(k)
    if n < 1:
        raise ValueError(f"a video needs at least one frame, got n={n}")
    if k < 2:
        raise ValueError(f"k must be >= 2 (the first and the last frame are kept), got {k}")
    if not train:
        return np.linspace(0, n - 1, k).round().astype(np.int64)
    rng = np.random.default_rng() if rng is None else rng
    inner, m = np.arange(1, n - 1), k - 2
    if len(inner) >= m:
        pick = rng.choice(inner, size=m, replace=False)
    elif len(inner) > 0:
        pick = rng.choice(inner, size=m, replace=True)
    else:
        pick = rng.integers(0, n, size=m)
    return np.sort(np.r_[0, pick, n - 1]).astype(np.int64)


def tile_frames(frames: np.ndarray | torch.Tensor, rows: int = ROWS, cols: int = COLS) -> np.ndarray | torch.Tensor:
    """``rows * cols`` frames ``(K, H, W, C)`` -> one image ``(rows * H, cols * W, C)``, row by row.

    Frame ``i`` lands at grid row ``i // cols``, column ``i % cols``: the first
    frame top left, the last bottom right. Works on NumPy arrays and tensors.
    """
    k, h, w, c = frames.shape
    if k != rows * cols:
        raise ValueError(f"tiling {rows} x {cols} needs {rows * cols} frames, got {k}")
    grid = frames.reshape(rows, cols, h, w, c)
    grid = grid.transpose(0, 2, 1, 3, 4) if isinstance(grid, np.ndarray) else grid.permute(0, 2, 1, 3, 4)
    return grid.reshape(rows * h, cols * w, c)


def tile_batch(x: torch.Tensor, rows: int = ROWS, cols: int = COLS) -> torch.Tensor:
    """Channels-first clips ``(B, K, C, H, W)`` -> tiles ``(B, C, rows * H, cols * W)`` (the layout of :func:`tile_frames`)."""
    b, k, c, h, w = x.shape
    if k != rows * cols:
        raise ValueError(f"tiling {rows} x {cols} needs {rows * cols} frames, got {k}")
    return x.reshape(b, rows, cols, c, h, w).permute(0, 3, 1, 4, 2, 5).reshape(b, c, rows * h, cols * w)


# --------------------------------------------------------------------------- 3. augmentation
@dataclass(frozen=True)
class VideoEncoderConfig:
    """Everything that shapes a :class:`VideoEncoder` and its input (chapter 6; App. E).

    ``width``: channels of the first ResNet stage (64 = the paper's ResNet-18).
    ``frame_size``: side of each tiled frame. ``frames``, ``rows``, ``cols``:
    20 frames in a 4 x 5 grid. ``hidden``: the 32-unit bottleneck.
    ``embedding_dim``: the language dimension (384). ``crop_fraction`` and the
    photometric ranges: the policy's augmentation (:class:`~bcz_lib.augment.AugmentConfig`);
    ``flip_x`` / ``flip_y``: random reflections (left-right / up-down).
    """

    width: int = 16
    frame_size: int = 32
    frames: int = FRAMES
    rows: int = ROWS
    cols: int = COLS
    hidden: int = 32
    embedding_dim: int = EMBEDDING_DIM
    crop_fraction: float = 0.9
    brightness: float = 0.1
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.03
    flip_x: bool = True
    flip_y: bool = True

    def __post_init__(self) -> None:
        if self.frames != self.rows * self.cols:
            raise ValueError(f"frames ({self.frames}) must equal rows x cols ({self.rows} x {self.cols})")
        if self.frame_size < 8 or self.width < 1 or self.hidden < 1 or self.embedding_dim < 1:
            raise ValueError("frame_size >= 8, width, hidden and embedding_dim >= 1")

    def augment_config(self) -> AugmentConfig:
        return AugmentConfig(out_size=self.frame_size, crop_fraction=self.crop_fraction, brightness=self.brightness,
                             contrast=self.contrast, saturation=self.saturation, hue=self.hue)

    @property
    def resize_to(self) -> int:
        """Side frames are downsampled to before the crop (store videos at this size)."""
        return self.augment_config().resize_to

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "VideoEncoderConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown VideoEncoderConfig fields {sorted(unknown)}")
        return cls(**d)


def augment_videos(clips: np.ndarray | torch.Tensor, config: VideoEncoderConfig = VideoEncoderConfig(), *,
                   train: bool = True, generator: torch.Generator | None = None) -> torch.Tensor:
    """Clips of ``config.frames`` frames -> augmented tiles ``(B, 3, rows * s, cols * s)`` in [0, 1].

    ``clips``: uint8 ``(B, K, H, W, 3)``. Each clip is downsampled to
    ``config.resize_to``, cropped to ``frame_size`` (one random offset per clip
    in training, the centre at test time), reflected (training: left-right and
    up-down, each with probability 1/2 per clip), tiled, and jittered
    photometrically (training: one draw per tile, so per video).
    """
    x = torch.as_tensor(np.asarray(clips)) if not isinstance(clips, torch.Tensor) else clips
    if x.ndim != 5 or x.shape[1] != config.frames or x.shape[-1] != 3:
        raise ValueError(f"clips must have shape (B, {config.frames}, H, W, 3), got {tuple(x.shape)}")
    b, k, h, w, _ = x.shape
    frames = resize(to_float_chw(x.reshape(b * k, h, w, 3)), config.resize_to)
    s, slack = config.frame_size, config.resize_to - config.frame_size
    if train:
        top = torch.randint(0, slack + 1, (b,), generator=generator).repeat_interleave(k)
        left = torch.randint(0, slack + 1, (b,), generator=generator).repeat_interleave(k)
    else:
        top = left = torch.full((b * k,), slack // 2, dtype=torch.long)
    frames = crop(frames, s, top, left).reshape(b, k, 3, s, s)
    if train:
        for axis, on in ((4, config.flip_x), (3, config.flip_y)):
            if on:
                flip = torch.rand(b, generator=generator) < 0.5
                if bool(flip.any()):
                    frames[flip] = frames[flip].flip(axis)
    tiles = tile_batch(frames, config.rows, config.cols)
    return photometric(tiles, config.augment_config(), generator) if train else tiles


# --------------------------------------------------------------------------- 4. the network
class VideoEncoder(nn.Module):
    """ResNet-18 on the tiled video, mean pool, FC 32 + ReLU, linear to 384, L2-normalised (App. E)."""

    def __init__(self, config: VideoEncoderConfig = VideoEncoderConfig()) -> None:
        super().__init__()
        self.config = config
        w = config.width
        self.stem = nn.Conv2d(3, w, 7, 2, 3, bias=False)
        self.pool = nn.MaxPool2d(3, 2, 1)
        stages, in_c = [], w
        for i, n_blocks in enumerate(BLOCKS_PER_STAGE):
            c = w * 2**i
            stages.append(nn.Sequential(*(FiLMBlock(in_c if j == 0 else c, c, (1 if i == 0 else 2) if j == 0 else 1)
                                          for j in range(n_blocks))))
            in_c = c
        self.stages = nn.Sequential(*stages)
        self.final_bn = nn.BatchNorm2d(in_c)
        self.bottleneck = nn.Linear(in_c, config.hidden)
        self.out = nn.Linear(config.hidden, config.embedding_dim)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, tiles: torch.Tensor) -> torch.Tensor:
        """Float tiles ``(B, 3, H, W)`` in [0, 1] (:func:`augment_videos`) -> unit embeddings ``(B, D)``."""
        x = self.stages(self.pool(self.stem(tiles.to(self.stem.weight) * 2 - 1)))
        x = F.relu(self.final_bn(x)).mean(dim=(2, 3))
        return F.normalize(self.out(F.relu(self.bottleneck(x))), dim=-1)

    def encode(self, clips: np.ndarray | torch.Tensor, *, train: bool = False,
               generator: torch.Generator | None = None) -> torch.Tensor:
        """uint8 clips ``(B, K, H, W, 3)`` -> embeddings (augmented when ``train``)."""
        return self(augment_videos(clips, self.config, train=train, generator=generator))


def clips_of(videos: Sequence[np.ndarray], k: int = FRAMES, *, train: bool = False,
             rng: np.random.Generator | None = None) -> np.ndarray:
    """Sub-sample each video ``(T_i, H, W, 3)`` to ``k`` frames and stack: ``(N, k, H, W, 3)`` uint8."""
    return np.stack([np.asarray(v)[subsample_indices(len(v), k, train, rng)] for v in videos])


@torch.no_grad()
def embed_videos(encoder: VideoEncoder, videos: Sequence[np.ndarray], batch_size: int = 16) -> np.ndarray:
    """Test-time embeddings ``(N, D)`` float32 of whole videos (uniform sub-sampling, no augmentation, eval mode)."""
    was = encoder.training
    encoder.eval()
    try:
        out = [encoder.encode(clips_of(videos[i:i + batch_size], encoder.config.frames)).numpy()
               for i in range(0, len(videos), batch_size)]
    finally:
        encoder.train(was)
    return np.concatenate(out).astype(np.float32) if out else np.zeros((0, encoder.config.embedding_dim), np.float32)


def save_video_encoder(path: str | os.PathLike, encoder: VideoEncoder, extra: dict[str, Any] | None = None) -> Path:
    """Weights + config (+ JSON-able ``extra``) in one ``.safetensors`` file, written atomically."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in encoder.state_dict().items()}
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    save_file(tensors, str(tmp), metadata={"format": ENCODER_FORMAT, "config": json.dumps(encoder.config.to_dict()),
                                           "extra": json.dumps(extra or {})})
    os.replace(tmp, path)
    return path


def load_video_encoder(path: str | os.PathLike) -> tuple[VideoEncoder, dict[str, Any]]:
    """``(encoder in eval mode, extra)`` from :func:`save_video_encoder`'s file."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no video encoder at {path}; train one with `bcz train-video encoder`")
    with safe_open(str(path), framework="pt", device="cpu") as f:
        meta = f.metadata() or {}
        state = {k: f.get_tensor(k) for k in f.keys()}
    if meta.get("format") != ENCODER_FORMAT:
        raise ValueError(f"{path} is not a video encoder (format {meta.get('format')!r})")
    encoder = VideoEncoder(VideoEncoderConfig.from_dict(json.loads(meta["config"])))
    encoder.load_state_dict(state, strict=True)
    return encoder.eval(), json.loads(meta.get("extra", "{}"))


# --------------------------------------------------------------------------- 5. losses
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


# --------------------------------------------------------------------------- data: videos in memory
@dataclass
class VideoSet:
    """Videos in memory, at the encoder's stored size (chapter 6).

    ``videos[i]``: uint8 ``(T_i, S, S, 3)`` (at most ``max_frames`` frames,
    uniformly sub-sampled, first and last kept); ``tasks[i]`` its sentence;
    ``kinds[i]`` ``"human"`` / ``"expert"`` / ``"hgdagger"``; ``ids[i]`` its
    catalog id; ``splits[i]``; ``rollouts[i]`` (views of one human recording share it).
    """

    videos: list[np.ndarray]
    tasks: list[str]
    kinds: list[str]
    ids: list[int]
    splits: list[str] = field(default_factory=list)
    rollouts: list[int | None] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.videos)

    @property
    def sentences(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(self.tasks))

    def of_task(self, sentence: str) -> list[int]:
        return [i for i, t in enumerate(self.tasks) if t == sentence]

    def subset(self, rows: Sequence[int]) -> "VideoSet":
        rows = list(rows)
        pick = lambda xs: [xs[i] for i in rows] if xs else []  # noqa: E731
        return VideoSet(pick(self.videos), pick(self.tasks), pick(self.kinds), pick(self.ids), pick(self.splits),
                        pick(self.rollouts))

    @classmethod
    def from_catalog(cls, catalog: Any, *, kind: str | Sequence[str] = ("human",), tasks: Sequence[str] | None = None,
                     split: str | Sequence[str] | None = None, success: bool | None = True, frame_size: int = 36,
                     max_frames: int | None = 64, progress: bool = False) -> "VideoSet":
        """Read the episodes a catalog query selects as videos (frames resized to ``frame_size``)."""
        from tqdm import tqdm

        from bcz_lib.catalog import Catalog
        from bcz_lib.episodes import read_episode
        from bcz_lib.tasks import get_task

        kinds = [kind] if isinstance(kind, str) else list(kind)
        where, params = [f"kind IN ({', '.join('?' * len(kinds))})"], list(kinds)
        if success is not None:
            where.append("success = ?")
            params.append(int(bool(success)))
        if split is not None:
            splits = [split] if isinstance(split, str) else list(split)
            where.append(f"split IN ({', '.join('?' * len(splits))})")
            params += splits
        if tasks is not None:
            sentences = [get_task(t).sentence for t in tasks]
            where.append(f"task IN ({', '.join('?' * len(sentences))})")
            params += sentences
        cat = catalog if isinstance(catalog, Catalog) else Catalog(catalog, create=False)
        try:
            rows = cat.query("SELECT id, task, kind, split, path FROM episodes WHERE " + " AND ".join(where)
                             + " ORDER BY id", params).dicts()
            out = cls([], [], [], [], [], [])
            for r in tqdm(rows, desc="load videos", unit="video", disable=not progress):
                ep = read_episode(cat.abspath(r["path"]))
                frames = ep.images
                if max_frames is not None and len(frames) > max_frames:
                    frames = frames[subsample_indices(len(frames), max_frames)]
                out.videos.append(resize_frames(np.ascontiguousarray(frames), int(frame_size)))
                out.tasks.append(r["task"])
                out.kinds.append(r["kind"])
                out.ids.append(int(r["id"]))
                out.splits.append(r["split"])
                out.rollouts.append(ep.metadata.get("rollout"))
        finally:
            if cat is not catalog:
                cat.close()
        return out


# --------------------------------------------------------------------------- 6. task vectors
def compute_task_vectors(encoder: VideoEncoder, videos: VideoSet, *, per_task: int = 10, seed: int = 0,
                         tasks: Sequence[str] | None = None) -> TaskVectors:
    """Average the test-time embeddings of ``per_task`` videos of each task, L2-normalised (App. D, E).

    Videos are picked at random (seeded) when a task has more; a task with
    fewer uses all it has (``info["videos"]`` records how many).
    """
    rng = np.random.default_rng(seed)
    out, counts = {}, {}
    for sentence in (tasks or videos.sentences):
        rows = videos.of_task(sentence)
        if not rows:
            continue
        if len(rows) > per_task:
            rows = sorted(rng.choice(rows, size=per_task, replace=False).tolist())
        z = embed_videos(encoder, [videos.videos[i] for i in rows]).mean(axis=0)
        out[sentence] = z / max(float(np.linalg.norm(z)), 1e-12)
        counts[sentence] = len(rows)
    return TaskVectors(out, {"per_task": int(per_task), "seed": int(seed), "videos": counts})


def train_video_policy(task_vectors: str | os.PathLike, config: Any) -> Any:
    """BC-Z's second stage: train a policy on frozen task vectors (``bcz train --conditioning video --task-vectors``).

    ``config``: a :class:`bcz_lib.train.TrainConfig` (or dict); every training
    task of its catalog needs a vector in the ``task_vectors`` file. Its
    ``embedding_noise`` (0.1) is the paper's N(0, 0.1) on ``taskToVec``.
    """
    from bcz_lib.train import TrainConfig, train

    d = config.to_dict() if isinstance(config, TrainConfig) else dict(config)
    return train(TrainConfig.from_dict({**d, "conditioning": "video", "task_vectors": str(task_vectors)}))


# --------------------------------------------------------------------------- 7. metrics
def video_accuracy(encoder: VideoEncoder | np.ndarray, videos: VideoSet, language: Any = None,
                   candidates: Sequence[str] | None = None) -> dict[str, Any]:
    """Share of videos whose embedding is closest (cosine) to their own task's sentence among ``candidates``.

    ``table:video-batch``'s measure: held-out videos of training tasks,
    candidates the 100 training tasks (default). ``encoder`` may also be the
    ``(N, D)`` embeddings of ``videos``. ``language``: a mapping sentence ->
    vector, an object with ``embed`` (default the frozen
    :class:`~bcz_lib.language.SentenceEncoder`) or a callable.
    """
    from bcz_lib.tasks import train_tasks

    cands = list(candidates) if candidates is not None else [t.sentence for t in train_tasks()]
    table = embedding_table(cands, "language", language)
    table = table / np.linalg.norm(table, axis=1, keepdims=True).clip(1e-12)
    z = encoder if isinstance(encoder, np.ndarray) else embed_videos(encoder, videos.videos)
    outside = sorted({t for t in videos.tasks if t not in cands})
    if outside:
        raise ValueError(f"videos of tasks outside the candidates, e.g. {outside[0]!r}")
    if len(z) == 0:
        return {"accuracy": float("nan"), "videos": 0, "per_task": {}, "predicted": []}
    predicted = [cands[i] for i in np.argmax(z @ table.T, axis=1)]
    right = np.array([p == t for p, t in zip(predicted, videos.tasks)])
    per_task = {s: float(np.mean(right[[i for i, t in enumerate(videos.tasks) if t == s]])) for s in videos.sentences}
    return {"accuracy": float(right.mean()), "videos": int(len(right)), "per_task": per_task, "predicted": predicted}


def nearest_agreement(embeddings: Mapping[str, np.ndarray], language: Any = None) -> dict[str, float]:
    """What a task's mean video embedding is nearest to, and whether it shares the task, skill or family.

    Without ``language``: each task's nearest *other* task among ``embeddings``
    (App. F's question: are tasks grouped by what is done, or by the objects on
    the table, i.e. the family?). With ``language`` (a mapping or an encoder):
    the nearest of the 100 training sentences, as :func:`video_accuracy` does
    for single videos. Returns the shares ``{"task", "skill", "family"}`` and
    ``"tasks"``, the number of tasks (``"task"`` is 0 without ``language``).
    """
    from bcz_lib.tasks import get_task, train_tasks

    names = list(embeddings)
    z = np.stack([np.asarray(embeddings[s], np.float64) for s in names])
    z /= np.linalg.norm(z, axis=1, keepdims=True).clip(1e-12)
    if language is None:
        sim = z @ z.T
        np.fill_diagonal(sim, -np.inf)
        nearest = [names[j] for j in np.argmax(sim, axis=1)]
    else:
        cands = [t.sentence for t in train_tasks()]
        table = embedding_table(cands, "language", language).astype(np.float64)
        table /= np.linalg.norm(table, axis=1, keepdims=True).clip(1e-12)
        nearest = [cands[j] for j in np.argmax(z @ table.T, axis=1)]
    pairs = [(get_task(s), get_task(t)) for s, t in zip(names, nearest)]
    return {"task": float(np.mean([a.sentence == b.sentence for a, b in pairs])),
            "skill": float(np.mean([a.skill == b.skill for a, b in pairs])),
            "family": float(np.mean([a.family == b.family for a, b in pairs])), "tasks": len(names)}


def mean_embeddings(encoder: VideoEncoder, videos: VideoSet) -> dict[str, np.ndarray]:
    """Per task, the mean test-time embedding of all its videos (App. F averages all holdout videos)."""
    z = embed_videos(encoder, videos.videos)
    return {s: z[videos.of_task(s)].mean(axis=0) for s in videos.sentences}


def appendix_f_order(sentences: Sequence[str]) -> list[str]:
    """App. F's order: the 21-task family first (the paper's table order), then the rest alphabetically."""
    from bcz_lib.tasks import all_tasks

    rank = {t.sentence: i for i, t in enumerate(all_tasks()) if t.family == "21-task"}
    first = sorted((s for s in sentences if s in rank), key=rank.__getitem__)
    return first + sorted(s for s in sentences if s not in rank)


def similarity_matrix(embeddings: Mapping[str, np.ndarray], order: Sequence[str] | None = None) -> tuple[np.ndarray, list[str]]:
    """App. F's figure: ``M[i, j]`` = cosine similarity of the mean video embeddings of tasks ``i`` and ``j``.

    ``embeddings``: sentence -> vector (:func:`mean_embeddings`); ``order``
    default :func:`appendix_f_order`. Returns ``(M, sentences)``.
    """
    names = list(order) if order is not None else appendix_f_order(list(embeddings))
    z = np.stack([np.asarray(embeddings[s], np.float64) for s in names])
    z /= np.linalg.norm(z, axis=1, keepdims=True).clip(1e-12)
    return (z @ z.T).astype(np.float32), names


# --------------------------------------------------------------------------- 8. training the encoder
@dataclass
class VideoTrainConfig:
    """One video-encoder training run (chapter 6; App. E). Stored as the run's ``config.json``.

    ``loss``: ``"bcz"`` (BC + language, the paper's), ``"language"`` (no BC:
    the batch ablation), ``"tecnet"`` (BC + contrastive, no language) or
    ``"bc"`` (end-to-end only). ``batch_mode`` (``"task"``, ``"50-50"``,
    ``"uniform"``; the last two only with ``loss="language"``).
    ``batch_tasks``: tasks per batch (two videos each; the paper: 28).
    ``policy_width`` / ``image_size``: the co-trained FiLM policy of the BC term.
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
    image_size: int = 64
    margin: float = 0.1
    seed: int = 0
    eval_every: int = 0
    checkpoint_every: int = 250
    threads: int | None = None
    out: str | None = None
    progress: bool = True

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


def load_training_data(config: VideoTrainConfig, *, progress: bool = True) -> tuple[VideoSet, VideoSet, Any]:
    """The training videos (human: split train; robot: successful expert / HG-DAgger demos, split train) and,
    for the BC term, the robot demos' labelled states."""
    from bcz_lib.dataset import TrainingSet
    from bcz_lib.tasks import is_heldout

    enc = config.encoder_config()
    tasks = config.tasks
    human = VideoSet.from_catalog(config.human_catalog, kind="human", tasks=tasks, split="train",
                                  frame_size=enc.resize_to, max_frames=config.max_frames, progress=progress)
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


@dataclass
class VideoRunResult:
    run_dir: Path
    step: int
    losses: list[float]
    accuracy: float | None
    wall_s: float

    @property
    def encoder_path(self) -> Path:
        return self.run_dir / "encoder.safetensors"


def train_video_encoder(config: VideoTrainConfig | dict[str, Any], *, language: Any = None,
                        data: tuple[VideoSet, VideoSet, Any] | None = None,
                        val: VideoSet | None = None) -> VideoRunResult:
    """Train (or resume) a video encoder with ``config`` in ``config.out`` (chapter 6; App. E).

    Writes ``config.json``, ``metrics.jsonl`` (one row per step, and
    ``{"step", "video_accuracy"}`` rows), ``checkpoint.pt`` (every
    ``checkpoint_every`` steps; a rerun resumes from it: batch ``k`` is a pure
    function of ``(seed, k)``), and at the end ``encoder.safetensors``, the
    co-trained ``policy.safetensors`` (BC losses) and ``result.json``. ``val``:
    held-out videos of training tasks for :func:`video_accuracy` (default: the
    human catalog's split ``val``).
    """
    from tqdm import tqdm

    from bcz_lib.policy import save_policy, set_threads

    config = VideoTrainConfig(**config) if isinstance(config, dict) else config
    set_threads(config.threads)
    run_dir = Path(config.out or f"runs/video-{time.strftime('%Y%m%d-%H%M%S')}")
    cfg_path = run_dir / "config.json"
    stored = {k: v for k, v in config.__dict__.items() if k not in ("progress", "threads", "out")}
    if cfg_path.exists():
        old = json.loads(cfg_path.read_text())
        if {k: old.get(k) for k in stored} != stored:
            raise ValueError(f"{run_dir} holds a run with another config; resume with the same one or choose "
                             f"another --out")
    human, robot, states = data if data is not None else load_training_data(config, progress=config.progress)
    run_dir.mkdir(parents=True, exist_ok=True)
    if not cfg_path.exists():
        write_json(cfg_path, stored)
    if language is None:
        from bcz_lib.language import SentenceEncoder

        language = SentenceEncoder()
    trainer = VideoTrainer(config, human, robot, language, states)
    ckpt = run_dir / "checkpoint.pt"
    if ckpt.exists():
        trainer.load_state_dict(torch.load(ckpt, weights_only=True))
    if val is None:
        try:
            val = VideoSet.from_catalog(config.human_catalog, kind="human", split="val",
                                        frame_size=trainer.encoder.config.resize_to, max_frames=config.max_frames)
        except FileNotFoundError:
            val = None
    from bcz_lib.tasks import train_tasks

    # candidates: the 100 training tasks (those with a vector, when ``language`` is a mapping)
    cands = [t.sentence for t in train_tasks() if not isinstance(language, Mapping) or t.sentence in language]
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
        bar = tqdm(total=config.steps, initial=trainer.step, desc="train video encoder", unit="step",
                   disable=not config.progress, dynamic_ncols=True)
        while trainer.step < config.steps:
            row = trainer.train_step()
            losses.append(row["loss"])
            metrics.write(json.dumps({"step": trainer.step, **row}) + "\n")
            bar.update(1)
            bar.set_postfix(loss=f"{row['loss']:.3f}")
            if config.eval_every and trainer.step % config.eval_every == 0:
                acc = accuracy()
                metrics.write(json.dumps({"step": trainer.step, "video_accuracy": acc}) + "\n")
            if config.checkpoint_every and trainer.step % config.checkpoint_every == 0:
                tmp = ckpt.with_name(f"checkpoint.pt.tmp{os.getpid()}")
                torch.save(trainer.state_dict(), tmp)
                os.replace(tmp, ckpt)
            metrics.flush()
        bar.close()
        acc = accuracy()
        metrics.write(json.dumps({"step": trainer.step, "video_accuracy": acc}) + "\n")
    commit, dirty = git_commit()
    extra = {"step": trainer.step, "loss": config.loss, "batch_mode": config.batch_mode, "seed": config.seed,
             "tasks": trainer.sentences, "commit": commit, "dirty": dirty, "video_accuracy": acc}
    save_video_encoder(run_dir / "encoder.safetensors", trainer.encoder, extra)
    if trainer.policy is not None:
        save_policy(run_dir / "policy.safetensors", trainer.policy, extra={**extra, "conditioning": "video"})
    wall = time.perf_counter() - t0
    write_json(run_dir / "result.json", stamp({**extra, "wall_s": round(wall, 2), "human_videos": len(human),
                                               "robot_videos": len(robot), "val_videos": 0 if val is None else len(val)}))
    return VideoRunResult(run_dir, trainer.step, losses, acc, wall)


def forward_ms(config: VideoEncoderConfig = VideoEncoderConfig(), batch: int = 1, iters: int = 20,
               seed: int = 0) -> float:
    """Median eval-mode forward time of one batch of clips, milliseconds (augmentation included)."""
    rng = np.random.default_rng(seed)
    clips = rng.integers(0, 256, (batch, config.frames, config.resize_to, config.resize_to, 3), dtype=np.uint8)
    encoder = VideoEncoder(config).eval()
    times = []
    with torch.no_grad():
        for i in range(iters + 3):
            t0 = time.perf_counter()
            encoder.encode(clips)
            if i >= 3:
                times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


__all__ = ["BATCH_MODES", "FRAMES", "LOSSES", "VideoEncoder", "VideoEncoderConfig", "VideoSet", "VideoTrainConfig",
           "VideoTrainer", "appendix_f_order", "augment_videos", "clips_of", "compute_task_vectors",
           "contrastive_loss", "cosine_language_loss", "embed_videos", "forward_ms", "load_training_data",
           "load_video_encoder", "mean_embeddings", "nearest_agreement", "sample_batch", "save_video_encoder",
           "similarity_matrix", "subsample_indices", "tile_batch", "tile_frames", "train_video_encoder",
           "train_video_policy", "video_accuracy"]
