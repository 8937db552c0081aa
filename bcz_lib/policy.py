"""The BC-Z policy: a FiLM-conditioned ResNet-18 with one MLP head per action part (chapter 4; paper §5.3, App. D).

One camera image and a task embedding ``z`` go in; the current action and a
10-step open-loop trajectory come out (paper §5.3, Fig. "architecture"):

    image -> stem (7x7/2 conv, 3x3/2 max pool)
          -> 4 stages x 2 pre-activation residual blocks, each FiLM-conditioned on z
          -> batch norm, ReLU, mean pool
          -> heads: delta XYZ (3), delta axis-angle (3), gripper (1 logit),
             each an MLP (256, 256, ReLU) predicting all 10 trajectory steps.

This module is read top to bottom in chapter 4:

1. :class:`PolicyConfig` -- width, image size, embedding size, trajectory length.
2. :func:`film` and :class:`FiLMBlock` -- where the task enters the torso.
3. :class:`Policy` -- torso, FiLM generators, heads (and the optional
   :class:`SpatialSoftmax` keypoints); :meth:`Policy.act` for the
   closed loop (execute only the first predicted action, §5.3).
4. :func:`bc_loss` -- the weighted behaviour-cloning loss of App. D.
5. :func:`save_policy` / :func:`load_policy` -- safetensors checkpoints.
6. :func:`set_threads`, :func:`inference_latency_ms` -- what ``bcz bench infer`` times
   (training throughput and its ceiling: :mod:`bcz_lib.throughput`).

FiLM, precisely (tensor2robot ``layers/film_resnet_model.py``, ``_building_block_v2``)
--------------------------------------------------------------------------------------
A block computes, with ``x`` its input::

    pre   = relu(bn1(x))
    short = x                      (or conv1x1(pre, stride) when the shape changes)
    h     = bn2(conv3x3(pre, stride))
    h     = (1 + gamma) * h + beta     <- FiLM: after the first conv + BN, before the ReLU
    h     = conv3x3(relu(h))
    out   = h + short

``gamma`` and ``beta`` (one value per channel) come from ONE linear layer per
stage applied to ``z``; its output is split into the stage's 2 blocks and each
block's chunk into ``[gamma, beta]``. At full width (64-128-256-512 channels)
that is 2 x (2·64 + 2·128 + 2·256 + 2·512) = 3840 outputs. With gamma = beta = 0
a block is exactly the unconditioned block -- hence the ``1 +``.

Inputs and outputs
------------------
* ``images``: uint8 ``(B, H, W, 3)`` (the camera's layout), or float
  ``(B, 3, H, W)`` in [0, 1] (what :func:`bcz_lib.augment.augment_batch`
  returns). Inside, pixels become ``2x - 1``; a batch whose side differs from
  ``config.image_size`` is resized (antialiased bilinear), not cropped.
* ``embedding``: float ``(B, D)`` with ``D = config.embedding_dim`` (384 for
  the sentence encoder of :mod:`bcz_lib.language`, 100 for one-hot task ids).
* :meth:`Policy.forward` returns ``{"xyz": (B, L, 3), "axis_angle": (B, L, 3),
  "gripper": (B, L, 1)}`` with ``L = config.trajectory_length`` (10). **Step 0 is
  the current action**, steps 1..L-1 the rest of the open-loop trajectory,
  exactly as :class:`bcz_lib.labels.ActionTargets` lays out ``trajectory``.
  ``gripper`` is a logit; :func:`to_actions` turns the dict into ``(B, L, 7)``
  actions ``[dx, dy, dz, dax, day, daz, closure]`` with the closure a sigmoid.

Speed on the book's machine (2 CPU cores, torch 2.13; ``bcz bench train --sweep``, ``bcz bench infer``)
----------------------------------------------------------------------------------------------------
Train step (forward + :func:`bc_loss` + backward + Adam) at batch 32 on in-memory
tensors, in samples/s, and the median batch-1 :meth:`Policy.act` latency.
"idle, 2 threads" is the measurement on an otherwise idle machine;
"1 thread" was measured here (Dec 2026) while other jobs kept the load
average near 5, i.e. with about one core to ourselves:

=========  ======  ==========  ================  ========  =============
width      pixels  parameters  idle, 2 threads   1 thread  act, 1 thread
=========  ======  ==========  ================  ========  =============
32 (half)  64      3.95 M      442               208       4.8 ms
32 (half)  96      3.95 M      249               122       6.5 ms
64 (full)  64      13.3 M      139               64        13.1 ms
64 (full)  96      13.3 M      81                41        17.8 ms
=========  ======  ==========  ================  ========  =============

The book's default is therefore **half width at 64 px** (``PolicyConfig()``):
in the hour that chapter 4's 21-task run may take it sees about 1.6 M
samples (442/s), 3x what the paper's full width sees at 64 px and 5x at 96 px,
and it acts in about 5 ms, inside the 10 ms budget (10x headroom over 10 Hz).
Augmenting a batch of 32 from 96 px costs about 8 ms, 5% of a step. The
full-width network is one flag away (``PolicyConfig(width=64)``).

Threads: on two cores, two torch threads are right only when nothing else
runs. When another process (a data-loader worker, a simulator) competes for
the cores, two threads' OpenMP barriers slow a step down 10-40x (measured),
and one thread is much faster; see :func:`set_threads`.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from bcz_lib.augment import AugmentConfig, augment_batch, to_float_chw
from bcz_lib.labels import ACTION_SCALE, normalize_actions  # noqa: F401  (the policy's units, re-exported)
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.runs import config_from_dict

#: Output size of each action head per trajectory step, in action order.
ACTION_PARTS: dict[str, int] = {"xyz": 3, "axis_angle": 3, "gripper": 1}
#: App. D: "We scaled the XYZ delta losses, axis-angle delta losses, and gripper angle losses by 100, 10 and 0.5".
LOSS_WEIGHTS: dict[str, float] = {"xyz": 100.0, "axis_angle": 10.0, "gripper": 0.5}
BLOCKS_PER_STAGE = (2, 2, 2, 2)  # ResNet-18


# --------------------------------------------------------------------------- 1. config
#: The narrowest first stage laid out channels-last. With fewer than 8 channels, oneDNN's NHWC
#: convolution backward in torch 2.13 corrupts the heap on AVX2-only CPUs (measured: widths 4 and
#: 6 abort in a few training steps, 8, 12 and 16 run), so narrower toys use NCHW.
MIN_CHANNELS_LAST_WIDTH = 8

@dataclass(frozen=True)
class PolicyConfig:
    """Everything that shapes a :class:`Policy` (chapter 4). Stored in every checkpoint.

    Attributes
    ----------
    width
        Channels of the first stage; the stages have ``width x (1, 2, 4, 8)``.
        64 is the paper's ResNet-18 (full width), 32 half width.
    image_size
        Side of the square image the torso sees, pixels.
    embedding_dim
        Size of the task embedding ``z`` (384: MiniLM sentences; 100: one-hot).
    trajectory_length
        Steps each head predicts; step 0 is the current action (paper §5.3: 10).
    head_hidden
        Width of the two hidden layers of each head (paper: 256).
    film
        False builds the same network without FiLM generators (``embedding`` is
        then ignored); used to check that zero FiLM is the identity.
    crop_fraction
        Framing of the eval-time centre crop in :meth:`Policy.act`; it must match
        the training augmentation (:class:`bcz_lib.augment.AugmentConfig`).
    keypoints
        0 (the paper's network): the heads see the mean-pooled torso only. ``K > 0``
        adds a spatial softmax (Levine et al. 2016) of ``K`` keypoints on the output
        of stage ``keypoint_stage``: ``2K`` image coordinates beside the mean pool
        (:class:`SpatialSoftmax`; chapter 4, "where the bottle is").
    keypoint_stage
        Which stage (1-4) the keypoints read; stage ``i`` has side ``image_size / 2**(i+1)``.
    render_size
        Side of the camera frames the policy was trained on (its demonstrations'
        render size, recorded by ``bcz train``); closed-loop evaluation renders at
        it, so the policy sees frames made as its training frames were. ``None``
        (checkpoints older than the field): ``image_size``.
    """

    width: int = 32
    image_size: int = IMAGE_SIZE
    embedding_dim: int = 384
    trajectory_length: int = 10
    head_hidden: int = 256
    film: bool = True
    crop_fraction: float = 0.9
    keypoints: int = 0
    keypoint_stage: int = 2
    render_size: int | None = None

    def __post_init__(self) -> None:
        for name in ("width", "image_size", "embedding_dim", "trajectory_length", "head_hidden"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"PolicyConfig.{name} must be a positive integer, got {getattr(self, name)!r}")
        if self.keypoints < 0 or not 1 <= self.keypoint_stage <= len(BLOCKS_PER_STAGE):
            raise ValueError(f"PolicyConfig.keypoints must be >= 0 and keypoint_stage in 1..{len(BLOCKS_PER_STAGE)}, "
                             f"got {self.keypoints} and {self.keypoint_stage}")
        if self.image_size < 32:
            raise ValueError(f"PolicyConfig.image_size must be >= 32 pixels (5 stride-2 stages), got {self.image_size}")

    @property
    def render_side(self) -> int:
        """The side to render camera frames at for this policy: :attr:`render_size`, else :attr:`image_size`."""
        return int(self.render_size or self.image_size)

    @property
    def stage_channels(self) -> tuple[int, ...]:
        return tuple(self.width * 2**i for i in range(len(BLOCKS_PER_STAGE)))

    @property
    def film_outputs(self) -> int:
        """Outputs of all FiLM generators together: 2 (gamma, beta) x channels, summed over blocks."""
        return sum(2 * n * c for n, c in zip(BLOCKS_PER_STAGE, self.stage_channels))

    def augment_config(self, **overrides: Any) -> AugmentConfig:
        """The :class:`~bcz_lib.augment.AugmentConfig` whose output this policy expects."""
        return AugmentConfig(**{"out_size": self.image_size, "crop_fraction": self.crop_fraction, **overrides})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "PolicyConfig":
        return config_from_dict(cls, d)


# --------------------------------------------------------------------------- 2. FiLM blocks
def film(h: torch.Tensor, gamma_beta: torch.Tensor | None) -> torch.Tensor:
    """FiLM (Perez et al. 2018) as tensor2robot applies it: ``(1 + gamma) * h + beta``, per channel.

    ``h`` is ``(B, C, H, W)``; ``gamma_beta`` is ``(B, 2C)``, gamma first. ``None`` is the identity.
    """
    if gamma_beta is None:
        return h
    gamma, beta = gamma_beta[:, :, None, None].chunk(2, dim=1)
    return (1 + gamma) * h + beta


class FiLMBlock(nn.Module):
    """A pre-activation ResNet block (He et al. 2016b) with FiLM after its first conv + BN (see the module docstring)."""

    def __init__(self, in_channels: int, out_channels: int, stride: int) -> None:
        super().__init__()
        self.bn1 = nn.BatchNorm2d(in_channels)
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, 1, 1, bias=False)
        self.projection = (nn.Conv2d(in_channels, out_channels, 1, stride, bias=False)
                           if stride != 1 or in_channels != out_channels else None)

    def forward(self, x: torch.Tensor, gamma_beta: torch.Tensor | None = None) -> torch.Tensor:
        pre = F.relu(self.bn1(x))
        shortcut = x if self.projection is None else self.projection(pre)  # projection after BN+ReLU (v2)
        h = film(self.bn2(self.conv1(pre)), gamma_beta)  # FiLM: after conv1 + BN ...
        h = self.conv2(F.relu(h))                        # ... before the ReLU
        return h + shortcut


class SpatialSoftmax(nn.Module):
    """Feature map ``(B, C, H, W)`` -> ``(B, 2K)`` keypoints: where each of ``K`` learned detectors fires.

    A 1x1 convolution makes ``K`` score maps; a softmax over each map's pixels
    (with a learned temperature) weights the pixel coordinates in [-1, 1], giving
    the expected ``(x, y)`` of each detector (Levine et al. 2016, "Deep spatial
    autoencoders"; Finn et al. 2016). Unlike a mean pool it keeps *where* things
    are, to a fraction of a pixel.
    """

    def __init__(self, channels: int, keypoints: int) -> None:
        super().__init__()
        self.score = nn.Conv2d(channels, keypoints, 1)
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, h, w = x.shape
        logits = self.score(x).flatten(2) / self.log_temperature.exp()  # (B, K, H*W)
        weights = torch.softmax(logits, dim=-1)
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, h, device=x.device, dtype=x.dtype),
                                torch.linspace(-1, 1, w, device=x.device, dtype=x.dtype), indexing="ij")
        grid = torch.stack([xs.flatten(), ys.flatten()], dim=-1)  # (H*W, 2)
        return (weights @ grid).flatten(1)  # (B, 2K): x0, y0, x1, y1, ...


# --------------------------------------------------------------------------- 3. the policy
class Policy(nn.Module):
    """FiLM ResNet-18 torso + one MLP head per action part (chapter 4; paper §5.3, App. D).

    ``policy(images, embedding)`` returns the dict described in the module
    docstring; :meth:`act` runs one closed-loop step.
    """

    def __init__(self, config: PolicyConfig = PolicyConfig()) -> None:
        super().__init__()
        self.config = config
        channels = config.stage_channels
        self.stem = nn.Conv2d(3, config.width, 7, 2, 3, bias=False)  # no BN/ReLU here in v2: block 1 does it
        self.pool = nn.MaxPool2d(3, 2, 1)
        self.stages = nn.ModuleList()
        self.film_generators = nn.ModuleList() if config.film else None
        in_c = config.width
        for i, (n_blocks, c) in enumerate(zip(BLOCKS_PER_STAGE, channels)):
            self.stages.append(nn.ModuleList(
                FiLMBlock(in_c if j == 0 else c, c, (1 if i == 0 else 2) if j == 0 else 1) for j in range(n_blocks)))
            if self.film_generators is not None:  # ONE linear layer per stage: (gamma, beta) of all its blocks
                self.film_generators.append(nn.Linear(config.embedding_dim, n_blocks * 2 * c))
            in_c = c
        self.final_bn = nn.BatchNorm2d(in_c)
        self.keypoints = (SpatialSoftmax(channels[config.keypoint_stage - 1], config.keypoints)
                          if config.keypoints else None)
        head_in = in_c + 2 * config.keypoints
        self.heads = nn.ModuleDict({
            part: nn.Sequential(nn.Linear(head_in, config.head_hidden), nn.ReLU(),
                                nn.Linear(config.head_hidden, config.head_hidden), nn.ReLU(),
                                nn.Linear(config.head_hidden, config.trajectory_length * size))
            for part, size in ACTION_PARTS.items()})
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        narrow = config.width < MIN_CHANNELS_LAST_WIDTH
        self.set_memory_format(torch.contiguous_format if narrow else torch.channels_last)

    def set_memory_format(self, memory_format: torch.memory_format) -> "Policy":
        """Lay weights and activations out as ``memory_format``; the numbers are the same either way.

        Channels-last (NHWC, the default) makes the CPU's convolutions faster than PyTorch's
        usual ``torch.contiguous_format`` (NCHW); ``bcz bench train`` measures both in one run.
        Networks narrower than :data:`MIN_CHANNELS_LAST_WIDTH` (the tests' toys) stay NCHW.
        """
        self.memory_format = memory_format
        return self.to(memory_format=memory_format)

    # -- inputs
    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 ``(B, H, W, 3)`` or float ``(B, 3, H, W)`` in [0, 1] -> float ``(B, 3, S, S)`` in [-1, 1]."""
        x = to_float_chw(images).to(self.stem.weight.device)
        s = self.config.image_size
        if x.shape[-2:] != (s, s):
            x = F.interpolate(x, size=(s, s), mode="bilinear", align_corners=False, antialias=True)
        return (x * 2 - 1).contiguous(memory_format=self.memory_format)

    def film_parameters(self, embedding: torch.Tensor | None) -> list[list[torch.Tensor | None]]:
        """Per stage, per block: the ``(B, 2C)`` FiLM vector ``[gamma, beta]``, or None without FiLM."""
        if self.film_generators is None:
            return [[None] * n for n in BLOCKS_PER_STAGE]
        if embedding is None:
            raise ValueError("this policy is FiLM-conditioned: pass a task embedding of shape (B, "
                             f"{self.config.embedding_dim})")
        if embedding.ndim != 2 or embedding.shape[1] != self.config.embedding_dim:
            raise ValueError(f"embedding must have shape (B, {self.config.embedding_dim}), got {tuple(embedding.shape)}")
        z = embedding.to(self.stem.weight)
        return [list(gen(z).chunk(n, dim=1)) for gen, n in zip(self.film_generators, BLOCKS_PER_STAGE)]

    # -- the network
    def features(self, images: torch.Tensor, embedding: torch.Tensor | None) -> torch.Tensor:
        """The torso: ``(B, 8 * width)`` mean-pooled features, then ``2 * keypoints`` keypoint coordinates."""
        x = self.pool(self.stem(self.preprocess(images)))
        points = []
        for i, (stage, params) in enumerate(zip(self.stages, self.film_parameters(embedding)), start=1):
            for block, gamma_beta in zip(stage, params):
                x = block(x, gamma_beta)
            if self.keypoints is not None and i == self.config.keypoint_stage:
                points.append(self.keypoints(x))
        return torch.cat([F.relu(self.final_bn(x)).mean(dim=(2, 3)), *points], dim=1)

    def forward(self, images: torch.Tensor, embedding: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """``{"xyz": (B, L, 3), "axis_angle": (B, L, 3), "gripper": (B, L, 1) logits}``; step 0 = current action."""
        f = self.features(images, embedding)
        L = self.config.trajectory_length
        return {part: head(f).view(f.shape[0], L, ACTION_PARTS[part]) for part, head in self.heads.items()}

    # -- closed loop
    @torch.inference_mode()
    def predict(self, images: np.ndarray | torch.Tensor, embeddings: np.ndarray | torch.Tensor) -> np.ndarray:
        """Eval-mode trajectories ``(B, L, 7)`` for raw camera images (batched across environments).

        ``images`` are uint8 ``(B, H, W, 3)`` at any render size: they get the
        deterministic eval framing (:func:`bcz_lib.augment.augment_batch` with
        ``train=False``: downsample + centre crop), as in training. The gripper
        column is the closure probability (sigmoid of the logit).
        """
        was_training = self.training
        self.eval()
        try:
            x = augment_batch(torch.as_tensor(np.asarray(images)), self.config.augment_config(), train=False)
            z = None if self.film_generators is None else torch.as_tensor(np.asarray(embeddings, dtype=np.float32))
            return to_actions(self(x, z)).cpu().numpy()
        finally:
            self.train(was_training)

    def act(self, image: np.ndarray, embedding: np.ndarray | torch.Tensor) -> np.ndarray:
        """One closed-loop step (paper §5.3): the FIRST predicted action only, ``(7,)`` float32.

        ``image`` is one uint8 ``(H, W, 3)`` camera frame, ``embedding`` one ``(D,)``
        task embedding. Returns ``[dx, dy, dz, dax, day, daz, closure]`` with the
        closure in [0, 1] -- the environment's action format.
        """
        emb = None if embedding is None else np.asarray(embedding, dtype=np.float32)[None]
        return self.predict(np.asarray(image)[None], emb)[0, 0].astype(np.float32)


def to_actions(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """Head outputs -> ``(B, L, 7)`` actions ``[dx, dy, dz, dax, day, daz, sigmoid(gripper logit)]``,
    back in metres and radians (:data:`ACTION_SCALE`)."""
    scale = torch.as_tensor(ACTION_SCALE[:6], dtype=outputs["xyz"].dtype, device=outputs["xyz"].device)
    motion = torch.cat([outputs["xyz"], outputs["axis_angle"]], dim=-1) * scale
    return torch.cat([motion, torch.sigmoid(outputs["gripper"])], dim=-1)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


# --------------------------------------------------------------------------- 4. the loss
def bc_loss(outputs: dict[str, torch.Tensor], targets: torch.Tensor,
            mask: torch.Tensor | None = None, weights: dict[str, float] | None = None) -> dict[str, torch.Tensor]:
    """The behaviour-cloning loss of App. D over the masked open-loop trajectory (chapter 4).

    Parameters
    ----------
    outputs
        :meth:`Policy.forward` output (``xyz`` / ``axis_angle`` ``(B, L, 3)``, ``gripper`` logits ``(B, L, 1)``).
    targets
        ``(B, L', 7)`` labels ``[dx, dy, dz, dax, day, daz, closure]`` with
        ``L' <= L`` (``ActionTargets.trajectory``); the first ``L'`` predicted steps are scored.
    mask
        ``(B, L')`` bool or 0/1 (``ActionTargets.trajectory_mask``); ``None`` = all valid.
        Masked steps contribute nothing, whatever their targets (even NaN).
    weights
        The parts' weights, ``{"xyz": ..., "axis_angle": ..., "gripper": ...}``; ``None`` is
        App. D's :data:`LOSS_WEIGHTS` (chapter 4's loss-weight A/B passes others).

    Returns
    -------
    dict
        ``"loss"``: ``100 * xyz + 10 * axis_angle + 0.5 * gripper`` (:data:`LOSS_WEIGHTS`),
        and the unweighted parts ``"xyz"``, ``"axis_angle"``, ``"gripper"``. Each
        part is a per-step loss -- Huber (delta 1) averaged over the 3 components,
        or the gripper's log loss (binary cross-entropy on the logit; closure
        targets in [0, 1]) -- averaged over the unmasked (sample, step) pairs.
    """
    if targets.ndim != 3 or targets.shape[-1] != 7:
        raise ValueError(f"targets must have shape (B, L, 7), got {tuple(targets.shape)}")
    b, length = targets.shape[:2]
    if length > outputs["xyz"].shape[1]:
        raise ValueError(f"targets have {length} steps but the policy predicts {outputs['xyz'].shape[1]}")
    valid = (torch.ones(b, length, dtype=torch.bool, device=targets.device) if mask is None
             else mask.to(targets.device).bool())
    if valid.shape != (b, length):
        raise ValueError(f"mask must have shape {(b, length)}, got {tuple(valid.shape)}")
    t = torch.where(valid[..., None], targets, torch.zeros_like(targets))  # masked targets may be anything
    per_step = {
        "xyz": F.huber_loss(outputs["xyz"][:, :length], t[..., 0:3], delta=1.0, reduction="none").mean(-1),
        "axis_angle": F.huber_loss(outputs["axis_angle"][:, :length], t[..., 3:6], delta=1.0, reduction="none").mean(-1),
        "gripper": F.binary_cross_entropy_with_logits(outputs["gripper"][:, :length, 0], t[..., 6], reduction="none"),
    }
    count = valid.sum().clamp_min(1)
    parts = {k: torch.where(valid, v, torch.zeros_like(v)).sum() / count for k, v in per_step.items()}
    weights = LOSS_WEIGHTS if weights is None else weights
    total = sum(weights[k] * v for k, v in parts.items())
    return {"loss": total, **parts}


# --------------------------------------------------------------------------- 5. checkpoints
CHECKPOINT_FORMAT = "bcz-policy/1"
MAKE_CHECKPOINT = "bcz train"


class CheckpointError(RuntimeError):
    """A policy checkpoint is missing or unreadable; the message names the file and how to make it."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """The checkpoint file does not exist."""


class LoadedPolicy(NamedTuple):
    policy: Policy
    config: PolicyConfig
    extra: dict[str, Any]


def save_policy(path: str | Path, model: Policy, config: PolicyConfig | None = None,
                extra: dict[str, Any] | None = None, *, half: bool = False) -> Path:
    """Write ``model``'s weights (and batch-norm statistics) to a ``.safetensors`` file.

    The config and ``extra`` (JSON-able: step, metrics, seed, ...) go into the
    file's metadata, so one file is the whole checkpoint. ``half=True`` stores
    floating-point tensors as float16 (half the size; loaded back as float32).
    The write is atomic (temp file + rename): an interrupted save never leaves
    a truncated checkpoint behind.
    """
    from safetensors.torch import save_file

    config = config or model.config
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {}
    for k, v in model.state_dict().items():
        v = v.detach().cpu()
        tensors[k] = (v.half() if half and v.is_floating_point() else v).contiguous()
    metadata = {"format": CHECKPOINT_FORMAT, "config": json.dumps(config.to_dict()),
                "extra": json.dumps(extra or {})}
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    save_file(tensors, str(tmp), metadata=metadata)
    os.replace(tmp, path)
    return path


def load_policy(path: str | Path, device: str | torch.device = "cpu") -> LoadedPolicy:
    """Read a checkpoint written by :func:`save_policy`: ``(policy, config, extra)``, policy in eval mode.

    Raises :class:`CheckpointNotFoundError` / :class:`CheckpointError` naming
    the file and the command that makes one (``bcz train``).
    """
    from safetensors import safe_open

    path = Path(path)
    hint = f"make one with `{MAKE_CHECKPOINT}` (or pass the checkpoint of a finished run)"
    if not path.is_file():
        raise CheckpointNotFoundError(f"policy checkpoint {path} does not exist; {hint}.")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            metadata = f.metadata() or {}
            state = {k: f.get_tensor(k) for k in f.keys()}
        if metadata.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"format {metadata.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")
        config = PolicyConfig.from_dict(json.loads(metadata["config"]))
        extra = json.loads(metadata.get("extra", "{}"))
        model = Policy(config)
        reference = model.state_dict()
        state = {k: v.to(reference[k].dtype) if k in reference else v for k, v in state.items()}
        model.load_state_dict(state, strict=True)
    except Exception as err:  # noqa: BLE001 - every failure becomes one clear message
        raise CheckpointError(f"policy checkpoint {path} is corrupt or not a BC-Z policy ({type(err).__name__}: "
                              f"{err}); {hint}.") from err
    return LoadedPolicy(model.to(device).eval(), config, extra)


def deployed_ensemble(extra: dict[str, Any]) -> int:
    """The temporal ensemble a checkpoint is deployed with: ``extra["deploy"]["ensemble"]``, else 1 (chapter 4).

    A policy of record carries how it is run (chapter 4's temporal ensemble of 10, a deviation from the
    paper's step-0 rule), so ``bcz eval --checkpoint FILE`` measures it as it is meant to be run.
    """
    deploy = extra.get("deploy") or {}
    k = deploy.get("ensemble", 1) if isinstance(deploy, dict) else deploy
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise CheckpointError(f"deploy.ensemble must be a positive integer, got {k!r}; re-export the checkpoint "
                              f"or pass --ensemble K")
    return k


# --------------------------------------------------------------------------- 6. speed
def set_threads(n: int | None = None) -> int:
    """Set torch's intra-op threads: ``n``, else ``$BCZ_TORCH_THREADS``, else 2 (the book's machine). Returns it.

    Use 1 (``BCZ_TORCH_THREADS=1``) whenever another busy process shares the
    two cores -- data-loader workers included: oversubscribed OpenMP threads
    make a train step 10-40x slower (see the module docstring).
    """
    n = int(n or os.environ.get("BCZ_TORCH_THREADS") or min(2, os.cpu_count() or 1))
    torch.set_num_threads(n)
    return n


def inference_latency_ms(config: PolicyConfig = PolicyConfig(), iters: int = 50, warmup: int = 5,
                         render_size: int | None = None, seed: int = 0) -> dict[str, float]:
    """Batch-1 :meth:`Policy.act` latency (eval framing included): median, p90 and mean in ms."""
    torch.manual_seed(seed)
    model = Policy(config).eval()
    rng = np.random.default_rng(seed)
    side = render_size or config.image_size
    image = rng.integers(0, 256, (side, side, 3), dtype=np.uint8)
    z = rng.standard_normal(config.embedding_dim).astype(np.float32)
    times = []
    for i in range(warmup + iters):
        t0 = time.perf_counter()
        model.act(image, z)
        if i >= warmup:
            times.append((time.perf_counter() - t0) * 1e3)
    return {"latency_ms": float(np.median(times)), "p90_ms": float(np.percentile(times, 90)),
            "mean_ms": float(np.mean(times))}
