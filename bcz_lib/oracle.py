"""An oracle that labels any state: the scripted supervisor of DART and DAgger (chapter 3; paper §5.2, App. C, §4).

Behaviour cloning only ever sees the states the expert visited. Once the policy
drives, it drifts to states no demonstration contains, and it has never been
told what to do there (chapter 3, "corrective labels"). The cure is a
supervisor that can label *any* state, the policy's own included:

1. copy the simulator's current state into a private *shadow* simulator;
2. :meth:`~bcz_lib.experts.pick.PickPlaceExpert.resume` the scripted expert
   there from the world state alone (no memory of the episode);
3. roll it forward until the arm has moved (App. C's adaptive rule: the arm
   joints move by more than 0.05 rad, or the measured gripper by more than
   0.01) and return the commanded-pose difference, exactly the label
   :func:`bcz_lib.labels.labels_for_episode` computes on a recorded demo;
4. keep rolling for the 10-step trajectory the policy also predicts (§5.3).

The pick-family experts resume (:meth:`~bcz_lib.experts.pick_place.PickPlaceExpert.resume`),
and so do the contact experts (:meth:`~bcz_lib.experts.contact_base.ContactExpert.resume`:
the episode's plan kept, the phase read off the scene); :data:`RESUMABLE_SKILLS` lists
the skills whose expert can, and the oracle
refuses any other task with a clear error.

Resuming the expert from the state, rather than carrying the recording
machine's phase and timers along, is what makes the label a *function of the
state*: two visits to the same state get the same label, whatever happened
before. The supervisor plays with operator "ada" (full speed, no path noise,
no pauses): one consistent teacher.

    oracle = Oracle(env)
    label = oracle.label(env)             # (7,) or None when nothing moves any more
    traj, mask = oracle.trajectory(env)   # (10, 7) and (10,)
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from bcz_lib.experts import expert_for
from bcz_lib.labels import GRIPPER_THRESHOLD, JOINT_THRESHOLD, TRAJECTORY_LENGTH, _mat_quat, _rotvec_mat, delta_axis_angle
from bcz_lib.sim.controller import clip_action

SUPERVISOR = "ada"  # the operator whose style the oracle labels in


def resumable(task) -> bool:  # noqa: ANN001 - a Task or a sentence
    """Whether the oracle can label ``task``: its expert can re-enter its plan from a state alone."""
    return bool(expert_for(task, SUPERVISOR, 0).can_resume)


def _resumable_skills() -> tuple[str, ...]:
    from bcz_lib.tasks import all_tasks

    return tuple(sorted({t.skill for t in all_tasks() if resumable(t)}))


RESUMABLE_SKILLS = _resumable_skills()  # the skills whose expert can resume: the tasks the oracle labels
MAX_HORIZON = 40  # control steps the adaptive search looks ahead before it gives up (nothing moves)


def _sync(shadow, env) -> None:  # noqa: ANN001 - two BCZEnv of the same scene
    """Copy the simulator, controller and contact state of ``env`` into ``shadow``."""
    d, s = shadow.data, env.data
    d.qpos[:] = s.qpos
    d.qvel[:] = s.qvel
    d.act[:] = s.act
    d.ctrl[:] = s.ctrl
    d.qacc_warmstart[:] = s.qacc_warmstart
    d.time = s.time
    mujoco.mj_forward(shadow.model, d)
    shadow.controller.target_pos = env.controller.target_pos.copy()
    shadow.controller.target_rot = env.controller.target_rot.copy()
    shadow._touched = copy.copy(env._touched)
    shadow.steps = 0


def _measured(env) -> tuple[np.ndarray, float]:  # noqa: ANN001
    """(arm joints, measured closure): what App. C's adaptive rule compares."""
    o = env._obs()
    return o["joints"].astype(np.float64), float(o["gripper"][0])


def compose(actions: list[np.ndarray]) -> np.ndarray:
    """The one action equal to executing clipped ``actions`` in turn on the controller's target (App. C).

    Translations add; rotations compose on the left (``R <- rotvec(daa) @ R``);
    the gripper is the last command's. This is the commanded-pose difference
    of :func:`bcz_lib.labels.commanded_poses` over the same steps.
    """
    pos = np.sum([a[:3] for a in actions], axis=0)
    rot = np.eye(3)
    for a in actions:
        rot = _rotvec_mat(a[3:6]) @ rot
    aa = delta_axis_angle(np.array([1.0, 0.0, 0.0, 0.0]), _mat_quat(rot))
    return np.r_[pos, aa, actions[-1][6]]


