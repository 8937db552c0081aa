"""Chapter 0's exercise graders: a success rate and the std of its mean (paper §6).

Exercise 0.1 grades a reader's ``success_rate``, exercise 0.2 their
``episodes_behind``; the references are :func:`bcz_lib.stats.success_rate`
and :func:`bcz_lib.stats.episodes_behind`.
"""

from __future__ import annotations

from bcz_lib.exercises import Grade, grade
from bcz_lib.stats import episodes_behind, success_rate

_RATE_CASES = [
    ([True, False, True, True],),
    ([False] * 5,),
    ([True] * 3,),
    ([True] * 25 + [False] * 5,),
    ([True, False] * 10,),
]
_EPISODE_CASES = [(0.83, 0.068), (0.45, 0.053), (0.5, 0.158), (0.3, 0.145)]


def check_success_rate(answer) -> Grade:  # noqa: ANN001 - any callable
    """Grade a reader's ``success_rate(outcomes) -> (mean, std_of_mean)`` (ch 0 exercise 1)."""
    return grade(
        "success rate with std of the mean", answer, success_rate, _RATE_CASES, atol=1e-9,
        hint="the std of a mean of N Bernoulli trials is sqrt(p (1 - p) / N), not the std of the outcomes.",
    )


def check_episodes_behind(answer) -> Grade:  # noqa: ANN001 - any callable
    """Grade a reader's ``episodes_behind(mean, std) -> int`` (ch 0 exercise 2)."""
    return grade(
        "episodes behind a reported rate", answer, episodes_behind, _EPISODE_CASES,
        hint="solve std = sqrt(p (1 - p) / N) for N and round to the nearest integer.",
    )


__all__ = ["check_episodes_behind", "check_success_rate"]
