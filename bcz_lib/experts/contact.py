"""Scripted experts for the contact-rich skills (chapter 2; paper §4, App. B).

The paper's operators demonstrated non-prehensile and tool-use tasks as well as
pick-and-place: pushing, dragging, knocking over, standing a bottle up, wiping
and circling. Each skill here is one small state machine, one class, that
re-reads the privileged simulator state every 10 Hz step (closed loop, as a
teleoperator watching the scene) and applies its
:class:`~bcz_lib.operators.Operator`'s style: speed, approach height, path
noise, hesitations and grasp offset (via :class:`~bcz_lib.experts.base.Expert`).

One concept a module:

* :mod:`bcz_lib.experts.contact_base` -- the shared core: :class:`ContactExpert`, its grasp
  sub-machine, and the geometry the experts plan with
* :mod:`bcz_lib.experts.sliding`  -- :class:`PushExpert`, :class:`DragExpert` ("push / drag X across the table")
* :mod:`bcz_lib.experts.tipping`  -- :class:`KnockOverExpert`, :class:`StandUprightExpert` ("knock X over",
  "stand the bottle upright")
* :mod:`bcz_lib.experts.wiping`   -- :class:`WipeExpert` ("wipe Y with X")
* :mod:`bcz_lib.experts.circling` -- :class:`CircleExpert` ("move the arm in a circular motion", "drag the
  ceramic bowl in a circle")

All geometry comes from :class:`~bcz_lib.world_state.WorldState` and
:mod:`bcz_lib.sim.objects`; success is judged by :mod:`bcz_lib.success` only.
:data:`EXPERTS` maps each contact skill to its expert.
"""

from __future__ import annotations

from bcz_lib.experts.base import Expert
from bcz_lib.experts.circling import CircleExpert
from bcz_lib.experts.contact_base import ContactExpert
from bcz_lib.experts.sliding import DragExpert, PushExpert
from bcz_lib.experts.tipping import KnockOverExpert, StandUprightExpert
from bcz_lib.experts.wiping import WipeExpert

#: Expert class of each contact skill (merged with :data:`bcz_lib.experts.pick.EXPERTS` by ``expert_for``).
EXPERTS: dict[str, type[Expert]] = {
    "push": PushExpert,
    "drag": DragExpert,
    "knock-over": KnockOverExpert,
    "stand-upright": StandUprightExpert,
    "wipe": WipeExpert,
    "circle": CircleExpert,
}

__all__ = ["EXPERTS", "ContactExpert", "PushExpert", "DragExpert", "KnockOverExpert", "StandUprightExpert",
           "WipeExpert", "CircleExpert"]
