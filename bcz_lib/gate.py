"""The gating rule: when the supervisor takes over and when it hands back (chapter 5; paper §4, App. A).

In BC-Z's shared autonomy (§4, "Shared Autonomy Data Collection") a person
watches the policy drive and, holding the clutch (the "override" switch of
App. A), takes full control whenever the policy is about to fail, then lets
go. Here that judgement is a rule: pure functions of what the supervisor sees
at each 10 Hz step, a :class:`Situation`. The supervisor
(:mod:`bcz_lib.supervisor`) consults the scripted expert's own plan
(:mod:`bcz_lib.experts`) from the current state and judges a step *wrong* when

(a) **off course**: the policy's commanded translation points more than
    ``max_angle_deg`` away from the expert's planned one (both moving);
(b) **no progress**: the expert plans to move but the grip point moved less
    than ``min_progress`` during the last step (stalled, or far too slow);
(c) **wrong gripper**: the policy's gripper command differs from the plan's
    by more than ``max_grip_gap`` (closing in mid-air, not closing on the object).

and, judged on the plan alone,

(d) **no progress on the plan**: the plan's phase (its sub-goal: approach,
    lift, ...) has not changed for more than ``max_phase_steps`` steps (off at
    0). A policy that hovers near the object, or grasps and loses it again and
    again, moves roughly the right way at every step and so never faults (a)-(c)
    for long, yet never gets anywhere (chapter 5's gate audit: such episodes
    were most of what the step rules missed).

It takes over (:func:`should_intervene`) after ``patience`` consecutive wrong
steps, on (d), or at once on an **imminent failure**: the carried object was let go in
mid-air away from its target (``dropped``), or a task object is being pushed
off the reachable table (``out_of_reach``). It hands back
(:func:`should_hand_back`) once the expert has driven at least
``hand_back_after`` steps *and* reached a sub-goal (its state machine left the
phase it was in at the take-over: e.g. approach -> descend), or after
``max_control`` steps in any case -- "back on track". Trust backs off: the
n-th take-over of an episode holds ``trust_backoff ** (n - 1)`` times as long
(a person gives a policy that keeps failing less rope), so even an untrained
policy's episodes are finished by the expert.

**Offline replay** (:func:`replay_gate`, :func:`intervention_stats`): a gating
rule replayed over a recorded stream of situations, and the intervention rate
and false alarms of its flags (the references of the chapter's exercises,
graded in :mod:`bcz_lib.exercises.ch5`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Situation:
    """What the supervisor sees at one 10 Hz step while the policy drives (pure data).

    ``policy_move`` / ``expert_move``: the translation (metres, world frame)
    the policy commands and the expert plans from the same state;
    ``policy_grip`` / ``expert_grip``: their gripper commands (0 open .. 1
    closed); ``moved``: how far the grip point actually moved during the
    previous step (NaN at the first step); ``dropped``: the carried object was
    let go in mid-air, away from the target; ``out_of_reach``: a task object is
    leaving the reachable table; ``phase``: the expert's current sub-goal (its
    state-machine phase); ``note``: words for exercise messages.
    """

    policy_move: np.ndarray
    expert_move: np.ndarray
    policy_grip: float = 0.0
    expert_grip: float = 0.0
    moved: float = float("nan")
    dropped: bool = False
    out_of_reach: bool = False
    phase: str = ""
    note: str = ""


@dataclass(frozen=True)
class GatingRule:
    """The thresholds of the supervisor's take-over and hand-back rule (see the module docstring).

    Distances in metres, per 10 Hz step (the per-step limit is 5 cm).
    """

    max_angle_deg: float = 60.0  # (a) off course: angle between the policy's and the plan's translation
    min_planned_move: float = 0.005  # steps where the plan moves less than this are not judged by (a), (b)
    min_policy_move: float = 0.001  # (a) needs the policy to move at least this (else (b) judges it)
    min_progress: float = 0.002  # (b) no progress: the grip point moved less than this in the last step
    max_grip_gap: float = 0.6  # (c) wrong gripper: |policy closure - planned closure| above this
    patience: int = 4  # consecutive wrong steps before taking over (0.4 s, a person's reaction)
    hand_back_after: int = 10  # the expert drives at least this many steps ...
    max_control: int = 60  # ... and hands back on a sub-goal reached, or after this many anyway
    trust_backoff: float = 2.0  # each further take-over in an episode multiplies both by this
    max_phase_steps: int = 0  # (d) no progress: the plan's phase unchanged for more than this many steps (0: off)

    def __post_init__(self) -> None:
        if int(self.patience) < 1 or int(self.hand_back_after) < 1 or int(self.max_control) < int(self.hand_back_after):
            raise ValueError(f"need patience >= 1 and 1 <= hand_back_after <= max_control, got {self}")
        if int(self.max_phase_steps) < 0:
            raise ValueError(f"max_phase_steps must be >= 0 (0 = off), got {self.max_phase_steps}")
        if float(self.trust_backoff) < 1.0:
            raise ValueError(f"trust_backoff must be >= 1 (1 = the same hold every time), got {self.trust_backoff}")


DEFAULT_RULE = GatingRule()
#: The rule of HG-DAgger with the oracle as supervisor (chapter 5's gate audit): judged against the oracle's
#: label, lenient per step (90 degrees, 1.5 s of consecutive faults) and strict on progress (5 s in one phase).
ORACLE_RULE = GatingRule(max_angle_deg=90.0, patience=15, max_phase_steps=50)


def _norm(v: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(v, float)))


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two 3-vectors in degrees (0 when either is zero)."""
    na, nb = _norm(a), _norm(b)
    if na == 0.0 or nb == 0.0:
        return 0.0
    c = float(np.dot(np.asarray(a, float), np.asarray(b, float))) / (na * nb)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def off_course(s: Situation, rule: GatingRule = DEFAULT_RULE) -> bool:
    """(a) Both move, and the policy's translation points more than ``max_angle_deg`` from the plan's."""
    if _norm(s.expert_move) < rule.min_planned_move or _norm(s.policy_move) < rule.min_policy_move:
        return False
    return angle_deg(s.policy_move, s.expert_move) > rule.max_angle_deg


