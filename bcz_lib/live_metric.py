"""The live metric: intervention rate and autonomous success of a deployed policy (chapter 5; paper §4).

Shared autonomy measures the deployed policy for free (§4, "Shared Autonomy
Evaluation", fig:success-vs-autonomy): the number of take-overs per episode,
the *intervention rate*, estimates how good the policy is while the data is
being collected. :func:`summarize` gives the paper's two numbers over a set of
episodes -- intervention rate (interventions per episode) and *autonomous
success* (successful episodes that needed no intervention), each with the std
of its mean -- and :func:`intervention_success_correlation` is Pearson's r
between the two over the evaluated policies (:func:`iteration_points` reads
them from an HG-DAgger run's ``iterations.json``, :mod:`bcz_lib.dagger`).
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class AutonomySummary:
    """The paper's shared-autonomy numbers over a set of episodes (§4, fig:success-vs-autonomy)."""

    episodes: int
    interventions: int
    intervention_rate: float  # interventions per episode
    intervention_rate_std: float  # std of that mean
    autonomous_success: float  # fraction of episodes that succeeded with no intervention
    autonomous_success_std: float
    success: float  # fraction that succeeded, with the supervisor's help
    success_std: float
    takeover_reasons: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def summarize(outcomes: Iterable[tuple[bool, int]], reasons: Iterable[str] = ()) -> AutonomySummary:
    """:class:`AutonomySummary` of ``(success, interventions)`` pairs (and the take-over reasons seen)."""
    from bcz_lib.stats import success_rate

    pairs = [(bool(s), int(n)) for s, n in outcomes]
    if not pairs:
        raise ValueError("summarize needs at least one episode")
    counts = np.array([n for _, n in pairs], float)
    rate_std = float(counts.std(ddof=1) / np.sqrt(len(counts))) if len(counts) > 1 else 0.0
    auto, auto_std = success_rate([s and n == 0 for s, n in pairs])
    helped, helped_std = success_rate([s for s, _ in pairs])
    return AutonomySummary(len(pairs), int(counts.sum()), float(counts.mean()), rate_std, auto, auto_std, helped,
                           helped_std, dict(sorted(Counter(reasons).items())))


def intervention_success_correlation(intervention_rates: Sequence[float], success_rates: Sequence[float]) -> float:
    """Pearson's r between intervention rate and success rate over evaluated policies (§4; fig:success-vs-autonomy).

    One point per policy (e.g. per HG-DAgger iteration). The paper finds a
    clear negative correlation. Raises ``ValueError`` for fewer than 3 points
    (two points always lie on a line: r = +-1 says nothing) or when either
    series is constant (r undefined).
    """
    x = np.asarray(intervention_rates, float).ravel()
    y = np.asarray(success_rates, float).ravel()
    if x.shape != y.shape:
        raise ValueError(f"need one success rate per intervention rate, got {x.size} and {y.size}")
    if x.size < 3:
        raise ValueError(f"the correlation needs at least 3 evaluated policies, got {x.size}: with 2 points r is "
                         f"always +-1. Run more HG-DAgger iterations (bcz dagger --iterations N) first.")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("intervention and success rates must be finite numbers")
    if np.ptp(x) <= 1e-12 or np.ptp(y) <= 1e-12:
        raise ValueError("one of the series is constant: the correlation is undefined")
    dx, dy = x - x.mean(), y - y.mean()
    denom = float(np.sqrt((dx * dx).sum() * (dy * dy).sum()))
    return float((dx * dy).sum() / denom)


def iteration_points(doc: dict[str, Any] | str | os.PathLike, *,
                     per_task: bool = False) -> tuple[list[float], list[float]]:
    """(intervention rates, autonomous success rates) of the deployed policies in an ``iterations.json``.

    One point per iteration, or with ``per_task`` one per (iteration, task):
    a weak policy's overall autonomous success is often 0 in every iteration
    (no correlation can be computed), while its tasks differ.
    """
    if not isinstance(doc, dict):
        doc = json.loads(Path(doc).read_text())
    rows = doc.get("iterations", [])
    if per_task:
        cells = [t for r in rows for t in r.get("per_task", {}).values()]
        return [float(c["intervention_rate"]) for c in cells], [float(c["autonomous_success"]) for c in cells]
    return [float(r["intervention_rate"]) for r in rows], [float(r["autonomous_success"]) for r in rows]


__all__ = ["AutonomySummary", "intervention_success_correlation", "iteration_points", "summarize"]
