"""Shared autonomy and HG-DAgger: a supervisor, its gating rule, iterations, ``bcz dagger`` (chapter 5; paper §4, §6.3, App. K).

After an expert-only phase, BC-Z kept collecting data in *shared autonomy*
(§4, "Shared Autonomy Data Collection"): the current policy drives the robot
while a person watches and, holding the clutch (the "override" switch of
App. A), takes full control whenever the policy is about to fail, then lets go.
The take-overs are aggregated with the existing data and the policy retrained
-- human-gated DAgger (HG-DAgger, Kelly et al. 2019) -- for 16 iterations in the
paper. The number of take-overs per episode, the *intervention rate*, is a free,
live estimate of how good the deployed policy is (§4 "Shared Autonomy
Evaluation", fig:success-vs-autonomy), and §6.3 / App. K show that at equal data
50% expert + 50% HG-DAgger episodes beat 100% expert demonstrations.

Here the person is a scripted supervisor. Read top to bottom:

1. **The gating rule** (:class:`GatingRule`, :func:`should_intervene`,
   :func:`should_hand_back`): pure functions of what the supervisor sees at
   each 10 Hz step, a :class:`Situation`. The supervisor consults the scripted
   expert's own plan (:mod:`bcz_lib.experts`) from the current state and judges
   a step *wrong* when

   (a) **off course**: the policy's commanded translation points more than
       ``max_angle_deg`` away from the expert's planned one (both moving);
   (b) **no progress**: the expert plans to move but the grip point moved less
       than ``min_progress`` during the last step (stalled, or far too slow);
   (c) **wrong gripper**: the policy's gripper command differs from the plan's
       by more than ``max_grip_gap`` (closing in mid-air, not closing on the object).

   It takes over after ``patience`` consecutive wrong steps, or at once on an
   **imminent failure**: the carried object was let go in mid-air away from its
   target (``dropped``), or a task object is being pushed off the reachable
   table (``out_of_reach``). It hands back once the expert has driven at least
   ``hand_back_after`` steps *and* reached a sub-goal (its state machine left
   the phase it was in at the take-over: e.g. approach -> descend), or after
   ``max_control`` steps in any case -- "back on track". Trust backs off: the
   n-th take-over of an episode holds ``trust_backoff ** (n - 1)`` times as
   long (a person gives a policy that keeps failing less rope), so even an
   untrained policy's episodes are finished by the expert.
2. **The supervisor** (:class:`Supervisor`): senses a :class:`Situation` from
   privileged simulator state (like the person watching the robot), asks the
   gate, and drives with the expert while intervening. The scripted experts
   are closed-loop planners that re-read the world every step; at each
   take-over the supervisor builds and resets a fresh expert, so it plans
   from wherever the policy left the arm and the objects (checked in the tests:
   the experts finish from mid-episode states reached by random motion).
3. **Shared-autonomy rollout** (:func:`run_shared_autonomy`): through a
   :class:`~bcz_lib.teleop.TeleopSession` -- autonomy engaged, the supervisor
   holds the clutch while intervening -- so every step records whether it was
   an intervention, and the episode is written and catalogued with kind
   ``hgdagger`` and its intervention count (:mod:`bcz_lib.episodes`).
   :func:`summarize` gives the paper's two numbers: intervention rate
   (interventions per episode) and *autonomous success* (successful episodes
   that needed no intervention), each with the std of its mean.
4. **The live metric** (:func:`intervention_success_correlation`): Pearson's
   r between intervention rate and success over the evaluated policies.
5. **Iterations** (:func:`run_dagger`, :func:`run_iteration`): per iteration,
   collect N episodes per task with the latest policy (parallel, seeded,
   resumable), aggregate them with the expert data, retrain, and append a row
   to ``iterations.json``. ``bcz train --catalog`` reads one catalog, so the run
   owns a dataset directory ``<out>/dataset`` whose catalog holds the expert
   episodes (hard links to the source catalog's files, or copies) and the
   HG-DAgger episodes. The source catalog is never modified, so a later
   ``bcz train`` on it is unchanged. Training on an ``hgdagger`` episode uses
   its **intervention steps only** (HG-DAgger aggregates the supervisor's
   corrections, not the policy's own actions; :mod:`bcz_lib.dataset`).
6. **Offline replay** (:func:`replay_gate`, :func:`intervention_stats`): a
   gating rule replayed over a recorded stream of situations, and the
   intervention rate and false alarms of its flags (the references of the
   chapter's exercises, graded in :mod:`bcz_lib.exercises.ch5`).

The command line, ``bcz dagger``, is :mod:`bcz_lib.commands.dagger`.

Retraining: **fine-tuned from the previous policy** by default. Each iteration
trains on the *aggregated* dataset (all expert and all HG-DAgger episodes so
far, so nothing is forgotten), starting from the weights of the policy that was
just deployed. On two CPU cores a from-scratch run of the chapter 4 recipe
costs about an hour, four of them would not fit a ``bcz reproduce`` stage;
fine-tuning for a fraction of the steps gives the next policy to deploy in
minutes. ``init="scratch"`` retrains from random weights each time, and
``final_steps`` trains one policy from scratch on the final aggregate -- what
the equal-data ablation (§6.3, App. K) compares, with the same recipe as its
100%-expert arm. Fine-tuning is ``bcz train --init-from CHECKPOINT``
(``TrainConfig.init_from``: the previous policy's weights, a fresh Adam state),
so the run folder, metrics and resumability are exactly ``bcz train``'s.

Iteration ``k``'s intervention rate and autonomous success measure the policy
*deployed* in iteration ``k`` (the initial one for ``k = 1``), as in the
paper's figure, where "each point represents a policy evaluated during
HG-DAgger data collection".
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sqlite3
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from bcz_lib.conditioning import embedding_table, infer_conditioning
from bcz_lib.runs import git_commit, now, stamp, write_json

if TYPE_CHECKING:
    from bcz_lib.tasks import Task
    from bcz_lib.teleop import TeleopSession

#: Where the run's own dataset (expert links + HG-DAgger episodes) lives, inside ``--out``.
DATASET_DIR = "dataset"
EXPERT_DIR = "expert"
DAGGER_DIR = "hgdagger"
MANIFEST = "dagger.json"
ITERATIONS = "iterations.json"
INITS: tuple[str, ...] = ("previous", "scratch")
#: The reachable table (world x, y, metres): an object pushed beyond it is lost to the task.
REACH_BOX = ((0.20, 0.85), (-0.50, 0.50))
#: ``--family 8-task``: the starred subset of table:traintasks (App. K).
FAMILIES: tuple[str, ...] = ("21-task", "79-task", "8-task")


class DaggerError(ValueError):
    """Arguments or data that cannot start (or resume) an HG-DAgger run; the message names the fix."""


# =========================================================================== 1. the gating rule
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

    def __post_init__(self) -> None:
        if int(self.patience) < 1 or int(self.hand_back_after) < 1 or int(self.max_control) < int(self.hand_back_after):
            raise ValueError(f"need patience >= 1 and 1 <= hand_back_after <= max_control, got {self}")
        if float(self.trust_backoff) < 1.0:
            raise ValueError(f"trust_backoff must be >= 1 (1 = the same hold every time), got {self.trust_backoff}")


DEFAULT_RULE = GatingRule()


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


def intervention_reason(recent: Sequence[Situation], rule: GatingRule = DEFAULT_RULE) -> str | None:
    """Why the supervisor takes over now, or ``None``: an imminent failure at the last step, or
    ``patience`` consecutive wrong steps (the reason of the most recent one)."""
    if not recent:
        return None
    urgent = imminent_failure(recent[-1])
    if urgent:
        return urgent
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


# =========================================================================== 2. the supervisor
def plan_phase(expert: Any) -> str:
    """The expert's current sub-goal: its state-machine phase (and grasp sub-phase, for contact experts)."""
    phase = str(getattr(expert, "phase", ""))
    sub = getattr(expert, "grasp_phase", None)
    return f"{phase}/{sub}" if sub else phase


