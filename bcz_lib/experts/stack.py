"""Stacking: one pick-place per object, bottom to top (chapter 2; paper §4, App. B).

The four stacking tasks ("stack cups/bowls on top of each other", "... into
tray") are chains of placements: the widest object at the bottom (into the
tray first when there is one), each next object in the one below it.
:class:`StackExpert` runs the pick-and-place machine
(:class:`~bcz_lib.experts.pick_place.PickPlaceExpert`) once per link, and
judges each link with the same geometry as the stack's success detector
(:func:`bcz_lib.relations.inside`, :data:`~bcz_lib.relations.STACK_RIM_TOLERANCE`).
"""

from __future__ import annotations

import numpy as np

from bcz_lib.experts.pick_place import Placement, PickPlaceExpert
from bcz_lib.relations import STACK_RIM_TOLERANCE, inside
from bcz_lib.world_state import WorldState


class StackExpert(PickPlaceExpert):
    """Stacking ("stack cups/bowls on top of each other", "... into tray"): one pick-place per object.

    The widest object goes at the bottom (into the tray first when there is
    one); each next object is placed in the one below it. The next placement is
    the first link of the chain that does not hold, so a stack that was knocked
    apart is rebuilt from where it broke.
    """

    def order(self, state: WorldState) -> list[str]:
        """Bottom to top: by decreasing outer radius.

        The radius is the body-frame half size, not :func:`~bcz_lib.experts.grasping.footprint_radius`: that one
        depends on the pose (a yawed or slightly tilted cup's bounding box looks wider),
        and the three cups differ by only 4 mm, so a plastic cup resting tilted on the
        paper cup's rim flipped the order and the expert tried to put the paper cup on it
        until the step limit ("stack cups on top of each other" seeds 13, 14, 16).
        """
        return sorted(self.task.objects, key=lambda n: -float(np.max(state.objects[n].half_size[:2])))

    def next_placement(self, state: WorldState) -> Placement | None:
        order = self.order(state)
        links = []
        if self.task.target is not None:
            links.append(Placement(order[0], self.task.target, "in"))
        links += [Placement(order[i + 1], order[i], "in") for i in range(len(order) - 1)]
        for link in links:
            obj, target = state.objects[link.obj], state.objects[link.target]
            ok = inside(obj, target, rim_tolerance=STACK_RIM_TOLERANCE if link.target != self.task.target else 0.01)
            if link.target != self.task.target:
                ok = ok and state.touching(link.obj, link.target)
            if not ok:
                return link
        return links[-1]


__all__ = ["StackExpert"]
