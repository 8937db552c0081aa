"""Image augmentation on whole batches: downsample, random crop, photometric jitter (chapter 4; paper App. D).

BC-Z trains its policy with "random crop, downsample and photometric
augmentation" (App. D). Here all three act on a whole batch tensor
at once -- no per-image Python loop -- and every random number comes from one
``torch.Generator``, so a seed reproduces a batch exactly.

The pipeline, read top to bottom:

1. :func:`to_float_chw` -- uint8 ``(B, H, W, 3)`` (the environment's and the
   dataset's layout) to float ``(B, 3, H, W)`` in [0, 1]; float input is taken
   as already channels-first in [0, 1].
2. **Downsample** to ``round(out_size / crop_fraction)`` pixels (antialiased
   bilinear; the camera renders 64-128 px, the model sees ``out_size``).
3. **Crop** an ``out_size`` window: at a random integer offset per image when
   training, the centre window in eval mode. With the default
   ``crop_fraction = 0.9`` the crop covers 90% of the (downsampled) image side.
4. **Photometric jitter** (training only), per image: brightness (additive),
   contrast (scale about the image mean), saturation (blend with the grey
   image) and a hue rotation in YIQ space; then clamp to [0, 1].

Eval mode (``train=False``) is deterministic: steps 1-3 with the centre crop,
no jitter. :func:`bcz_lib.policy.Policy.act` uses it, so the closed-loop policy
sees images framed exactly as the centre of its training crops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from bcz_lib.modes import IMAGE_SIZE


@dataclass(frozen=True)
class AugmentConfig:
    """Augmentation settings (chapter 4). Magnitudes are ranges of uniform draws, per image.

    Attributes
    ----------
    out_size
        Side of the output images in pixels (the policy's ``image_size``).
    crop_fraction
        The crop's side as a fraction of the downsampled image (0 < f <= 1);
        1.0 disables cropping (downsample only).
    brightness
        Added to every channel: ``U(-b, b)`` (images in [0, 1]).
    contrast, saturation
        Multiplicative factors ``U(1 - c, 1 + c)`` about the image mean / grey image.
    hue
        Rotation of the chroma plane by ``U(-h, h)`` full turns (0.05 = 18 degrees).
    """

    out_size: int = IMAGE_SIZE
    crop_fraction: float = 0.9
    brightness: float = 0.1
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.03

    def __post_init__(self) -> None:
        if self.out_size < 8:
            raise ValueError(f"out_size must be >= 8 pixels, got {self.out_size}")
        if not 0.0 < self.crop_fraction <= 1.0:
            raise ValueError(f"crop_fraction must be in (0, 1], got {self.crop_fraction}")
        for name in ("brightness", "contrast", "saturation", "hue"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    @property
    def resize_to(self) -> int:
        """Side the batch is downsampled to before cropping ``out_size`` out of it."""
        return max(self.out_size, round(self.out_size / self.crop_fraction))


# --------------------------------------------------------------------------- 1. layout
def to_float_chw(images: torch.Tensor) -> torch.Tensor:
    """uint8 ``(B, H, W, 3)`` -> float32 ``(B, 3, H, W)`` in [0, 1]; a float batch is returned as float32 unchanged.

    A single uint8 image ``(H, W, 3)`` gets a batch axis. Float input must
    already be channels-first ``(B, 3, H, W)`` with values in [0, 1] (the
    output of this module).
    """
    if not isinstance(images, torch.Tensor):
        images = torch.as_tensor(images)
    if images.dtype == torch.uint8:
        if images.ndim == 3:
            images = images[None]
        if images.ndim != 4 or images.shape[-1] != 3:
            raise ValueError(f"uint8 images must have shape (B, H, W, 3), got {tuple(images.shape)}")
        return images.permute(0, 3, 1, 2).float().div_(255.0)
    if not images.is_floating_point():
        raise TypeError(f"images must be uint8 (B, H, W, 3) or float (B, 3, H, W), got dtype {images.dtype}")
    if images.ndim != 4 or images.shape[1] != 3:
        raise ValueError(f"float images must have shape (B, 3, H, W) in [0, 1], got {tuple(images.shape)}")
    return images.float()


# --------------------------------------------------------------------------- 2-3. geometry
def resize(images: torch.Tensor, size: int) -> torch.Tensor:
    """Float ``(B, 3, H, W)`` to ``(B, 3, size, size)``: antialiased bilinear (a no-op at the same size)."""
    if images.shape[-2:] == (size, size):
        return images
    return F.interpolate(images, size=(size, size), mode="bilinear", align_corners=False, antialias=True)


def resize_frames(images: np.ndarray, size: int) -> np.ndarray:
    """uint8 ``(F, H, W, 3)`` -> uint8 ``(F, size, size, 3)``, antialiased bilinear (no-op at the same size).

    What the training sets store (:mod:`bcz_lib.dataset`, chapter 6's videos): frames at the model's size.
    """
    if images.shape[1:3] == (size, size):
        return images
    x = resize(to_float_chw(torch.from_numpy(np.ascontiguousarray(images))), size)
    return (x.mul_(255).round_().clamp_(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous().numpy())


def crop(images: torch.Tensor, size: int, top: torch.Tensor, left: torch.Tensor) -> torch.Tensor:
    """Per-image ``size x size`` windows at integer offsets ``top``, ``left`` (each ``(B,)``), by one gather."""
    b, c, h, w = images.shape
    rows = (top.view(b, 1) + torch.arange(size, device=images.device)).view(b, 1, size, 1)
    cols = (left.view(b, 1) + torch.arange(size, device=images.device)).view(b, 1, 1, size)
    flat = rows * w + cols  # (B, 1, size, size) indices into the flattened H*W plane
    return images.flatten(2).gather(2, flat.expand(b, c, size, size).flatten(2)).view(b, c, size, size)


# --------------------------------------------------------------------------- 4. photometric
_RGB_TO_YIQ = torch.tensor([[0.299, 0.587, 0.114],
                            [0.596, -0.274, -0.322],
                            [0.211, -0.523, 0.312]])


def photometric(images: torch.Tensor, config: AugmentConfig, generator: torch.Generator | None) -> torch.Tensor:
    """Brightness, contrast, saturation and hue jitter of a float ``(B, 3, H, W)`` batch in [0, 1], clamped."""
    b = images.shape[0]

    def uniform(half_width: float) -> torch.Tensor:  # U(-w, w), shape (B, 1, 1, 1)
        return (torch.rand(b, 1, 1, 1, generator=generator) * 2 - 1).mul_(half_width).to(images.device)

    x = images
    if config.brightness > 0:
        x = x + uniform(config.brightness)
    if config.contrast > 0:
        mean = x.mean(dim=(1, 2, 3), keepdim=True)
        x = (x - mean) * (1 + uniform(config.contrast)) + mean
    if config.saturation > 0:
        grey = (x * _RGB_TO_YIQ[0].to(x).view(1, 3, 1, 1)).sum(1, keepdim=True)
        x = (x - grey) * (1 + uniform(config.saturation)) + grey
    if config.hue > 0:  # rotate (I, Q) by a per-image angle, keep Y
        angle = uniform(config.hue).view(b) * 2 * math.pi
        cos, sin = torch.cos(angle), torch.sin(angle)
        rot = torch.zeros(b, 3, 3, device=x.device)
        rot[:, 0, 0] = 1
        rot[:, 1, 1], rot[:, 1, 2], rot[:, 2, 1], rot[:, 2, 2] = cos, -sin, sin, cos
        yiq = _RGB_TO_YIQ.to(x)
        mix = torch.linalg.inv(yiq) @ rot @ yiq  # (B, 3, 3) acting on RGB
        x = torch.einsum("bij,bjhw->bihw", mix, x)
    return x.clamp(0.0, 1.0)


# --------------------------------------------------------------------------- the pipeline
def augment_batch(images: torch.Tensor, config: AugmentConfig = AugmentConfig(), *, train: bool = True,
                  generator: torch.Generator | None = None) -> torch.Tensor:
    """Downsample, crop and (when ``train``) jitter a batch (chapter 4; paper App. D).

    Parameters
    ----------
    images
        uint8 ``(B, H, W, 3)`` or float ``(B, 3, H, W)`` in [0, 1], any square-ish size.
    config
        :class:`AugmentConfig`; ``config.out_size`` is the output side.
    train
        True: random crop offsets and photometric jitter from ``generator``.
        False (eval): the centre crop, nothing random -- deterministic.
    generator
        Source of every random draw (CPU generator); ``None`` uses torch's global RNG.

    Returns
    -------
    torch.Tensor
        float32 ``(B, 3, out_size, out_size)`` in [0, 1], ready for :class:`bcz_lib.policy.Policy`.
    """
    x = resize(to_float_chw(images), config.resize_to)
    b, slack = x.shape[0], config.resize_to - config.out_size
    if train:
        top = torch.randint(0, slack + 1, (b,), generator=generator).to(x.device)
        left = torch.randint(0, slack + 1, (b,), generator=generator).to(x.device)
    else:
        top = left = torch.full((b,), slack // 2, dtype=torch.long, device=x.device)
    x = crop(x, config.out_size, top, left)
    return photometric(x, config, generator) if train else x
