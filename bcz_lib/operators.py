"""The seven teleoperator styles of the data collection (chapter 2; paper §4, App. B).

The paper's demonstrations came from 7 human operators, each with their own
habits. In simulation an :class:`Operator` is a set of style parameters that a
scripted expert (:mod:`bcz_lib.experts`) applies to its plan: how fast it moves,
how high it approaches, how noisy its path is, whether it pauses, how precisely
it grasps. Every episode records the operator's name.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Operator:
    """One operator's style."""

    name: str
    speed: float  # fraction of the per-step translation limit used in free motion (0-1]
    approach_height: float  # metres above an object's top before descending to it
    path_noise: float  # std of Gaussian noise added to each commanded translation, metres
    pause_prob: float  # probability per step of starting a hesitation
    pause_steps: int  # length of one hesitation, control steps
    grasp_offset: float  # std of the horizontal offset of the grasp point, metres


OPERATORS: tuple[Operator, ...] = (
    Operator("ada", speed=1.0, approach_height=0.08, path_noise=0.000, pause_prob=0.00, pause_steps=0, grasp_offset=0.000),
    Operator("ben", speed=0.8, approach_height=0.10, path_noise=0.002, pause_prob=0.00, pause_steps=0, grasp_offset=0.003),
    Operator("chloe", speed=0.6, approach_height=0.06, path_noise=0.001, pause_prob=0.02, pause_steps=3, grasp_offset=0.002),
    Operator("dev", speed=0.9, approach_height=0.12, path_noise=0.004, pause_prob=0.00, pause_steps=0, grasp_offset=0.004),
    Operator("emi", speed=0.7, approach_height=0.08, path_noise=0.002, pause_prob=0.05, pause_steps=2, grasp_offset=0.002),
    Operator("finn", speed=1.0, approach_height=0.05, path_noise=0.003, pause_prob=0.01, pause_steps=4, grasp_offset=0.005),
    Operator("gus", speed=0.5, approach_height=0.09, path_noise=0.001, pause_prob=0.03, pause_steps=5, grasp_offset=0.001),
)


def get_operator(name: str | Operator) -> Operator:
    """The operator called ``name``; a clear error lists the valid names."""
    if isinstance(name, Operator):
        return name
    for operator in OPERATORS:
        if operator.name == name:
            return operator
    raise KeyError(f"unknown operator {name!r}; the operators are {', '.join(o.name for o in OPERATORS)}")
