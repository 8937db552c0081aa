"""Temporal ensembling: execute what the last few predicted trajectories agree on (chapter 4; beyond the paper).

BC-Z's policy predicts the current action and the nine after it (paper §5.3). The
paper executes only the first; the other nine are an auxiliary target that shapes
the features. But a trajectory predicted ``k`` steps ago also said what to do
*now*: its step ``k``. :class:`TemporalEnsemble` keeps the last ``horizon``
predicted trajectories and executes the weighted mean of their opinions about the
current step,

    a_t = sum_k w_k * traj_{t-k}[k] / sum_k w_k,      w_k = exp(-decay * k),

the "temporal ensembling" of ACT (Zhao et al., 2023). One prediction of a policy
trained on 40 demonstrations is about a centimetre off, and off differently from
one step to the next; the mean of ten is steadier, so the fingers come down
where the bottle is instead of knocking it over (chapter 4 measures both, on the
same checkpoint and the same 50 layouts).

    ensemble = TemporalEnsemble()                            # one per episode
    action = ensemble(policy.predict(obs["image"][None], z)[0])  # (7,), gripper closure averaged in [0, 1]

It takes trajectories, not images, so that a batched evaluator
(:func:`bcz_lib.evaluate.evaluate_policy`) can predict for many environments in one
forward pass and keep one ensemble per episode.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class TemporalEnsemble:
    """One episode's memory: the executed step is the mean over the last ``horizon`` predicted trajectories.

    Call it with each frame's predicted ``(L, 7)`` trajectory (step 0 = now), in order;
    ``horizon`` is at most ``L``; ``horizon=1`` executes step 0 alone (the paper's rule).
    ``decay`` > 0 trusts recent predictions more, < 0 older ones, 0 weighs all alike.
    """

    def __init__(self, horizon: int = 10, decay: float = 0.0) -> None:
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1 (1 executes step 0 alone), got {horizon}")
        self.horizon, self.decay = horizon, decay
        self._history: deque[np.ndarray] = deque(maxlen=horizon)

    def reset(self) -> None:
        """Forget the previous episode's predictions."""
        self._history.clear()

    def __call__(self, trajectory: np.ndarray) -> np.ndarray:
        """The executed ``(7,)`` action for the frame ``trajectory`` was predicted from (float64; the gripper
        is the mean closure)."""
        trajectory = np.asarray(trajectory, np.float64)
        if len(trajectory) < self.horizon:
            raise ValueError(f"a trajectory of {len(trajectory)} steps cannot feed a horizon of {self.horizon}")
        self._history.appendleft(trajectory)  # index = age in steps
        opinions = np.array([t[age] for age, t in enumerate(self._history)])
        weights = np.exp(-self.decay * np.arange(len(opinions)))
        return weights @ opinions / weights.sum()


__all__ = ["TemporalEnsemble"]
