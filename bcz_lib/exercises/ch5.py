"""Chapter 5's exercise graders: a gating rule, and the intervention rate of its flags (paper §4, §6.3, App. K).

Exercise 5.1 grades a reader's ``should_intervene(recent)`` on recorded
situations (:func:`gating_cases`) whose truth is known: was the policy
failing? Exercise 5.2 grades a reader's ``intervention_stats(flags, failing)``
against :func:`bcz_lib.gate.intervention_stats` on the flags of two rules
replayed offline (:func:`bcz_lib.gate.replay_gate`) over synthetic recorded
episodes (:func:`recorded_episodes`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from bcz_lib.gate import Situation, intervention_stats, replay_gate, should_intervene, step_fault
from bcz_lib.exercises import Grade, grade


def _move(direction_deg: float, length: float) -> np.ndarray:
    a = math.radians(direction_deg)
    return np.array([length * math.cos(a), length * math.sin(a), 0.0])


def _stream(n: int, *, policy_deg: float | Sequence[float] = 0.0, policy_len: float = 0.03, plan_len: float = 0.03,
            moved: float | Sequence[float] = 0.025, policy_grip: float = 0.3, expert_grip: float = 0.3,
            dropped_last: bool = False, out_last: bool = False, phase: str = "approach",
            note: str = "") -> list[Situation]:
    """``n`` synthetic situations: the plan heads along +x at ``plan_len`` per step."""
    degs = [policy_deg] * n if np.isscalar(policy_deg) else list(policy_deg)  # type: ignore[arg-type]
    moves = [moved] * n if np.isscalar(moved) else list(moved)  # type: ignore[arg-type]
    return [Situation(_move(degs[i], policy_len), _move(0.0, plan_len), policy_grip, expert_grip, float(moves[i]),
                      dropped_last and i == n - 1, out_last and i == n - 1, phase, note) for i in range(n)]


def gating_cases() -> list[tuple[list[Situation], bool]]:
    """The chapter's recorded situations with the truth: was the policy failing? (exercise 5.1).

    Each case is the last six steps of the policy driving. Every case is far
    from any sensible threshold: a rule that catches the three failure kinds
    and the two imminent failures, and is patient for a moment, gets them all.
    """
    return [
        (_stream(6, policy_deg=[10, -12, 8, -5, 15, 0], note="following the plan with some wobble"), False),
        (_stream(6, policy_deg=[0, 0, 130, 125, 140, 135], note="heading 130 deg away from the plan for 4 steps"), True),
        (_stream(6, policy_deg=[0, 0, 0, 95, 100, 0], note="two steps off course, then back on the plan"), False),
        (_stream(6, policy_len=0.0005, moved=0.0004, note="the plan moves 3 cm a step, the arm 0.4 mm: stalled"), True),
        (_stream(6, policy_len=0.0, plan_len=0.0, moved=0.0, note="the expert itself pauses; the arm is still"), False),
        (_stream(6, policy_deg=0, dropped_last=True, phase="carry",
                 note="the carried object slips out of the open hand in mid-air"), True),
        (_stream(6, policy_deg=0, out_last=True, phase="push",
                 note="the object is being pushed off the reachable table"), True),
        (_stream(6, policy_len=0.0, plan_len=0.0, moved=0.0, policy_grip=0.0, expert_grip=1.0, phase="close",
                 note="the plan closes the fingers on the object, the policy keeps them open"), True),
        (_stream(6, policy_len=0.0, plan_len=0.0, moved=0.0, policy_grip=0.95, expert_grip=1.0, phase="close",
                 note="closing the fingers together with the plan"), False),
        (_stream(6, policy_len=0.001, plan_len=0.002, moved=0.001, phase="descend",
                 note="the last millimetres of a careful descent"), False),
        (_stream(6, policy_deg=[0, 0, 0, 0, 0, 170], note="one step reversed (not yet a pattern)"), False),
        (_stream(6, policy_deg=[100, 110, 100, 105, 100, 110], policy_len=0.04,
                 note="fast and confident, at right angles to the plan"), True),
    ]


def check_gating_rule(answer: Callable[[Sequence[Situation]], bool]) -> Grade:
    """Grade a reader's ``should_intervene(recent) -> bool`` on :func:`gating_cases` (exercise 5.1).

    The reference is the truth of each recorded case (the library's
    :func:`~bcz_lib.gate.should_intervene` agrees with all of them): intervene exactly when
    the policy was failing.
    """
    cases = gating_cases()
    truth = {id(situations): label for situations, label in cases}
    return grade("a gating rule", lambda recent: bool(answer(recent)), lambda recent: truth[id(recent)],
                 [(situations,) for situations, _ in cases], describe=lambda recent: repr(recent[-1].note),
                 hint="judge each step against the expert's plan (direction, progress, gripper), take over after a few "
                      "consecutive wrong steps -- or at once when the object is dropped or leaves the reachable table.")


def recorded_episodes(seed: int = 5) -> list[tuple[list[Situation], np.ndarray]]:
    """Synthetic recorded episodes (situation streams) with per-step truth labels (exercise 5.2).

    Each mixes good stretches, hesitations, a stall, a wrong turn and short
    wobbles, in a seeded order, with the expert's phase advancing as it would.
    """
    rng = np.random.default_rng(seed)
    pieces = {
        "good": lambda: (_stream(8, policy_deg=list(rng.normal(0, 12, 8))), False),
        "pause": lambda: (_stream(4, policy_len=0.0, plan_len=0.0, moved=0.0), False),
        "wobble": lambda: (_stream(3, policy_deg=[0, 100, 0]), False),
        "stall": lambda: (_stream(7, policy_len=0.0005, moved=0.0004), True),
        "turn": lambda: (_stream(7, policy_deg=[120] * 7), True),
    }
    episodes = []
    phases = ("approach", "descend", "close", "lift", "carry", "lower")
    for _ in range(4):
        stream, truth = [], []
        for j, name in enumerate(rng.choice(list(pieces), size=7)):
            part, failing = pieces[str(name)]()
            phase = phases[min(j, len(phases) - 1)]
            stream += [replace(s, phase=phase) for s in part]
            truth += [failing] * len(part)
        episodes.append((stream, np.asarray(truth, bool)))
    return episodes


def twitchy(recent: Sequence[Situation]) -> bool:
    """A rule without patience: any single wrong step triggers it (many false alarms)."""
    return bool(recent) and step_fault(recent[-1]) is not None


def check_intervention_stats(answer: Callable[[Sequence[np.ndarray], Sequence[np.ndarray]], tuple[float, int]]) -> Grade:
    """Grade a reader's ``intervention_stats(flags, failing) -> (rate, false_alarms)`` (exercise 5.2).

    Cases: the library's rule and an impatient one replayed
    (:func:`replay_gate`) over :func:`recorded_episodes`.
    """
    episodes = recorded_episodes()
    truth = [t for _, t in episodes]
    cases = []
    for name, rule in (("the library's rule", should_intervene), ("an impatient rule", twitchy)):
        flags = [replay_gate(stream, rule) for stream, _ in episodes]
        cases.append((flags, truth, name))
    return grade("intervention rate and false alarms", lambda f, t, _name: tuple(answer(f, t)),
                 lambda f, t, _name: intervention_stats(f, t), cases, describe=lambda f, t, name: f"{name}'s flags",
                 hint="a take-over is a run of consecutive True flags (count the runs, not the steps); a false alarm "
                      "is a run whose first step is labelled not failing; the rate is take-overs per episode.")


__all__ = ["check_gating_rule", "check_intervention_stats", "gating_cases", "recorded_episodes", "twitchy"]
