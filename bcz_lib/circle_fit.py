"""How far a path winds around a circle fitted to it (chapter 1; paper App. B, the circle tasks).

"Move the arm in a circular motion" and "drag the ceramic bowl in a circle"
succeed when the hand's (or the bowl's) path on the table is a nearly closed
circle. :class:`CircleFit` follows such a path sample by sample. For each
recent part of the path (every suffix, on a grid of at most
``max_candidates`` starts) it fits a circle by least squares (Kasa's algebraic
fit, whose normal equations are running prefix sums) and measures the winding
angle of that part about the fitted centre; it reports the part that winds
most among those that are circular (``max |distance - radius| / radius`` below
``max_residual``) and not too small (mean radius above ``min_radius``).

Why not the winding about the running centroid of the path: the centroid of
an arc lies towards the arc's middle, so a 200 deg arc winds ~250 deg about
it (over 300 deg when the arm starts at the circle's centre); and why
suffixes: the straight approach to the circle would bias a single fit.

Steps sweeping more than ``max_turn_step`` (a jump across the centre) and
samples within 1 cm of the centre are skipped; nearly straight paths (fitted
radius over 1 m) wind 0. The fits are recomputed, vectorised, only when a new
sample arrives (about 0.1 ms with a few hundred samples). The thresholds, with
their reasons, are the success detector's (:class:`bcz_lib.success.CircleDetector`).
"""

from __future__ import annotations

import math

import numpy as np


class CircleFit:
    """The best circular suffix of a 2-D path so far: its ``winding`` (radians, signed), ``radius``,
    ``residual`` and ``centre``; ``n`` samples, the ``last`` one."""

    MIN_SAMPLE_RADIUS = 0.01
    MAX_FIT_RADIUS = 1.0
    MIN_SUFFIX = 6

    def __init__(self, *, min_radius: float, max_residual: float, max_turn_step: float, max_candidates: int) -> None:
        self.min_radius = min_radius
        self.max_residual = max_residual
        self.max_turn_step = max_turn_step
        self.max_candidates = max_candidates
        self._samples = np.zeros((256, 2))
        self._ata = np.zeros((257, 3, 3))  # prefix sums: rows [x, y, 1], rhs -(x^2 + y^2)
        self._atb = np.zeros((257, 3))
        self.n = 0
        self.centre = np.zeros(2)
        self.winding = 0.0
        self.radius = 0.0
        self.residual = float("inf")

    @property
    def last(self) -> np.ndarray:
        """The latest sample (only once there is one)."""
        return self._samples[self.n - 1]

    def add(self, p: np.ndarray) -> None:
        """Append the sample ``p`` (xy) and re-measure the path."""
        if self.n == len(self._samples):
            grow = len(self._samples)
            self._samples = np.concatenate([self._samples, np.zeros((grow, 2))])
            self._ata = np.concatenate([self._ata, np.zeros((grow, 3, 3))])
            self._atb = np.concatenate([self._atb, np.zeros((grow, 3))])
        row = np.array([p[0], p[1], 1.0])
        self._samples[self.n] = p
        self._ata[self.n + 1] = self._ata[self.n] + np.outer(row, row)
        self._atb[self.n + 1] = self._atb[self.n] - row * float(p @ p)
        self.n += 1
        self._measure()

    def _measure(self) -> None:
        n = self.n
        if n < self.MIN_SUFFIX:
            return
        last_start = n - self.MIN_SUFFIX
        stride = max(1, math.ceil((last_start + 1) / self.max_candidates))
        starts = np.arange(0, last_start + 1, stride)
        ata = self._ata[n] - self._ata[starts]
        atb = self._atb[n] - self._atb[starts]
        det = np.linalg.det(ata)
        scale = np.abs(ata).max(axis=(1, 2)) ** 3
        ok = np.abs(det) > 1e-12 * scale
        ata[~ok] = np.eye(3)
        sol = np.linalg.solve(ata, atb[..., None])[..., 0]
        centres = -sol[:, :2] / 2.0
        fit_r = np.sqrt(np.maximum((centres**2).sum(axis=1) - sol[:, 2], 0.0))
        ok &= (fit_r > 0) & (fit_r < self.MAX_FIT_RADIUS)
        samples = self._samples[:n]
        rel = samples[None, :, :] - centres[:, None, :]  # (candidates, samples, 2)
        dist = np.hypot(rel[..., 0], rel[..., 1])
        member = np.arange(n)[None, :] >= starts[:, None]
        count = member.sum(axis=1)
        mean_r = (dist * member).sum(axis=1) / count
        residual = (np.abs(dist - fit_r[:, None]) * member).max(axis=1) / np.maximum(fit_r, 1e-9)
        angles = np.arctan2(rel[..., 1], rel[..., 0])
        sweep = (np.diff(angles, axis=1) + np.pi) % (2.0 * np.pi) - np.pi
        valid = member[:, :-1] & (dist[:, :-1] > self.MIN_SAMPLE_RADIUS) & (dist[:, 1:] > self.MIN_SAMPLE_RADIUS)
        valid &= np.abs(sweep) < self.max_turn_step
        winding = (sweep * valid).sum(axis=1)
        good = ok & (mean_r > self.min_radius) & (residual < self.max_residual)
        if not good.any():
            self.winding, self.radius, self.residual = 0.0, 0.0, float("inf")
            return
        best = int(np.argmax(np.where(good, np.abs(winding), -1.0)))
        self.winding = float(winding[best])
        self.radius = float(mean_r[best])
        self.residual = float(residual[best])
        self.centre = centres[best].copy()


__all__ = ["CircleFit"]
