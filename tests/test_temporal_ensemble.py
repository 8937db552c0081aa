"""Temporal ensembling of predicted trajectories (chapter 4; ACT's rule, beyond the paper's step-0 execution)."""

from __future__ import annotations

import numpy as np
import pytest

from bcz_lib.temporal_ensemble import TemporalEnsemble


def _trajectory(t: int) -> np.ndarray:
    """Frame t's trajectory: step k says ``100 * t + k`` in every component (who said what is readable)."""
    return np.repeat((100.0 * t + np.arange(10))[:, None], 7, axis=1)


def test_horizon_one_executes_step_zero_alone() -> None:
    actor = TemporalEnsemble(horizon=1)
    assert [actor(_trajectory(t))[0] for t in range(4)] == [0.0, 100.0, 200.0, 300.0]


def test_each_step_averages_what_every_remembered_trajectory_said_about_it() -> None:
    actor = TemporalEnsemble(horizon=3)
    got = [actor(_trajectory(t))[0] for t in range(5)]
    # at t, the trajectory of frame t - k said 100 (t - k) + k about this step, for k < min(t + 1, 3)
    want = [np.mean([100 * (t - k) + k for k in range(min(t + 1, 3))]) for t in range(5)]
    assert got == pytest.approx(want)
    actor.reset()  # a new episode remembers nothing
    assert actor(_trajectory(7))[0] == 700.0


def test_decay_weighs_recent_predictions_more() -> None:
    flat, steep = TemporalEnsemble(10, decay=0.0), TemporalEnsemble(10, decay=5.0)
    for t in range(10):
        a, b = flat(_trajectory(t))[0], steep(_trajectory(t))[0]
    assert a == pytest.approx(np.mean([100 * (9 - k) + k for k in range(10)]))
    assert abs(b - 900.0) < 1.0 < abs(a - 900.0)  # the newest prediction dominates


def test_bad_horizons_are_refused() -> None:
    with pytest.raises(ValueError, match="horizon must be >= 1"):
        TemporalEnsemble(horizon=0)
    with pytest.raises(ValueError, match="a trajectory of 10 steps cannot feed a horizon of 11"):
        TemporalEnsemble(horizon=11)(_trajectory(0))