class Oracle:
    """Labels any state of ``env``'s task with App. C's adaptive state difference (see the module docstring).

    The shadow simulator is built once from ``env`` (same task, robot and
    objects) and resynchronised on every call, so the oracle follows ``env``
    across steps; call :meth:`reset` after ``env.reset`` (a new layout may
    bring other objects and thus another scene).
    """

    def __init__(self, env, operator: str = SUPERVISOR, max_horizon: int = MAX_HORIZON) -> None:  # noqa: ANN001
        if not resumable(env.task):
            raise NotImplementedError(
                f"the oracle cannot label {env.task.sentence!r} yet: its {env.task.skill} expert cannot resume "
                f"from a state (only the {', '.join(RESUMABLE_SKILLS)} experts can)")
        self.operator = operator
        self.max_horizon = int(max_horizon)
        self.expert = expert_for(env.task, operator, 0)
        self.resumed = None  # the expert as resumed from the last labelled state (its phase says what it plans)
        self._shadow = None
        self.reset(env)

    def reset(self, env) -> None:  # noqa: ANN001
        """Start a new episode of ``env`` (call after ``env.reset``, on its initial state).

        The expert notes the initial state (where the object started, for
        "place X in table surface"); the shadow simulator is rebuilt when the
        layout brought another scene.
        """
        self.expert.reset(env)
        self._ensure_shadow(env)

    def _ensure_shadow(self, env) -> None:  # noqa: ANN001
        from bcz_lib.sim.env import BCZEnv

        if self._shadow is not None and self._shadow.scene is env.scene:
            return
        shadow = BCZEnv(env.task, distractors=0, robot=env.robot, render_images=False, max_steps=10**9)
        shadow.scene, shadow.model = env.scene, env.model
        shadow.data = mujoco.MjData(env.model)
        shadow.controller = type(env.controller)(env.scene)
        self._shadow = shadow

    def _step_label(self, expert) -> tuple[np.ndarray | None, int]:  # noqa: ANN001
        """Roll ``expert`` in the shadow until the arm moves; (label, horizon N) or (None, steps tried)."""
        shadow = self._shadow
        q0, g0 = _measured(shadow)
        actions = []
        for k in range(1, self.max_horizon + 1):
            a = clip_action(expert.act(shadow))
            actions.append(a)
            shadow.step(a)
            q, g = _measured(shadow)
            if np.linalg.norm(q - q0) > JOINT_THRESHOLD or abs(g - g0) > GRIPPER_THRESHOLD:
                return compose(actions), k
        return None, self.max_horizon

    def trajectory(self, env, length: int = TRAJECTORY_LENGTH) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
        """(length, 7) chained labels from the current state of ``env`` and a (length,) mask of the valid ones.

        Row 0 is the state's own label; row k the label of the state the
        expert reaches after k labelled moves (the policy's open-loop
        trajectory, §5.3). ``env`` itself is not touched.
        """
        self._ensure_shadow(env)
        _sync(self._shadow, env)
        expert = copy.copy(self.expert)
        expert.resume(self._shadow)
        self.resumed = copy.copy(expert)
        traj = np.zeros((length, 7), np.float32)
        mask = np.zeros(length, bool)
        for k in range(length):
            label, _ = self._step_label(expert)
            if label is None:
                break
            traj[k], mask[k] = label, True
        return traj, mask

    def label(self, env) -> np.ndarray | None:  # noqa: ANN001
        """The 7-D label of the current state of ``env``, or None when the expert has nothing left to do."""
        traj, mask = self.trajectory(env, length=1)
        return traj[0].copy() if mask[0] else None


class OraclePlanner:
    """The oracle as the supervisor's expert (chapter 5): it plans, and drives, App. C's label of the current state.

    Built like a scripted expert, ``OraclePlanner(task, operator, seed)`` (the ``expert_factory``
    of :class:`bcz_lib.supervisor.Supervisor`): :meth:`reset` after the env's reset, then
    :meth:`act` every step. The policy predicts App. C labels, so a gate that compares its
    action with this plan compares like with like (the recording expert's raw 10 Hz command
    is not a label). ``phase`` is that of the expert resumed from the current state: a
    sub-goal reached shows as a change of phase. The supervisor keeps one planner for the
    whole episode (``labels_any_state``): a take-over does not reset it, so the episode's
    plan made at the first :meth:`reset` holds.
    """

    labels_any_state = True  # a take-over keeps this planner (bcz_lib.supervisor.Supervisor._new_expert)

    def __init__(self, task, operator: str = SUPERVISOR, seed: int = 0) -> None:  # noqa: ANN001
        from bcz_lib.tasks import get_task

        self.task = get_task(task)
        if not resumable(self.task):
            raise NotImplementedError(f"the oracle cannot plan {self.task.sentence!r} yet: its {self.task.skill} "
                                      f"expert cannot resume from a state (only {', '.join(RESUMABLE_SKILLS)})")
        self.operator = operator
        self.seed = int(seed)
        self.oracle: Oracle | None = None

    def reset(self, env) -> None:  # noqa: ANN001
        """Plan from ``env``'s current state on (a new episode, or a take-over mid-episode)."""
        if self.oracle is None:
            self.oracle = Oracle(env, self.operator)
        else:
            self.oracle.reset(env)

    def act(self, env) -> np.ndarray:  # noqa: ANN001
        """The label of the current state (a still, open hand once the task is done)."""
        label = self.oracle.label(env)
        return np.zeros(7, np.float32) if label is None else label

    def trajectory(self, env, length: int = TRAJECTORY_LENGTH) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
        """The current state's whole App. C trajectory label and its mask (:meth:`Oracle.trajectory`): what an
        HG-DAgger take-over records for the policy to learn (its row 0 is :meth:`act`'s label)."""
        return self.oracle.trajectory(env, length)

    @property
    def phase(self) -> str:
        """The resumed expert's phase at the last planned state."""
        return str(getattr(self.oracle.resumed, "phase", "")) if self.oracle is not None else ""

    @property
    def grasp_phase(self) -> str | None:
        return getattr(self.oracle.resumed, "grasp_phase", None) if self.oracle is not None else None


__all__ = ["Oracle", "OraclePlanner", "RESUMABLE_SKILLS", "SUPERVISOR", "compose", "resumable"]
