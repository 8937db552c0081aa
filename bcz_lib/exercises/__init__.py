"""Grading a reader's answer to an exercise: the core every chapter's graders share (chapters 0-7).

An exercise in a chapter gives the reader a stub (a function that raises
``NotImplementedError``) and a check call. The reference solution lives in
``bcz_lib`` beside the concept it teaches; :func:`grade` runs the reader's
function and the reference on the same cases and reports, in words, the first
case where they disagree. It never raises, so a chapter keeps running while an
exercise is unsolved; tests assert that the reference passes and the empty stub
fails.

The graders themselves (``check_*`` and the cases they run) live in one module
per chapter, :mod:`bcz_lib.exercises.ch0` to :mod:`bcz_lib.exercises.ch7`; a
chapter imports its own (``from bcz_lib.exercises import ch4 as exercises``).
This package imports none of them, and no topic module imports this package.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Grade:
    """The outcome of grading one exercise."""

    exercise: str
    passed: bool
    message: str

    def __str__(self) -> str:
        return f"[{'PASS' if self.passed else 'not yet'}] {self.exercise}: {self.message}"

    def _repr_markdown_(self) -> str:
        mark = "✅" if self.passed else "❌"
        return f"{mark} **{self.exercise}**: {self.message}"


def _same(a: Any, b: Any, atol: float) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k], atol) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y, atol) for x, y in zip(a, b))
    try:
        aa, bb = np.asarray(a), np.asarray(b)
        if aa.dtype.kind in "biuf" and bb.dtype.kind in "biuf":
            return aa.shape == bb.shape and bool(np.allclose(aa, bb, atol=atol, rtol=0))
    except (TypeError, ValueError):
        pass
    return bool(a == b)


def grade(
    exercise: str,
    answer: Callable[..., Any],
    reference: Callable[..., Any],
    cases: Iterable[Sequence[Any]],
    *,
    atol: float = 1e-6,
    hint: str = "",
    describe: Callable[..., str] | None = None,
) -> Grade:
    """Compare ``answer(*case)`` with ``reference(*case)`` on every case.

    ``describe(*case)`` words a case for the message (default: its ``repr``).
    """
    for case in cases:
        args = tuple(case)
        shown = describe(*args) if describe else repr(args)
        expected = reference(*args)
        try:
            got = answer(*args)
        except NotImplementedError:
            return Grade(exercise, False, "not attempted yet: replace the `raise NotImplementedError` in the stub.")
        except Exception as error:  # a reader's bug is reported, never raised
            return Grade(exercise, False, f"your function raised {type(error).__name__}: {error} on input {shown}.")
        if not _same(got, expected, atol):
            message = f"on input {shown} you returned {got!r}, expected {expected!r}."
            return Grade(exercise, False, message + (f" Hint: {hint}" if hint else ""))
    return Grade(exercise, True, "all cases agree with the reference.")
