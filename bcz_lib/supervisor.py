"""The supervisor: the scripted person at the clutch of shared autonomy (chapter 5; paper §4, App. A).

The person of BC-Z's shared autonomy (§4) is a scripted supervisor here
(:class:`Supervisor`): it senses a :class:`~bcz_lib.gate.Situation` from
privileged simulator state (like the person watching the robot), asks the gate
(:mod:`bcz_lib.gate`), and drives with the expert while intervening. The
scripted experts are closed-loop planners that re-read the world every step;
at each take-over the supervisor builds and resets a fresh expert, so it plans
from wherever the policy left the arm and the objects (checked in the tests:
the experts finish from mid-episode states reached by random motion). The
oracle planner (:class:`bcz_lib.oracle.OraclePlanner`) is the exception: it
labels any state already, so one is kept for the whole episode and its plan
holds across take-overs. Each
take-over is a :class:`Takeover` (when, why, how long).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from bcz_lib.gate import DEFAULT_RULE, GatingRule, Situation, imminent_failure, intervention_reason, should_hand_back

if TYPE_CHECKING:
    from bcz_lib.tasks import Task

#: The reachable table (world x, y, metres): an object pushed beyond it is lost to the task.
REACH_BOX = ((0.20, 0.85), (-0.50, 0.50))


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
    from bcz_lib.experts.grasping import footprint_radius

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


#: Situations the supervisor keeps while the policy drives (what a custom ``gate`` can look back on; more
#: than any rule's ``max_phase_steps``).
HISTORY = 200


class Supervisor:
    """The scripted person at the clutch (chapter 5; §4): watches the policy, takes over by :class:`GatingRule`.

    ``expert_factory(task, operator, seed)`` builds the expert that both
    plans (every step, from the current state) and drives while intervening
    (default :func:`bcz_lib.experts.expert_for`). ``gate(recent) -> bool``
    replaces the take-over rule (a reader's own, chapter 5's exercise; the
    hand-back rule stays ``rule``'s). ``labels_policy_steps``: the episode
    records the planner's label at the policy's own steps too (full DAgger,
    with a planner that labels any state; HG-DAgger records only the
    take-overs). Call :meth:`reset` after the env's reset, then :meth:`step`
    once per 10 Hz step.
    """

    def __init__(self, task: "Task | str", operator: str = "ada", seed: int = 0, rule: GatingRule = DEFAULT_RULE,
                 expert_factory: Callable[..., Any] | None = None,
                 gate: Callable[[Sequence[Situation]], bool] | None = None, labels_policy_steps: bool = False) -> None:
        from bcz_lib.tasks import get_task

        self.task = get_task(task)
        self.operator = operator
        self.seed = int(seed)
        self.rule = rule
        if expert_factory is None:
            from bcz_lib.experts import expert_for as expert_factory
        self.expert_factory = expert_factory
        self.gate = gate
        self.labels_policy_steps = bool(labels_policy_steps)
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
        if self.labels_policy_steps and not getattr(self.expert, "labels_any_state", False):
            raise ValueError(f"labels_policy_steps needs a planner that labels any state (the oracle, "
                             f"bcz_lib.oracle.OraclePlanner); {type(self.expert).__name__} labels only its own path")

    def _new_expert(self, env: Any) -> None:
        """Build and reset an expert that plans from the current state (a fresh plan at every take-over).

        A planner that labels any state (``labels_any_state``, the oracle) is built once per
        episode and kept across take-overs: its label is already a function of the current
        state, and a reset mid-episode would re-make the episode's plan (which way to push,
        where the goal is) from wherever the policy left the objects.
        """
        if self.expert is not None and self.takeovers and getattr(self.expert, "labels_any_state", False):
            return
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

    def _judge(self, action: np.ndarray, plan: np.ndarray, sensed: dict[str, Any]) -> str | None:
        """Add this step's :class:`Situation` to the recent ones; why to take over now, or ``None``."""
        self.recent.append(self.situation(action, plan, sensed))
        del self.recent[:-HISTORY]
        return self._reason()

    def watch(self, env: Any, action: np.ndarray) -> str | None:
        """Judge one step the policy drives *without* taking over (the gate audit's shadow mode).

        Why the rule would take over now (each such moment is also kept in :attr:`takeovers`,
        0 steps long), or ``None``. The policy keeps driving either way, so a gate can be
        measured on whole episodes: does it fire on a driver that does not fail (a false
        alarm), and before the end of one that does (:mod:`bcz_lib.gate_audit`)?
        """
        sensed = self._sense(env)
        plan = np.asarray(self.expert.act(env), np.float32)
        self.t += 1
        reason = self._judge(np.asarray(action, np.float32).reshape(7), plan, sensed)
        if reason is not None:
            self.takeovers.append(Takeover(self.t - 1, reason, 0))
            self.recent = []
        return reason

    def step(self, env: Any, obs: dict, policy: Callable[[dict], np.ndarray]) -> tuple[np.ndarray, bool]:
        """This step's action and whether it is an intervention (the clutch held).

        The expert plans from the current state; while intervening its plan is
        executed until :func:`should_hand_back` (a policy that ``sees_every_frame``, a
        temporal ensemble, is shown the frame all the same); otherwise the policy's action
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
                if getattr(policy, "sees_every_frame", False):  # a driver with a memory of consecutive frames
                    policy(obs)
                return plan, True
            self.intervening, self.recent = False, []
        action = np.asarray(policy(obs), np.float32).reshape(7)
        reason = self._judge(action, plan, sensed)
        if reason is None:
            return action, False
        self.takeovers.append(Takeover(self.t - 1, reason, 1))
        self._new_expert(env)
        self._phase_at_takeover = plan_phase(self.expert)
        self.intervening, self._control = True, 1
        return np.asarray(self.expert.act(env), np.float32), True


__all__ = ["HISTORY", "REACH_BOX", "Supervisor", "Takeover", "out_of_reach", "plan_phase"]