def _in_air(world: Any, name: str) -> bool:
    """``name`` touches the gripper and nothing else (carried)."""
    touching = [next(iter(pair - {name}), name) for pair in world.contacts if name in pair]
    return "gripper" in touching and all(t == "gripper" for t in touching)


def _over_target(world: Any, task: "Task", name: str) -> bool:
    """``name`` is above the task's target object (a release there is a placement, not a drop)."""
    from bcz_lib.experts.pick import footprint_radius

    target = world.objects.get(task.target) if task.target else None
    if target is None:
        return False
    obj = world.objects[name]
    return float(np.linalg.norm(np.asarray(obj.pos[:2]) - np.asarray(target.pos[:2]))) < footprint_radius(target)


def out_of_reach(world: Any, task: "Task") -> bool:
    """A task object has left :data:`REACH_BOX` or fallen below the table top."""
    (x0, x1), (y0, y1) = REACH_BOX
    for name in task.objects:
        obj = world.objects.get(name)
        if obj is None:
            continue
        x, y, z = (float(v) for v in obj.pos)
        if not (x0 <= x <= x1 and y0 <= y <= y1) or z < world.table_height - 0.05:
            return True
    return False


@dataclass
class Takeover:
    """One intervention: the step it began, why, and how many steps the expert drove."""

    step: int
    reason: str
    steps: int = 0


#: Situations the supervisor keeps while the policy drives (what a custom ``gate`` can look back on).
HISTORY = 50


