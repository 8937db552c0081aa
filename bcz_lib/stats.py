"""Success rates with the standard deviation of the mean (chapters 0 and 7; paper §6).

The paper reports every success rate as ``mean (std)``, where the number in
parentheses is one standard deviation of the estimated mean over N evaluation
episodes: for a rate p from N Bernoulli trials, ``sqrt(p (1 - p) / N)``. For
example 83% (6.8) is what 25 successes out of 30 episodes give.

Where a rate sits near 0 or 1, or rests on few trials (chapters 4-6: single-task
success, video accuracies), :func:`wilson_interval` gives a 95% interval that stays inside
[0, 1] and is not zero-width at 0 successes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def success_rate(outcomes: Sequence[bool] | np.ndarray) -> tuple[float, float]:
    """Mean success and the standard deviation of that mean, both in [0, 1].

    ``outcomes`` holds one boolean per episode. Raises ``ValueError`` on an empty
    sequence (a rate of nothing is undefined, not zero).
    """
    values = np.asarray(outcomes, dtype=float).ravel()
    if values.size == 0:
        raise ValueError("success_rate needs at least one episode outcome; got none.")
    if not np.all((values == 0) | (values == 1)):
        raise ValueError("success_rate expects booleans (one per episode), got other values.")
    p = float(values.mean())
    return p, float(np.sqrt(p * (1.0 - p) / values.size))


def format_rate(mean: float, std: float | None) -> str:
    """The paper's way of writing a rate: ``'83% (6.8)'``; ``'83%'`` where the paper gives no std (``None``)."""
    return f"{100 * mean:.0f}%" if std is None else f"{100 * mean:.0f}% ({100 * std:.1f})"


def episodes_behind(mean: float, std: float) -> int:
    """How many episodes a reported ``mean (std)`` implies: ``N = p (1 - p) / std**2``.

    Undefined at p = 0 or 1 (the std is then 0 whatever N is): raises ``ValueError``.
    """
    if not (0.0 < mean < 1.0) or std <= 0.0:
        raise ValueError("episodes_behind needs 0 < mean < 1 and std > 0 (at 0% or 100% the std says nothing about N).")
    return int(round(mean * (1.0 - mean) / std**2))


def two_proportion_p_value(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided p-value that two success rates ``k1/n1`` and ``k2/n2`` are equal (chapter 7).

    The pooled two-proportion z-test: ``z = (p1 - p2) / sqrt(p (1 - p) (1/n1 + 1/n2))``
    with the pooled rate ``p = (k1 + k2) / (n1 + n2)``; p-value ``erfc(|z| / sqrt 2)``.
    When both policies always fail (or always succeed) the rates are equal and the
    p-value is 1. Raises ``ValueError`` for ``n < 1`` or ``k`` outside ``0..n``.
    """
    import math

    for k, n in ((k1, n1), (k2, n2)):
        if int(n) != n or n < 1 or int(k) != k or not 0 <= k <= n:
            raise ValueError(f"need integers 0 <= k <= n and n >= 1, got k={k!r}, n={n!r}")
    p = (k1 + k2) / (n1 + n2)
    if p in (0.0, 1.0):
        return 1.0
    z = (k1 / n1 - k2 / n2) / math.sqrt(p * (1 - p) * (1 / n1 + 1 / n2))
    return float(math.erfc(abs(z) / math.sqrt(2)))


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95% for ``z = 1.96``), as ``(low, high)`` in [0, 1].

    ``(p + z²/2n ± z sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)`` with ``p = successes / n``.
    At 0/10 it is (0, 0.278), not the degenerate (0, 0) that ``p ± z·std``
    gives: ten failures do not prove a rate of zero. Raises ``ValueError`` for
    ``n < 1`` or ``successes`` outside ``0..n``.
    """
    if int(n) != n or n < 1:
        raise ValueError(f"wilson_interval needs n >= 1 episodes, got {n!r}")
    if int(successes) != successes or not 0 <= successes <= n:
        raise ValueError(f"successes must be an integer in 0..{n}, got {successes!r}")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # at p = 0 or 1 the bound is exactly 0 or 1 (avoid -1e-17 from rounding)
    return (0.0 if successes == 0 else max(0.0, centre - half), 1.0 if successes == n else min(1.0, centre + half))


def policies_differ(k1: int, n1: int, k2: int, n2: int, alpha: float = 0.05) -> bool:
    """True when the two success rates differ at level ``alpha`` (:func:`two_proportion_p_value`; chapter 7)."""
    return two_proportion_p_value(k1, n1, k2, n2) < alpha