def stalled(s: Situation, rule: GatingRule = DEFAULT_RULE) -> bool:
    """(b) The plan moves, but the grip point moved less than ``min_progress`` in the last step."""
    return _norm(s.expert_move) >= rule.min_planned_move and bool(s.moved < rule.min_progress)


def wrong_grip(s: Situation, rule: GatingRule = DEFAULT_RULE) -> bool:
    """(c) The policy's gripper command is more than ``max_grip_gap`` from the plan's."""
    return abs(float(s.policy_grip) - float(s.expert_grip)) > rule.max_grip_gap


def imminent_failure(s: Situation) -> str | None:
    """``"dropped"`` or ``"out-of-reach"`` when the episode is about to be lost, else ``None``."""
    if s.dropped:
        return "dropped"
    if s.out_of_reach:
        return "out-of-reach"
    return None


def step_fault(s: Situation, rule: GatingRule = DEFAULT_RULE) -> str | None:
    """Why the step is judged wrong (``"off-course"``, ``"stalled"``, ``"wrong-grip"``), or ``None``."""
    if off_course(s, rule):
        return "off-course"
    if stalled(s, rule):
        return "stalled"
    if wrong_grip(s, rule):
        return "wrong-grip"
    return None


def phase_steps(recent: Sequence[Situation]) -> int:
    """How many of the last situations, counting back from the newest, share its plan phase."""
    recent = list(recent)
    if not recent:
        return 0
    n = 0
    for s in reversed(recent):
        if s.phase != recent[-1].phase:
            break
        n += 1
    return n