class Supervisor:
    """The scripted person at the clutch (chapter 5; §4): watches the policy, takes over by :class:`GatingRule`.

    ``expert_factory(task, operator, seed)`` builds the expert that both
    plans (every step, from the current state) and drives while intervening
    (default :func:`bcz_lib.experts.expert_for`). ``gate(recent) -> bool``
    replaces the take-over rule (a reader's own, chapter 5's exercise; the
    hand-back rule stays ``rule``'s). Call :meth:`reset` after the env's
    reset, then :meth:`step` once per 10 Hz step.
    """

    def __init__(self, task: "Task | str", operator: str = "ada", seed: int = 0, rule: GatingRule = DEFAULT_RULE,
                 expert_factory: Callable[..., Any] | None = None,
                 gate: Callable[[Sequence[Situation]], bool] | None = None) -> None:
        from bcz_lib.tasks import get_task

        self.task = get_task(task)
        self.operator = operator
        self.seed = int(seed)
        self.rule = rule
        if expert_factory is None:
            from bcz_lib.experts import expert_for as expert_factory
        self.expert_factory = expert_factory
        self.gate = gate
        self.expert: Any = None
        self.recent: list[Situation] = []
        self.takeovers: list[Takeover] = []
        self.intervening = False
        self.t = 0

    # ---------------------------------------------------------------- episode
    def reset(self, env: Any) -> None:
        """A new episode (after ``env.reset``): a fresh expert plan, no take-over."""
        self.t = 0
        self.recent, self.takeovers, self.intervening = [], [], False
        self._control = 0
        self._phase_at_takeover = ""
        self._last_grip: np.ndarray | None = None
        self._carried = False
        self._new_expert(env)

    def _new_expert(self, env: Any) -> None:
        """Build and reset an expert that plans from the current state (a fresh plan at every take-over)."""
        self.expert = self.expert_factory(self.task, self.operator, self.seed + len(self.takeovers))
        self.expert.reset(env)

    # ---------------------------------------------------------------- sensing
    def _sense(self, env: Any) -> dict[str, Any]:
        """Privileged facts of this step: grip motion, a drop, an object out of reach."""
        world = env.world_state()
        grip = np.asarray(world.ee_pos, float)
        moved = float("nan") if self._last_grip is None else float(np.linalg.norm(grip - self._last_grip))
        self._last_grip = grip
        name = self.task.objects[0] if self.task.objects and self.task.objects[0] in world.objects else None
        dropped = False
        if name is not None:
            carried = _in_air(world, name)
            dropped = (self._carried and not world.touching(name, "gripper") and not world.touching(name, "table")
                       and not _over_target(world, self.task, name))
            self._carried = carried
        return {"moved": moved, "dropped": dropped, "out_of_reach": out_of_reach(world, self.task)}

    def situation(self, policy_action: np.ndarray, plan: np.ndarray, sensed: dict[str, Any]) -> Situation:
        """The :class:`Situation` of this step from the two commands and the sensed facts."""
        p, e = np.asarray(policy_action, float).reshape(7), np.asarray(plan, float).reshape(7)
        return Situation(policy_move=p[:3].copy(), expert_move=e[:3].copy(), policy_grip=float(p[6]),
                         expert_grip=float(e[6]), moved=sensed["moved"], dropped=sensed["dropped"],
                         out_of_reach=sensed["out_of_reach"], phase=plan_phase(self.expert))

    # ---------------------------------------------------------------- deciding
    def _reason(self) -> str | None:
        """Why to take over now (``None``: let the policy drive), by ``gate`` or the rule."""
        if self.gate is None:
            return intervention_reason(self.recent, self.rule)
        return (imminent_failure(self.recent[-1]) or "gate") if self.gate(list(self.recent)) else None

    def step(self, env: Any, obs: dict, policy: Callable[[dict], np.ndarray]) -> tuple[np.ndarray, bool]:
        """This step's action and whether it is an intervention (the clutch held).

        The expert plans from the current state; while intervening its plan is
        executed until :func:`should_hand_back`; otherwise the policy's action
        is judged (:func:`intervention_reason`) and, on a take-over, a fresh
        expert plans and drives from this very step.
        """
        sensed = self._sense(env)
        plan = np.asarray(self.expert.act(env), np.float32)
        self.t += 1
        if self.intervening:
            if not should_hand_back(self._control, self._phase_at_takeover, plan_phase(self.expert), self.rule,
                                    len(self.takeovers)):
                self._control += 1
                self.takeovers[-1].steps = self._control
                return plan, True
            self.intervening, self.recent = False, []
        action = np.asarray(policy(obs), np.float32).reshape(7)
        self.recent.append(self.situation(action, plan, sensed))
        del self.recent[:-HISTORY]
        reason = self._reason()
        if reason is None:
            return action, False
        self.takeovers.append(Takeover(self.t - 1, reason, 1))
        self._new_expert(env)
        self._phase_at_takeover = plan_phase(self.expert)
        self.intervening, self._control = True, 1
        return np.asarray(self.expert.act(env), np.float32), True


# =========================================================================== 3. shared-autonomy rollouts
@dataclass
class AutonomyOutcome:
    """One shared-autonomy episode: its label, take-overs and cost."""

    success: bool
    interventions: int  # take-overs (runs of intervention steps), as catalogued
    intervention_steps: int
    length: int
    takeovers: list[Takeover]
    wall_s: float
    path: str | None = None
    episode_id: int | None = None

    @property
    def autonomous(self) -> bool:
        """Succeeded without any intervention (the paper's autonomous success)."""
        return self.success and self.interventions == 0

    def notes(self) -> str:
        """A catalog note listing the take-overs, e.g. ``"take-overs: stalled@4(12), dropped@40(18)"``."""
        if not self.takeovers:
            return ""
        return "take-overs: " + ", ".join(f"{t.reason}@{t.step}({t.steps})" for t in self.takeovers)


def run_shared_autonomy(session: "TeleopSession", policy: Callable[[dict], np.ndarray], supervisor: Supervisor,
                        *, seed: int | None = None, path: str | os.PathLike | None = None) -> AutonomyOutcome:
    """One shared-autonomy episode through the App. A controls (chapter 5; §4).

    Reset (B), autonomy engaged (Y), record (A); every step the supervisor
    either lets the policy's action through or holds the clutch and drives
    with the expert; at the end it labels the episode as the success detector
    says (A or X). ``session`` should be a :class:`~bcz_lib.teleop.TeleopSession`
    with ``kind="hgdagger"``; with a catalog the episode is catalogued there.
    """
    t0 = time.perf_counter()
    session.reset(seed=seed)
    supervisor.reset(session.env)
    session.engage()
    session.start_recording()
    while not session.done:
        action, intervening = supervisor.step(session.env, session.obs, policy)
        session.set_clutch(intervening)
        if intervening:
            session.step(command=action)
        else:
            session.step(policy_action=action)
    session.release_clutch()
    result = session.mark_success(path) if session.detector_success else session.mark_failure(path)
    assert result is not None
    return AutonomyOutcome(bool(result.success), int(result.interventions),
                           int(np.count_nonzero(result.episode.interventions)), int(result.length),
                           list(supervisor.takeovers), time.perf_counter() - t0,
                           None if result.path is None else str(result.path), result.episode_id)


