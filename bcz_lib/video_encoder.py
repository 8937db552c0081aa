"""The video task encoder: a human video in, a task embedding out (chapter 6; paper §5.1, App. E).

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

The encoder is trained by :mod:`bcz_lib.video_training` (the losses of App. E,
the batches, the trainer); what a trained encoder gives -- task vectors and
the metrics of ``table:video-batch`` and App. F -- is
:mod:`bcz_lib.video_embeddings`. Here too, **videos in memory**
(:class:`VideoSet`, read from a catalog) and the encoder's forward cost
(:func:`forward_ms`).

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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from bcz_lib.augment import AugmentConfig, crop, photometric, resize, resize_frames, to_float_chw
from bcz_lib.language import EMBEDDING_DIM
from bcz_lib.policy import BLOCKS_PER_STAGE, FiLMBlock
from bcz_lib.runs import config_from_dict

FRAMES = 20
ROWS, COLS = 4, 5
ENCODER_FORMAT = "bcz-video-encoder/1"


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
        return config_from_dict(cls, d)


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
                     max_frames: int | None = 64, per_task: int | None = None, progress: bool = False) -> "VideoSet":
        """Read the episodes a catalog query selects as videos (frames resized to ``frame_size``).

        ``per_task``: keep only the first that many episodes of each task (by catalog id).
        """
        from tqdm import tqdm

        from bcz_lib.catalog import Catalog
        from bcz_lib.catalog_search import episode_filter
        from bcz_lib.episodes import read_episode
        from bcz_lib.tasks import get_task

        sentences = None if tasks is None else [get_task(t).sentence for t in tasks]
        where, params = episode_filter(kind, success=success, split=split, tasks=sentences)
        cat = catalog if isinstance(catalog, Catalog) else Catalog(catalog, create=False)
        try:
            rows = cat.query("SELECT id, task, kind, split, path FROM episodes WHERE " + where
                             + " ORDER BY id", params).dicts()
            if per_task is not None:
                rank = {}
                for r in rows:
                    r["rank"] = rank[r["task"]] = rank.get(r["task"], 0) + 1
                rows = [r for r in rows if r["rank"] <= per_task]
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


__all__ = ["COLS", "FRAMES", "ROWS", "VideoEncoder", "VideoEncoderConfig", "VideoSet", "augment_videos", "clips_of",
           "embed_videos", "forward_ms", "load_video_encoder", "save_video_encoder", "subsample_indices", "tile_batch",
           "tile_frames"]