def intervention_reason(recent: Sequence[Situation], rule: GatingRule = DEFAULT_RULE) -> str | None:
    """Why the supervisor takes over now, or ``None``: an imminent failure at the last step, no progress
    on the plan (d), or ``patience`` consecutive wrong steps (the reason of the most recent one)."""
    if not recent:
        return None
    urgent = imminent_failure(recent[-1])
    if urgent:
        return urgent
    if rule.max_phase_steps and recent[-1].phase and phase_steps(recent) > rule.max_phase_steps:
        return "no-progress"
    last = list(recent)[-int(rule.patience):]
    if len(last) < rule.patience:
        return None
    faults = [step_fault(s, rule) for s in last]
    return faults[-1] if all(faults) else None


def should_intervene(recent: Sequence[Situation], rule: GatingRule = DEFAULT_RULE) -> bool:
    """The take-over rule: True when the supervisor should grab the clutch now (see the module docstring).

    ``recent``: the situations since the policy last took (or was given back)
    control, oldest first.
    """
    return intervention_reason(recent, rule) is not None


def should_hand_back(control_steps: int, phase_at_takeover: str, phase_now: str,
                     rule: GatingRule = DEFAULT_RULE, takeover: int = 1) -> bool:
    """The hand-back rule: the expert drove ``hand_back_after`` steps and reached a sub-goal, or ``max_control``.

    ``takeover``: which take-over of the episode this is (1 = the first);
    the n-th holds ``trust_backoff ** (n - 1)`` times longer, so a policy that
    fails again and again is given back less and less of the episode.
    """
    scale = float(rule.trust_backoff) ** max(int(takeover) - 1, 0)
    if control_steps >= rule.max_control * scale:
        return True
    return control_steps >= rule.hand_back_after * scale and phase_now != phase_at_takeover


def replay_gate(stream: Sequence[Situation], decide: Callable[[Sequence[Situation]], bool],
                rule: GatingRule = DEFAULT_RULE) -> np.ndarray:
    """Per-step intervention flags of a gating rule replayed over a recorded stream (offline, exercise 5.2).

    ``decide(recent)`` is asked at every step the policy drives; a take-over
    keeps the expert at the clutch until :func:`should_hand_back` (the phase
    changes are the stream's). Offline replay cannot know how a take-over
    would have changed what followed: it is a first estimate, the rollouts of
    :func:`run_shared_autonomy` are the real measurement.
    """
    flags = np.zeros(len(stream), bool)
    recent: list[Situation] = []
    control, start_phase, takeovers = 0, "", 0
    for t, s in enumerate(stream):
        if control:  # the expert has driven `control` steps
            if not should_hand_back(control, start_phase, s.phase, rule, takeovers):
                flags[t], control = True, control + 1
                continue
            control, recent = 0, []
        recent.append(s)
        if decide(recent):
            flags[t], control, start_phase, recent = True, 1, s.phase, []
            takeovers += 1
    return flags


def intervention_stats(flags: Sequence[np.ndarray], failing: Sequence[np.ndarray]) -> tuple[float, int]:
    """(intervention rate, false alarms) of per-step intervention flags over episodes (exercise 5.2's reference).

    The rate is take-overs (runs of intervention steps) per episode; a false
    alarm is a take-over whose first step the truth labels as not failing.
    """
    from bcz_lib.episodes import count_interventions

    if len(flags) != len(failing) or not flags:
        raise ValueError("need one failing-label array per episode's flags, and at least one episode")
    takeovers, false_alarms = 0, 0
    for f, truth in zip(flags, failing):
        f, truth = np.asarray(f, bool), np.asarray(truth, bool)
        takeovers += count_interventions(f, np.ones_like(f))
        starts = np.flatnonzero(f & ~np.r_[False, f[:-1]])
        false_alarms += int(np.count_nonzero(~truth[starts]))
    return takeovers / len(flags), int(false_alarms)


__all__ = ["DEFAULT_RULE", "ORACLE_RULE", "GatingRule", "Situation", "angle_deg", "imminent_failure",
           "intervention_reason", "intervention_stats", "off_course", "phase_steps", "replay_gate", "should_hand_back",
           "should_intervene", "stalled", "step_fault", "wrong_grip"]