def policy_function(policy: Any, embedding: np.ndarray) -> Callable[[dict], np.ndarray]:
    """``obs -> action`` for a :class:`~bcz_lib.policy.Policy` (or ``load_policy``'s result) and one task
    embedding: the first action of the predicted trajectory, closed loop (§5.3)."""
    model = getattr(policy, "policy", policy)
    z = np.asarray(embedding, np.float32)
    return lambda obs: model.act(obs["image"], z)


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


# =========================================================================== 4. the live metric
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


# =========================================================================== 5. iterations: data
def open_source_catalog(catalog: str | os.PathLike) -> Any:
    """The expert data's :class:`~bcz_lib.catalog.Catalog` (read), or :class:`DaggerError` naming the fix."""
    from bcz_lib.catalog import Catalog
    from bcz_lib.dataset import COLLECT_HINT

    try:
        cat = Catalog(catalog, create=False)
        cat.query("SELECT COUNT(*) FROM episodes")
    except FileNotFoundError as e:
        raise DaggerError(f"{e.args[0] if e.args else e}; {COLLECT_HINT}") from None
    except (sqlite3.DatabaseError, RuntimeError) as e:
        raise DaggerError(f"catalog {str(catalog)!r} is not a readable episode catalog ({e}). Check it with "
                          f"`bcz db --catalog {catalog} check`, or re-collect the demonstrations with `bcz collect "
                          f"--out DIR` and pass --catalog DIR") from None
    return cat


def resolve_tasks(tasks: Sequence[str] | None = None, family: str | None = None) -> list[str]:
    """Task sentences from ``tasks`` or a family (``"21-task"``, ``"79-task"``, ``"8-task"``); training tasks only."""
    from bcz_lib.dataset import resolve_tasks as training_tasks
    from bcz_lib.tasks import train_tasks

    if tasks and family:
        raise DaggerError("give --tasks or --family, not both")
    if family == "8-task":
        return [t.sentence for t in train_tasks("21-task") if t.eight_task]
    if family is not None:
        if family not in FAMILIES:
            raise DaggerError(f"family must be one of {FAMILIES}, got {family!r}")
        return [t.sentence for t in train_tasks(family)]  # type: ignore[arg-type]
    if not tasks:
        raise DaggerError("no tasks: pass --tasks SENTENCE ... or --family 21-task|79-task|8-task")
    return list(training_tasks(list(tasks)) or [])  # UnknownTaskError / HeldoutTaskError for bad sentences


def _link_or_copy(src: Path, dst: Path) -> None:
    """Hard-link ``src`` to ``dst`` (same file system), else copy it atomically."""
    if dst.exists():
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
        shutil.copyfile(src, tmp)
        os.replace(tmp, dst)


def prepare_dataset(source: str | os.PathLike, dest: str | os.PathLike, tasks: Sequence[str], *,
                    expert_episodes: int | None = None) -> dict[str, Any]:
    """The run's own dataset: ``dest/catalog.sqlite`` with the source's expert episodes of ``tasks``.

    ``expert_episodes``: at most this many per task (the first by id; the
    equal-data ablation's 50%); ``None`` = all. Files are hard-linked (no
    space used) or copied into ``dest/expert/``, re-annotated labels are
    carried over, and the source is never written. Idempotent: a finished
    dataset (``dest/dataset.json``) is reused, an interrupted one completed.
    """
    from bcz_lib.catalog import Catalog

    dest = Path(dest)
    marker = dest / "dataset.json"
    if marker.exists():
        return json.loads(marker.read_text())
    src = open_source_catalog(source)
    try:
        marks = ", ".join("?" * len(tasks))
        rows = src.query(f"SELECT id, task, success, split, path FROM episodes WHERE kind = 'expert' AND split = "
                         f"'train' AND task IN ({marks}) ORDER BY id", list(tasks)).dicts()
        chosen: list[dict[str, Any]] = []
        per_task: Counter[str] = Counter()
        for r in rows:
            if expert_episodes is None or per_task[r["task"]] < int(expert_episodes):
                per_task[r["task"]] += 1
                r["abspath"] = src.abspath(r["path"])
                chosen.append(r)
        source_path = str(src.path)
    finally:
        src.close()
    missing = [t for t in tasks if per_task[t] == 0]
    if missing:
        from bcz_lib.dataset import COLLECT_HINT

        raise DaggerError(f"the catalog {source_path} has no expert episodes (split 'train') of "
                          f"{', '.join(repr(t) for t in missing)}; {COLLECT_HINT}")
    cat = Catalog(dest)
    try:
        done = cat.paths()
        todo = []
        for r in chosen:
            target = dest / EXPERT_DIR / f"{int(r['id']):06d}.npz"
            _link_or_copy(Path(r["abspath"]), target)
            if target.relative_to(dest).as_posix() not in done:
                todo.append((target, r))
        ids = cat.add_many([(target, r["split"]) for target, r in todo])  # one transaction
        for episode_id, (_, r) in zip(ids, todo):
            if bool(cat.get(episode_id)["success"]) != bool(r["success"]):  # the source's re-annotation counts
                cat.relabel(episode_id, bool(r["success"]))
    finally:
        cat.close()
    info = {"source": source_path, "expert_episodes_per_task": dict(per_task), "expert_episodes": len(chosen),
            "limit_per_task": expert_episodes, "created_at": now()}
    write_json(marker, info, sort_keys=True)
    return info


