"""Chapter 6's exercise graders: cosine language loss, frame sub-sampling, tiling 20 frames (paper App. E).

Each grades a reader's function against its reference in :mod:`bcz_lib.video_training`
or :mod:`bcz_lib.video_encoder`: :func:`~bcz_lib.video_training.cosine_language_loss`,
:func:`~bcz_lib.video_encoder.subsample_indices` (exact at test time, checked
for what it must be in training, where draws are random) and
:func:`~bcz_lib.video_encoder.tile_frames`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from bcz_lib.exercises import Grade, grade
from bcz_lib.video_encoder import COLS, FRAMES, subsample_indices, tile_frames
from bcz_lib.video_training import cosine_language_loss


def _tile_cases() -> list[tuple[np.ndarray]]:
    rng = np.random.default_rng(6)
    cases = []
    for h, w in ((2, 3), (4, 4)):
        frames = rng.integers(0, 256, (FRAMES, h, w, 3)).astype(np.uint8)
        frames[:, 0, 0, 0] = np.arange(FRAMES)  # each frame's top-left pixel is its index
        cases.append((frames,))
    return cases


def check_tile(answer: Any) -> Grade:
    """Grade a reader's ``tile_frames(frames) -> image`` (chapter 6 exercise): 20 frames ``(20, H, W, 3)``
    laid out 4 rows x 5 columns, row by row, as one ``(4H, 5W, 3)`` image."""
    name = "tiling 20 frames 4 x 5"
    for (frames,) in _tile_cases():
        _, h, w, _ = frames.shape
        try:
            got = np.asarray(answer(frames.copy()))
        except NotImplementedError:
            return Grade(name, False, "not attempted yet: replace the `raise NotImplementedError` in the stub.")
        except Exception as error:  # noqa: BLE001 - a reader's bug is reported, never raised
            return Grade(name, False, f"your function raised {type(error).__name__}: {error} on 20 frames of "
                                      f"{h} x {w} pixels.")
        want = tile_frames(frames)
        if got.shape != want.shape:
            return Grade(name, False, f"for 20 frames of {h} x {w} px you returned shape {got.shape}, expected "
                                      f"{want.shape} (4 rows of frames, 5 columns). Hint: reshape to (4, 5, H, W, 3) "
                                      f"and bring the frame-row axis next to the pixel-row axis.")
        if not np.array_equal(got, want):
            for i in range(FRAMES):
                r, c = divmod(i, COLS)
                if not np.array_equal(got[r * h:(r + 1) * h, c * w:(c + 1) * w], frames[i]):
                    return Grade(name, False, f"frame {i} should fill grid row {r}, column {c} (pixels "
                                              f"{r * h}-{(r + 1) * h - 1} down, {c * w}-{(c + 1) * w - 1} across) "
                                              f"but does not. Hint: frames go row by row: frame i at row i // 5, "
                                              f"column i % 5 (transpose(0, 2, 1, 3, 4) before the last reshape).")
            return Grade(name, False, "the frames are in place but some pixels differ.")
    return Grade(name, True, "every frame lands in its cell, first top left, last bottom right.")


def check_subsample(answer: Any) -> Grade:
    """Grade a reader's ``subsample_indices(n, k=20, train=False, rng=None)`` (chapter 6 exercise).

    Test time (``train=False``) must equal the reference exactly (a uniform
    frame rate); training draws are random, so they are checked for what they
    must be: ``k`` sorted indices in ``0..n-1`` with the first and the last
    frame, no repeats when the video has at least ``k`` frames, and different
    draws for different generators.
    """
    name = "sub-sampling 20 frames"
    try:
        for n in (20, 57, 200, 7):
            got = np.asarray(answer(n, 20, False, None))
            want = subsample_indices(n, 20, False)
            if got.shape != want.shape or not np.array_equal(got, want):
                return Grade(name, False, f"at test time, for a {n}-frame video you returned {got.tolist()}, expected "
                                          f"{want.tolist()}. Hint: a uniform frame rate is "
                                          f"np.linspace(0, n - 1, k).round().astype(int).")
        draws = []
        for n, seed in ((57, 0), (57, 1), (200, 2), (7, 3)):
            got = np.asarray(answer(n, 20, True, np.random.default_rng(seed)))
            problem = (f"{len(got)} indices, not 20" if got.shape != (20,) else
                       "the first frame (0) is missing" if got[0] != 0 else
                       f"the last frame ({n - 1}) is missing" if got[-1] != n - 1 else
                       "they are not sorted" if np.any(np.diff(got) < 0) else
                       "some lie outside the video" if got.min() < 0 or got.max() > n - 1 else
                       "frames repeat although the video has enough" if n >= 20 and len(np.unique(got)) < 20 else None)
            if problem:
                return Grade(name, False, f"in training, for a {n}-frame video your indices {got.tolist()} are wrong: "
                                          f"{problem}. Hint: 0, then k - 2 sorted random inner frames, then n - 1.")
            draws.append(tuple(got))
        if draws[0] == draws[1]:
            return Grade(name, False, "two training draws with different generators gave the same frames: draw the "
                                      "inner frames with the `rng` you are given.")
    except NotImplementedError:
        return Grade(name, False, "not attempted yet: replace the `raise NotImplementedError` in the stub.")
    except Exception as error:  # noqa: BLE001 - a reader's bug is reported, never raised
        return Grade(name, False, f"your function raised {type(error).__name__}: {error}.")
    return Grade(name, True, "uniform at test time, random in training, first and last frame always kept.")


def _cosine_cases() -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(7)
    v = rng.normal(size=(4, 8))
    unit = v / np.linalg.norm(v, axis=1, keepdims=True)
    other = rng.normal(size=(4, 8))
    other /= np.linalg.norm(other, axis=1, keepdims=True)
    return [(unit, unit.copy()), (unit, -unit), (unit, other), (3.0 * unit, other)]


def check_cosine_loss(answer: Any) -> Grade:
    """Grade a reader's ``cosine_language_loss(video_emb, lang_emb)`` (chapter 6 exercise): the mean over the
    batch of ``1 - cos(v, l)``; 0 for identical directions, 2 for opposite ones."""
    return grade("the cosine language loss", lambda v, lang: float(answer(torch.as_tensor(v, dtype=torch.float32),
                                                                        torch.as_tensor(lang, dtype=torch.float32))),
                 lambda v, lang: float(cosine_language_loss(v, lang)), _cosine_cases(), atol=1e-4,
                 describe=lambda v, lang: f"(a batch of {len(v)} embeddings, norms {np.linalg.norm(v, axis=1).round(2)[:2]}..."
                                          f" and {np.linalg.norm(lang, axis=1).round(2)[:2]}..., mean cosine "
                                          f"{float(np.mean(np.sum(v * lang, 1) / np.linalg.norm(v, axis=1) / np.linalg.norm(lang, axis=1))):.2f})",
                 hint="normalise each row, take the row-wise dot product (the cosine), and average 1 - cosine "
                      "over the batch.")


__all__ = ["check_cosine_loss", "check_subsample", "check_tile"]
