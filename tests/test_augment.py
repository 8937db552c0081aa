"""Batch augmentation: downsample, random crop, photometric jitter (chapter 4; paper App. D)."""

from __future__ import annotations

import pytest
import torch

from bcz_lib.augment import AugmentConfig, augment_batch, crop, photometric, to_float_chw

CFG = AugmentConfig(out_size=64)


def _images(b: int = 6, size: int = 96, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (b, size, size, 3), generator=g, dtype=torch.uint8)


@pytest.mark.parametrize("size", [64, 96, 128])
def test_shape_dtype_range(size):
    for train in (True, False):
        out = augment_batch(_images(size=size), CFG, train=train, generator=torch.Generator().manual_seed(0))
        assert out.shape == (6, 3, 64, 64) and out.dtype == torch.float32
        assert out.min() >= 0 and out.max() <= 1


def test_seeded_determinism():
    x = _images()
    a = augment_batch(x, CFG, generator=torch.Generator().manual_seed(1))
    b = augment_batch(x, CFG, generator=torch.Generator().manual_seed(1))
    c = augment_batch(x, CFG, generator=torch.Generator().manual_seed(2))
    assert torch.equal(a, b) and not torch.equal(a, c)
    # images of one batch get different draws
    same = x[:1].repeat(4, 1, 1, 1)
    out = augment_batch(same, CFG, generator=torch.Generator().manual_seed(0))
    assert not torch.equal(out[0], out[1])


def test_eval_mode_is_deterministic_centre_crop():
    x = _images()
    a = augment_batch(x, CFG, train=False)
    assert torch.equal(a, augment_batch(x, CFG, train=False, generator=torch.Generator().manual_seed(5)))
    # no crop, same size: exactly the image
    ident = AugmentConfig(out_size=96, crop_fraction=1.0)
    assert torch.equal(augment_batch(x, ident, train=False), x.permute(0, 3, 1, 2).float() / 255)
    # the centre window of the downsampled image
    cfg = AugmentConfig(out_size=64, crop_fraction=0.8)  # 96 -> 80, centre 64 at offset 8
    full = torch.nn.functional.interpolate(to_float_chw(x), size=(80, 80), mode="bilinear", antialias=True)
    assert torch.allclose(augment_batch(x, cfg, train=False), full[:, :, 8:72, 8:72])
    # uint8 and float input agree
    assert torch.allclose(augment_batch(to_float_chw(x), CFG, train=False), a)


def test_random_crop_is_a_window_of_the_resized_image():
    x = to_float_chw(_images(b=3, size=71))  # already at resize_to for out 64, fraction 0.9
    assert CFG.resize_to == 71
    no_jitter = AugmentConfig(out_size=64, brightness=0, contrast=0, saturation=0, hue=0)
    out = augment_batch(x, no_jitter, generator=torch.Generator().manual_seed(0))
    for i in range(3):
        hits = [(t, l) for t in range(8) for l in range(8) if torch.equal(out[i], x[i, :, t:t + 64, l:l + 64])]
        assert len(hits) == 1
    top, left = torch.tensor([0, 3]), torch.tensor([7, 1])
    assert torch.equal(crop(x[:2], 10, top, left)[1], x[1, :, 3:13, 1:11])


def test_photometric_zero_is_identity_and_jitter_changes_colour():
    x = to_float_chw(_images(b=4, size=32))
    zero = AugmentConfig(out_size=32, brightness=0, contrast=0, saturation=0, hue=0)
    assert torch.allclose(photometric(x, zero, torch.Generator().manual_seed(0)), x, atol=1e-5)
    hue_only = AugmentConfig(out_size=32, brightness=0, contrast=0, saturation=0, hue=0.1)
    y = photometric(x, hue_only, torch.Generator().manual_seed(0))
    assert not torch.allclose(y, x, atol=1e-3)
    grey = torch.full((1, 3, 8, 8), 0.5)
    assert torch.allclose(photometric(grey, hue_only, torch.Generator().manual_seed(0)), grey, atol=1e-5)


def test_bad_input():
    with pytest.raises(ValueError):
        augment_batch(torch.zeros(2, 3, 64, 64, dtype=torch.uint8), CFG)  # uint8 must be channels-last
    with pytest.raises(ValueError):
        AugmentConfig(crop_fraction=0)
