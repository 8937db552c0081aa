"""Scripted pick experts: grasp, pick-place and stack (chapter 2; paper §4, App. B).

These experts stand in for the paper's VR teleoperators on the 96 tasks that
pick an object up: "pick up X" (skill ``grasp``), "place X in / on / over Y"
and "place X in table surface" (``pick-place``), and the four stacking tasks
(``stack``). One concept a module:

* :mod:`bcz_lib.experts.grasping`   -- where the hand closes on an object (grasp plans, shape geometry)
* :mod:`bcz_lib.experts.pick_place` -- the pick-and-place state machine (:class:`PickPlaceExpert`, :class:`GraspExpert`)
* :mod:`bcz_lib.experts.stack`      -- stacking: the machine once per object (:class:`StackExpert`)

:data:`EXPERTS` maps each of the three skills to its expert; ``expert_for``
(:mod:`bcz_lib.experts`) merges it with the contact skills' (:mod:`bcz_lib.experts.contact`).
"""

from __future__ import annotations

from bcz_lib.experts.base import Expert
from bcz_lib.experts.pick_place import GraspExpert, PickPlaceExpert
from bcz_lib.experts.stack import StackExpert

#: skill -> expert class (merged with :mod:`bcz_lib.experts.contact` by ``expert_for``).
EXPERTS: dict[str, type[Expert]] = {
    "grasp": GraspExpert,
    "pick-place": PickPlaceExpert,
    "stack": StackExpert,
}

__all__ = ["EXPERTS", "GraspExpert", "PickPlaceExpert", "StackExpert"]