def catalog_defaults(catalog: str | os.PathLike) -> dict[str, Any]:
    """``distractors`` and ``image_size`` the source demonstrations were collected with (``collect.json``), if known."""
    p = Path(catalog)
    d = p if p.is_dir() else p.parent
    try:
        manifest = json.loads((d / "collect.json").read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return {k: manifest[k] for k in ("distractors", "image_size") if k in manifest}


# =========================================================================== 5. iterations: collection
def iteration_seed(seed: int, iteration: int) -> int:
    """The schedule seed of iteration ``iteration`` (new scenes every iteration, a pure function of both)."""
    return int(np.random.SeedSequence([int(seed), int(iteration)]).generate_state(1)[0] % (2**31 - 1))


def episode_relpath(iteration: int, index: int) -> str:
    """Where episode ``index`` of iteration ``iteration`` lives inside the dataset directory."""
    return f"{DAGGER_DIR}/iter_{iteration:02d}/{index:06d}.npz"


_POLICIES: dict[str, Any] = {}


def _cached_policy(path: str) -> Any:
    """The policy at ``path``, loaded once per process (workers run many episodes)."""
    if path not in _POLICIES:
        from bcz_lib.policy import load_policy

        _POLICIES.clear()
        _POLICIES[path] = load_policy(path)
    return _POLICIES[path]


def _dagger_one(job: tuple[Any, dict, str, str]) -> tuple[int, str, dict]:
    """Run and write one shared-autonomy episode (in a worker); never touches the catalog."""
    from bcz_lib.policy import set_threads
    from bcz_lib.pool import shared_camera
    from bcz_lib.sim.env import make_env
    from bcz_lib.teleop import TeleopSession

    spec, cfg, root, relpath = job
    set_threads(cfg["threads"])
    env = make_env(spec.task, distractors=cfg["distractors"], robot=spec.robot, seed=spec.seed,
                   image_size=cfg["image_size"], max_steps=cfg["max_steps"], camera=shared_camera())
    try:
        policy = policy_function(_cached_policy(cfg["policy"]), np.asarray(cfg["embeddings"][spec.task], np.float32))
        session = TeleopSession(env, operator=spec.operator, kind="hgdagger", split=spec.split)
        supervisor = Supervisor(spec.task, spec.operator, spec.seed, GatingRule(**cfg["rule"]))
        outcome = run_shared_autonomy(session, policy, supervisor, seed=spec.seed, path=Path(root) / relpath)
    except Exception as e:  # noqa: BLE001 - name the episode; the finished ones stay catalogued
        raise RuntimeError(f"shared-autonomy episode {spec.index} ({spec.task!r}, seed {spec.seed}) failed: "
                           f"{type(e).__name__}: {e}. Finished episodes are kept; rerun to resume.") from None
    finally:
        env.close()
    return spec.index, relpath, {"notes": outcome.notes(), "wall_s": outcome.wall_s, "length": outcome.length}


@dataclass
class CollectStats:
    """What one collection call did (an iteration may need several, when interrupted)."""

    total: int
    already: int
    collected: int
    wall_s: float
    steps: int

    @property
    def seconds_per_episode(self) -> float:
        return self.wall_s / self.collected if self.collected else float("nan")


def collect_iteration(dataset: str | os.PathLike, iteration: int, tasks: Sequence[str], episodes: int,
                      policy: str | os.PathLike, *, seed: int = 0, distractors: int | str = "1-5",
                      image_size: int = 64, max_steps: int | None = None, rule: GatingRule = DEFAULT_RULE,
                      workers: int = 1, embeddings: dict[str, np.ndarray] | None = None,
                      progress: bool = True) -> CollectStats:
    """Collect (or finish collecting) iteration ``iteration``'s shared-autonomy episodes into ``dataset``.

    ``episodes`` per task, scheduled like ``bcz collect`` (:func:`bcz_lib.collect.schedule`,
    seed :func:`iteration_seed`): uniformly random task order, one of the 7
    operator styles for the supervisor, one of the 12 robots, a fresh scene
    each. Resumable like ``bcz collect``: catalogued episodes are skipped,
    complete uncatalogued files catalogued, temp files and unreadable files
    redone -- an interrupted iteration continues without duplicating episodes.
    Workers (``spawn``, :func:`bcz_lib.pool.run_jobs`) write the files; the parent alone writes the catalog.
    """
    from bcz_lib.info import ensure_headless_gl

    ensure_headless_gl()
    from tqdm import tqdm

    from bcz_lib.catalog import Catalog
    from bcz_lib.collect import resume_status, schedule
    from bcz_lib.policy import load_policy
    from bcz_lib.pool import remove_debris, run_jobs

    root = Path(dataset).resolve()
    folder = root / DAGGER_DIR / f"iter_{iteration:02d}"
    folder.mkdir(parents=True, exist_ok=True)
    remove_debris(folder)
    specs = schedule(tasks, episodes, iteration_seed(seed, iteration))
    if embeddings is None:
        loaded = load_policy(policy)
        embeddings = dict(zip(tasks, embedding_table(tasks, infer_conditioning(loaded.config, loaded.extra))))
    cfg = {"distractors": distractors, "image_size": int(image_size), "max_steps": max_steps, "rule": asdict(rule),
           "policy": str(Path(policy).resolve()), "embeddings": {s: np.asarray(v).tolist() for s, v in embeddings.items()},
           "threads": 1}  # batch-1 inference gains nothing from a second thread, and oversubscription costs 10x
    cat = Catalog(root)
    try:
        catalogued = cat.paths()
        pending, already = [], 0
        for s in specs:
            rel = episode_relpath(iteration, s.index)
            status = resume_status(cat, catalogued, root, rel, s.task, s.split,
                                   notes="take-overs: unknown (recovered file)")
            if status in ("already", "repaired", "recovered"):  # (a catalogued episode is never run again)
                already += 1
            else:
                pending.append((s, cfg, str(root), rel))
        bar = tqdm(total=len(specs), initial=len(specs) - len(pending), desc=f"hgdagger iter {iteration}",
                   unit="ep", disable=not progress, dynamic_ncols=True)
        splits = {episode_relpath(iteration, s.index): s.split for s in specs}
        steps = 0

        def record(_: int, rel: str, info: dict) -> None:
            nonlocal steps
            cat.add(root / rel, split=splits[rel], notes=info["notes"])  # one transaction, after the file is complete
            steps += int(info["length"])
            bar.update(1)

        t0 = time.perf_counter()
        run_jobs(pending, _dagger_one, record, workers)
        bar.close()
        return CollectStats(len(specs), already, len(pending), time.perf_counter() - t0, steps)
    finally:
        cat.close()


def iteration_summary(dataset: str | os.PathLike, iteration: int) -> tuple[AutonomySummary, dict[str, dict]]:
    """The :class:`AutonomySummary` of iteration ``iteration``'s catalogued episodes, overall and per task."""
    from bcz_lib.catalog import Catalog

    with Catalog(dataset, create=False) as cat:
        rows = cat.query("SELECT task, success, interventions, notes FROM episodes WHERE kind = 'hgdagger' AND "
                         "path LIKE ? ORDER BY id", (f"{DAGGER_DIR}/iter_{iteration:02d}/%",)).dicts()
    if not rows:
        raise DaggerError(f"no HG-DAgger episodes of iteration {iteration} in {dataset}")

    def reasons(rs: list[dict]) -> list[str]:
        out = []
        for r in rs:
            for line in str(r["notes"]).splitlines():
                if line.startswith("take-overs: ") and "unknown" not in line:
                    out += [item.split("@")[0] for item in line[len("take-overs: "):].split(", ")]
        return out

    overall = summarize([(r["success"], r["interventions"]) for r in rows], reasons(rows))
    per_task = {}
    for task in dict.fromkeys(r["task"] for r in rows):
        mine = [r for r in rows if r["task"] == task]
        per_task[task] = summarize([(r["success"], r["interventions"]) for r in mine], reasons(mine)).to_dict()
    return overall, per_task


def dataset_counts(dataset: str | os.PathLike) -> dict[str, int]:
    """Episodes per kind in the run's dataset (and the successful ones training uses)."""
    from bcz_lib.catalog import Catalog

    with Catalog(dataset, create=False) as cat:
        rows = cat.query("SELECT kind, COUNT(*), SUM(success) FROM episodes GROUP BY kind")
    out: dict[str, int] = {}
    for kind, n, ok in rows:
        out[kind] = int(n)
        out[f"{kind}_successful"] = int(ok or 0)
    return out


# =========================================================================== 5. iterations: retraining
def retrain(config: Any, init_from: str | os.PathLike | None = None) -> Path:
    """Train ``config`` (a :class:`~bcz_lib.train.TrainConfig` with ``out`` set) or finish it; return the policy.

    ``init_from``: start from these weights (``TrainConfig.init_from``) instead
    of random ones. A finished run is reused, an interrupted one resumed.
    """
    from bcz_lib.train import resume, train

    run_dir = Path(config.out)
    final = run_dir / "policy.safetensors"
    status = {}
    if (run_dir / "run.json").exists():
        status = json.loads((run_dir / "run.json").read_text())
    if final.exists() and status.get("status") == "finished":
        return final
    if (run_dir / "config.json").exists() and not (run_dir / "checkpoint.json").exists():
        for name in ("config.json", "metrics.jsonl", "run.json"):  # killed before its first checkpoint: start over
            (run_dir / name).unlink(missing_ok=True)
    if (run_dir / "checkpoint.json").exists():
        result = resume(run_dir, progress=config.progress)
    else:
        if init_from is not None:
            config.init_from = str(init_from)
        result = train(config)
    if result.interrupted:
        raise KeyboardInterrupt(f"training interrupted; rerun the same command to continue ({run_dir})")
    return final


def train_config(dataset: str | os.PathLike, tasks: Sequence[str], policy_config: Any, conditioning: str, steps: int,
                 seed: int, out: str | os.PathLike, *, fine_tune: bool, overrides: dict[str, Any] | None = None,
                 progress: bool = True) -> Any:
    """The :class:`~bcz_lib.train.TrainConfig` of one retraining: chapter 4's recipe on the aggregated dataset.

    Task-balanced batches, cosine schedule with a warm-up of a tenth of the
    steps (at most 500); peak rate 1e-3 from scratch, 3e-4 when fine-tuning
    (the weights are already good: a smaller step keeps them). ``overrides``
    replace any field (tests use tiny batches).
    """
    from bcz_lib.train import TrainConfig

    base = dict(catalog=str(dataset), tasks=list(tasks), kind=["expert", "hgdagger"], success=True,
                conditioning=conditioning, width=int(policy_config.width), image_size=int(policy_config.image_size),
                balanced=True, steps=int(steps), lr=3e-4 if fine_tune else 1e-3, lr_schedule="cosine",
                warmup_steps=min(500, max(int(steps) // 10, 0)), seed=int(seed), val_every=max(int(steps) // 4, 1),
                checkpoint_every=500, out=str(out), progress=progress)
    return TrainConfig(**{**base, **(overrides or {})})


# =========================================================================== 5. iterations: the driver
@dataclass
class DaggerConfig:
    """Everything an HG-DAgger run depends on (stored as ``<out>/dagger.json``; a rerun must match it).

    ``episodes``: shared-autonomy episodes per task per iteration.
    ``expert_episodes``: expert episodes per task kept from the source
    catalog (``None``: all). ``init``: ``"previous"`` (fine-tune) or
    ``"scratch"``. ``final_steps``: if > 0, train one more policy from scratch
    on the final aggregate for that many steps (the ablation's policy).
    ``iterations`` may grow between runs (more iterations continue the run).
    """

    catalog: str
    tasks: list[str]
    out: str
    policy: str
    iterations: int = 4
    episodes: int = 10
    seed: int = 0
    train_steps: int = 2000
    init: str = "previous"
    expert_episodes: int | None = None
    final_steps: int = 0
    distractors: str = "1-5"
    image_size: int = 64
    max_steps: int | None = None
    rule: dict[str, Any] = field(default_factory=lambda: asdict(DEFAULT_RULE))
    train_overrides: dict[str, Any] = field(default_factory=dict)

    #: Fields that may differ when a run is continued (they do not change its data).
    RESUMABLE = ("iterations",)

    def defining(self) -> dict[str, Any]:
        """The fields a rerun must repeat (all but :attr:`RESUMABLE`)."""
        return {k: v for k, v in asdict(self).items() if k not in self.RESUMABLE}


def _check_manifest(config: DaggerConfig, out: Path) -> None:
    path = out / MANIFEST
    given = json.loads(json.dumps(config.defining()))
    if path.exists():
        stored = json.loads(path.read_text())
        diff = {k: (stored.get(k), given.get(k)) for k in sorted(set(stored) | set(given)) if stored.get(k) != given.get(k)}
        if diff:
            raise DaggerError(f"{str(out)!r} holds an HG-DAgger run made with other arguments ({diff}, as (stored, "
                              f"given)); continue it with the same arguments (only --iterations may grow) or choose "
                              f"another --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    write_json(path, given, sort_keys=True)


def _iteration_dir(out: Path, k: int) -> Path:
    return out / f"iter_{k:02d}"


def run_iteration(config: DaggerConfig, k: int, deployed: str | os.PathLike, *, workers: int = 1,
                  embeddings: dict[str, np.ndarray] | None = None, progress: bool = True) -> dict[str, Any]:
    """Iteration ``k``: collect with ``deployed``, aggregate, retrain; return its ``iterations.json`` row.

    Resumable: the collection skips catalogued episodes, the training resumes
    its run folder (``<out>/iter_kk/train``). Collection wall time is summed
    over sessions in ``<out>/iter_kk/state.json``.
    """
    from bcz_lib.policy import load_policy

    out = Path(config.out)
    dataset = out / DATASET_DIR
    folder = _iteration_dir(out, k)
    folder.mkdir(parents=True, exist_ok=True)
    state_path = folder / "state.json"
    state = json.loads(state_path.read_text()) if state_path.exists() else {"collect_wall_s": 0.0, "collected": 0,
                                                                             "started_at": now()}
    loaded = load_policy(deployed)
    conditioning = infer_conditioning(loaded.config, loaded.extra)
    if embeddings is None:
        embeddings = dict(zip(config.tasks, embedding_table(config.tasks, conditioning)))
    stats = collect_iteration(dataset, k, config.tasks, config.episodes, deployed, seed=config.seed,
                              distractors=config.distractors, image_size=config.image_size,
                              max_steps=config.max_steps, rule=GatingRule(**config.rule), workers=workers,
                              embeddings=embeddings, progress=progress)
    state["collect_wall_s"] = round(state["collect_wall_s"] + stats.wall_s, 3)
    state["collected"] += stats.collected
    write_json(state_path, state, sort_keys=True)
    summary, per_task = iteration_summary(dataset, k)

    fine_tune = config.init == "previous"
    tcfg = train_config(dataset, config.tasks, loaded.config, conditioning, config.train_steps, config.seed + k,
                        folder / "train", fine_tune=fine_tune, overrides=config.train_overrides, progress=progress)
    t0 = time.perf_counter()
    policy = retrain(tcfg, init_from=deployed if fine_tune else None)
    run_info = json.loads((folder / "train" / "run.json").read_text())
    commit, dirty = git_commit()
    return {
        "iteration": k, "policy_deployed": str(deployed), "policy_trained": str(policy),
        "train_run": str(folder / "train"), "init": config.init, "seed": iteration_seed(config.seed, k),
        **summary.to_dict(), "per_task": per_task,
        "seconds_per_episode": round(state["collect_wall_s"] / max(state["collected"], 1), 3),  # wall / episode, all workers
        "collect_wall_s": state["collect_wall_s"], "train_wall_s": run_info.get("wall_s"),
        "wall_s": round(state["collect_wall_s"] + float(run_info.get("wall_s") or 0.0), 3),
        "train_this_session_s": round(time.perf_counter() - t0, 3),
        "dataset": dataset_counts(dataset), "train_states": run_info.get("dataset", {}).get("train_states"),
        "commit": commit, "dirty": dirty, "finished_at": now(),
    }


@dataclass
class DaggerResult:
    """What :func:`run_dagger` returns: the run folder, the rows of ``iterations.json``, the latest policy."""

    out: Path
    iterations: list[dict[str, Any]]
    policy: Path
    final: dict[str, Any] | None = None
    skipped: list[int] = field(default_factory=list)  # iterations finished by an earlier call

    def points(self) -> tuple[list[float], list[float]]:
        """(intervention rates, autonomous success) per iteration, for the correlation figure."""
        return iteration_points({"iterations": self.iterations})


def _load_doc(path: Path, config: DaggerConfig) -> dict[str, Any]:
    if path.exists():
        return json.loads(path.read_text())
    return stamp({"config": json.loads(json.dumps(asdict(config))), "seed": config.seed, "started_at": now(),
                  "iterations": []})


def run_dagger(config: DaggerConfig, *, workers: int = 1, progress: bool = True) -> DaggerResult:
    """Run (or continue) HG-DAgger: ``config.iterations`` iterations, then the optional from-scratch final policy.

    A finished iteration (a row in ``iterations.json``) is skipped; an
    interrupted one continues (:func:`run_iteration`). See the module docstring.
    """
    from bcz_lib.info import ensure_headless_gl

    ensure_headless_gl()
    from bcz_lib.policy import load_policy

    config = replace(config, tasks=resolve_tasks(config.tasks))  # normalised sentences; unknown ones fail here
    out = Path(config.out)
    if config.init not in INITS:
        raise DaggerError(f"init must be one of {INITS}, got {config.init!r}")
    if int(config.iterations) < 0 or int(config.episodes) < 1 or int(config.train_steps) < 1:
        raise DaggerError("need --iterations >= 0, --episodes >= 1 and --train-steps >= 1")
    loaded = load_policy(config.policy)  # a missing or corrupt checkpoint fails here, before any work
    _check_manifest(config, out)
    prepare_dataset(config.catalog, out / DATASET_DIR, config.tasks, expert_episodes=config.expert_episodes)
    doc_path = out / ITERATIONS
    doc = _load_doc(doc_path, config)
    doc["config"]["iterations"] = int(config.iterations)
    done = {int(r["iteration"]): r for r in doc["iterations"]}
    embeddings = dict(zip(config.tasks, embedding_table(config.tasks, infer_conditioning(loaded.config, loaded.extra))))
    deployed = Path(config.policy)
    skipped = []
    for k in range(1, int(config.iterations) + 1):
        if k in done:
            skipped.append(k)
            deployed = Path(done[k]["policy_trained"])
            continue
        row = run_iteration(config, k, deployed, workers=workers, embeddings=embeddings, progress=progress)
        doc["iterations"].append(row)
        doc["updated_at"] = now()
        write_json(doc_path, stamp(doc), sort_keys=True)
        deployed = Path(row["policy_trained"])
    final = doc.get("final")
    if config.final_steps and not final:
        final = doc["final"] = train_final(config, loaded, progress=progress)
    write_json(doc_path, stamp(doc), sort_keys=True)
    return DaggerResult(out, doc["iterations"], Path(final["policy"]) if final else deployed, final, skipped)


def train_final(config: DaggerConfig, loaded: Any, *, progress: bool = True) -> dict[str, Any]:
    """Train one policy from scratch on the final aggregate (the equal-data ablation's policy, §6.3 / App. K)."""
    out = Path(config.out)
    tcfg = train_config(out / DATASET_DIR, config.tasks, loaded.config, infer_conditioning(loaded.config, loaded.extra),
                        config.final_steps, config.seed, out / "final", fine_tune=False,
                        overrides=config.train_overrides, progress=progress)
    policy = retrain(tcfg)
    run_info = json.loads((out / "final" / "run.json").read_text())
    return {"policy": str(policy), "train_run": str(out / "final"), "steps": int(config.final_steps),
            "dataset": dataset_counts(out / DATASET_DIR), "train_states": run_info.get("dataset", {}).get("train_states"),
            "wall_s": run_info.get("wall_s"), "finished_at": now()}


# =========================================================================== 6. offline replay of a gate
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


__all__ = ["AutonomyOutcome", "AutonomySummary", "CollectStats", "DEFAULT_RULE", "DaggerConfig", "DaggerError",
           "DaggerResult", "GatingRule", "Situation", "Supervisor", "Takeover", "angle_deg", "collect_iteration",
           "imminent_failure", "intervention_reason", "intervention_stats", "intervention_success_correlation",
           "iteration_points", "iteration_summary", "off_course", "out_of_reach", "plan_phase", "policy_function",
           "prepare_dataset", "replay_gate", "resolve_tasks", "retrain", "run_dagger", "run_iteration",
           "run_shared_autonomy", "should_hand_back", "should_intervene", "stalled", "step_fault", "summarize",
           "train_config", "wrong_grip"]
