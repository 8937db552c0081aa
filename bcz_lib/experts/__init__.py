"""Scripted experts for all 128 tasks (chapter 2; paper §4, App. B).

An expert plays the role of the paper's human teleoperator: at 10 Hz it reads
privileged simulator state (:meth:`bcz_lib.sim.env.BCZEnv.world_state`) and
returns a BC-Z action, closed loop, re-planning when an object moves or a grasp
slips. Its style comes from an :class:`~bcz_lib.operators.Operator`.

    expert = expert_for(task, operator="ada", seed=0)
    obs, info = env.reset(seed=0); expert.reset(env)
    while not done: obs, r, term, trunc, info = env.step(expert.act(env))
"""

from __future__ import annotations

from bcz_lib.experts.base import Expert
from bcz_lib.operators import OPERATORS, Operator, get_operator
from bcz_lib.tasks import Task, get_task


def expert_for(task: Task | str, operator: Operator | str = OPERATORS[0], seed: int = 0) -> Expert:
    """The scripted expert of ``task`` in the style of ``operator`` (seeded noise)."""
    from bcz_lib.experts import contact, pick

    task = get_task(task)
    classes = {**pick.EXPERTS, **contact.EXPERTS}
    if task.skill not in classes:
        raise KeyError(f"no expert for skill {task.skill!r} (task {task.sentence!r})")
    return classes[task.skill](task, get_operator(operator), seed)


__all__ = ["Expert", "expert_for"]
