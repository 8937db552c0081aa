"""Success detectors: predicates on simulator state (chapter 1; paper §6, App. B).

The paper scores an episode by whether a human judges the task done. In
simulation every task has a detector that reads a
:class:`~bcz_lib.world_state.WorldState` at each 10 Hz control step. Detectors are
stateful: ``reset(state)`` remembers the initial state (initial heights, poses),
``update(state)`` returns True when the task is done at this step; the
``succeeded`` attribute latches once any step was a success. They cost a few
to a hundred microseconds a step; only the circle detector keeps a history (its
path, re-sampled every centimetre).

:func:`detector_for` maps a :class:`~bcz_lib.tasks.Task` to its detector;
:func:`evaluate` runs one over a sequence of states. The detectors are built on
the spatial relations of :mod:`bcz_lib.relations` (inside, on top of, at rest,
with their own thresholds) and, for the circle tasks, on the path fit of
:mod:`bcz_lib.circle_fit`.

Thresholds (metres, seconds, radians), each with its justification:

* ``LIFT_HEIGHT = 0.05`` -- "lifted": 5 cm clears every object's own contact
  skin and the table's, yet is well under a typical 10-20 cm demo lift.
* ``TABLE_PLACE_MIN_DISPLACEMENT = 0.10`` -- "place X in table surface" must
  move the object about one object length (5-15 cm objects), not put it back.
* ``PUSH_MIN_DISPLACEMENT = 0.15`` -- "across the table": 15 cm is more than
  one object length and about a third of the reachable table depth.
* ``PUSH_MAX_LIFT = 0.03`` -- a pushed object slides or tips; 3 cm allows a
  rocking bowl but not a carry.
* ``HELD_DEBOUNCE_STEPS = 3`` -- "grasped" means held (gripper contact, no table
  contact) for 0.3 s in a row, so one flickering contact does not count.
* ``PUSH_HELD_MIN_LIFT = 0.005`` -- for push, a held step also needs the object
  5 mm above its start: a *sliding* object's table contact flickers for many
  physics steps in a row (MuJoCo's soft contacts chatter while sliding; the
  object stays within 1-2 mm of the table), which is not a grasp.
* ``DRAG_MIN_DISPLACEMENT = 0.15`` -- as for push; the xy path while touching the
  gripper must also reach it (the hand moved the object).
* ``DRAG_MAX_LIFT = 0.05`` -- a dragged object stays low: below the lift height.
* ``KNOCK_OVER_TILT = 60 deg`` -- a knocked-over eraser or bottle lies at ~90
  deg; 60 deg is past the tipping point of any upright block (it cannot rock back).
* ``KNOCK_OVER_MIN_CHANGE = 45 deg`` -- the tilt must have grown this much since
  the start, so an object that started lying does not count as knocked over.
* ``UPRIGHT_TILT = 15 deg`` -- a bottle standing on its base is within a few
  degrees of vertical; 15 deg tolerates a slightly uneven base.
* ``LYING_TILT = 45 deg`` -- "stand X upright" needs X to have been lying
  (tilted past 45 deg) at some step, so a bottle that was never down does not count.
* ``WIPE_MIN_PATH = 0.20`` -- a few back-and-forth strokes of a 5-10 cm tool:
  20 cm of xy path relative to the target while in contact with it.
* ``WIPE_MAX_STEP = 0.10`` -- per-step path increments above 1 m/s are teleports
  (resets, tracking glitches) and are ignored.
* ``CIRCLE_MIN_TURN = 2 pi * 5/6`` (300 deg) -- a nearly closed circle, leaving
  room for the start and end of a hand-drawn one.
* ``CIRCLE_MIN_RADIUS = 0.04`` -- mean distance of the path from its centre: a
  4 cm circle is deliberate, not jitter of a hovering hand.
* ``CIRCLE_SAMPLE_STEP = 0.01`` -- the path is re-sampled every 1 cm, so
  sub-centimetre jitter of a hovering hand adds no samples.
* ``CIRCLE_MAX_TURN_STEP = 90 deg`` -- a 4 cm circle sampled every 1 cm sweeps
  ~15 deg a sample; a sweep above 90 deg is a jump across the centre (its sign
  would be arbitrary) and is skipped.
* ``CIRCLE_MAX_RESIDUAL = 0.25`` -- every sample of a circular path lies within
  25% of the fitted radius (``max |distance - radius| / radius``): a circle drawn
  with 3 mm noise stays within ~15%; the straight approach to the circle does not.
* ``CIRCLE_MAX_CANDIDATES = 48`` -- suffix starts tried per new sample (cost bound).
* ``UPRIGHT_AXIS_COS = cos 45 deg`` -- "over": the cup's axis is vertical
  (upright or upside down) within 45 deg.

Skill semantics (see each class): grasp = lifted and held; pick-place "in" =
inside the container's opening, between its floor and rim, released, at rest;
"in table surface" = lifted once, now released on the table away from where it
started and in no container; "on" = resting on and touching the target, over its
footprint; "over" = the cup covering the eraser; push / drag = moved across the
table low, without / with the hand holding it; knock-over / stand-upright = tilt;
wipe = held tool rubbing the target; stack = one chain of nested objects
(optionally in the tray); circle = the end effector's (or the bowl's) xy path
winding 300 deg about its fitted centre.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable

import numpy as np

from bcz_lib.circle_fit import CircleFit
from bcz_lib.object_sets import TABLE_SURFACE
from bcz_lib.relations import (STACK_RIM_TOLERANCE, at_rest, extent_along, get_object, in_any_container, inside,
                                on_top_of)
from bcz_lib.tasks import SKILLS, Task, get_task
from bcz_lib.world_state import ObjectState, WorldState

LIFT_HEIGHT = 0.05
TABLE_PLACE_MIN_DISPLACEMENT = 0.10
PUSH_MIN_DISPLACEMENT = 0.15
PUSH_MAX_LIFT = 0.03
HELD_DEBOUNCE_STEPS = 3
PUSH_HELD_MIN_LIFT = 0.005
DRAG_MIN_DISPLACEMENT = 0.15
DRAG_MAX_LIFT = 0.05
KNOCK_OVER_TILT = math.radians(60.0)
KNOCK_OVER_MIN_CHANGE = math.radians(45.0)
UPRIGHT_TILT = math.radians(15.0)
LYING_TILT = math.radians(45.0)
WIPE_MIN_PATH = 0.20
WIPE_MAX_STEP = 0.10
CIRCLE_MIN_TURN = 2.0 * math.pi * 5.0 / 6.0
CIRCLE_MIN_RADIUS = 0.04
CIRCLE_SAMPLE_STEP = 0.01
CIRCLE_MAX_TURN_STEP = math.radians(90.0)
CIRCLE_MAX_RESIDUAL = 0.25
CIRCLE_MAX_CANDIDATES = 48
UPRIGHT_AXIS_COS = math.cos(math.radians(45.0))

#: The contact name of the table (the ``"table surface"`` target's geometry).
TABLE = "table"
GRIPPER = "gripper"


def _xy(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=float)[:2]


# --------------------------------------------------------------------------- #
# Detectors
# --------------------------------------------------------------------------- #


class SuccessDetector:
    """Base class: ``reset(state)`` once, then ``update(state) -> bool`` every control step.

    ``update`` returns whether the task is done at this step; ``succeeded``
    latches True after the first successful step. ``diagnostics`` holds the
    measured quantities of the last step (for plots and debugging). Calling
    ``update`` before ``reset`` resets on that first state.
    """

    def __init__(self, task: Task) -> None:
        self.task = task
        self.succeeded = False
        self.diagnostics: dict[str, float] = {}
        self._initial: WorldState | None = None

    def reset(self, state: WorldState) -> None:
        """Remember ``state`` as the episode's initial state and clear all progress."""
        for name in self._names():
            get_object(state, name)
        self._initial = state
        self.succeeded = False
        self.diagnostics = {}
        self._reset(state)

    def update(self, state: WorldState) -> bool:
        """True when the task is done at this step (also latches ``succeeded``)."""
        if self._initial is None:
            self.reset(state)
        done = bool(self._update(state))
        self.succeeded = self.succeeded or done
        return done

    # subclasses
    def _names(self) -> tuple[str, ...]:
        names = list(self.task.objects)
        if self.task.target not in (None, TABLE_SURFACE):
            names.append(self.task.target)  # type: ignore[arg-type]
        return tuple(names)

    def _reset(self, state: WorldState) -> None:
        pass

    def _update(self, state: WorldState) -> bool:
        raise NotImplementedError

    @property
    def initial(self) -> WorldState:
        """The state passed to :meth:`reset`."""
        if self._initial is None:
            raise RuntimeError("call reset(state) first")
        return self._initial

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.task.sentence!r}, succeeded={self.succeeded})"


class _SingleObject(SuccessDetector):
    """Detectors that follow the task's first object from its initial pose."""

    def _reset(self, state: WorldState) -> None:
        self.name = self.task.objects[0]
        start = get_object(state, self.name)
        self.z0 = float(start.pos[2])
        self.xy0 = _xy(start.pos).copy()
        self.tilt0 = start.tilt
        self.max_lift = 0.0

    def _track(self, state: WorldState) -> tuple[ObjectState, float, float]:
        """(object, lift above the initial height, xy displacement); updates ``max_lift``."""
        obj = get_object(state, self.name)
        lift = float(obj.pos[2]) - self.z0
        self.max_lift = max(self.max_lift, lift)
        displacement = float(np.linalg.norm(_xy(obj.pos) - self.xy0))
        self.diagnostics.update(lift=lift, max_lift=self.max_lift, displacement=displacement)
        return obj, lift, displacement


class GraspDetector(_SingleObject):
    """grasp ("pick up X"): X is more than :data:`LIFT_HEIGHT` above its initial height and held."""

    def _update(self, state: WorldState) -> bool:
        _, lift, _ = self._track(state)
        return lift > LIFT_HEIGHT and state.held(self.name)


class PlaceInDetector(_SingleObject):
    """pick-place "in" a container: X is :func:`inside` the target, released and at rest."""

    def _update(self, state: WorldState) -> bool:
        obj, _, _ = self._track(state)
        container = get_object(state, self.task.target)  # type: ignore[arg-type]
        is_inside = inside(obj, container)
        self.diagnostics["inside"] = float(is_inside)
        return is_inside and not state.touching(self.name, GRIPPER) and at_rest(obj)


class PlaceOnTableDetector(_SingleObject):
    """pick-place "in table surface": X was lifted once, now rests on the table elsewhere.

    X was lifted more than :data:`LIFT_HEIGHT` at some step; now it touches the
    table, not the gripper, is in no container, is at rest, and lies more than
    :data:`TABLE_PLACE_MIN_DISPLACEMENT` (xy) from where it started.
    """

    def _update(self, state: WorldState) -> bool:
        obj, _, displacement = self._track(state)
        return (
            self.max_lift > LIFT_HEIGHT
            and displacement > TABLE_PLACE_MIN_DISPLACEMENT
            and state.touching(self.name, TABLE)
            and not state.touching(self.name, GRIPPER)
            and at_rest(obj)
            and not in_any_container(state, self.name)
        )


class PlaceOnDetector(_SingleObject):
    """pick-place "on" an object: X touches the target, its centre over the target's footprint and above it, released, at rest."""

    def _update(self, state: WorldState) -> bool:
        obj, _, _ = self._track(state)
        target = get_object(state, self.task.target)  # type: ignore[arg-type]
        return (
            state.touching(self.name, target.name)
            and on_top_of(obj, target)
            and not state.touching(self.name, GRIPPER)
            and at_rest(obj)
        )


class PlaceOverDetector(_SingleObject):
    """pick-place "over" ("place the ceramic cup over the eraser"): the cup covers the target.

    The cup's axis is vertical (upright or upside down, :data:`UPRIGHT_AXIS_COS`);
    the target's centre is within the cup's footprint (its inner radius, else its
    smaller half width) in xy; the cup is around the target (the target's centre
    within the cup's height) or touching it; the cup is released and at rest.
    """

    def _update(self, state: WorldState) -> bool:
        cup, _, _ = self._track(state)
        target = get_object(state, self.task.target)  # type: ignore[arg-type]
        if abs(float(cup.up[2])) < UPRIGHT_AXIS_COS:
            return False
        if cup.container is not None and cup.container.inner_radius is not None:
            radius = cup.container.inner_radius
        else:
            radius = float(min(cup.half_size[0], cup.half_size[1]))
        offset = float(np.linalg.norm(_xy(target.pos) - _xy(cup.pos)))
        around = abs(float(target.pos[2] - cup.pos[2])) < extent_along(cup, np.eye(3))
        self.diagnostics.update(offset=offset, around=float(around))
        return (
            offset < radius
            and (around or state.touching(cup.name, target.name))
            and not state.touching(cup.name, GRIPPER)
            and at_rest(cup)
        )


class PushDetector(_SingleObject):
    """push ("push X across the table"): moved > :data:`PUSH_MIN_DISPLACEMENT` in xy, never lifted > :data:`PUSH_MAX_LIFT`, never grasped.

    "Grasped" = held, and lifted more than :data:`PUSH_HELD_MIN_LIFT`, for
    :data:`HELD_DEBOUNCE_STEPS` consecutive steps.
    """

    def _reset(self, state: WorldState) -> None:
        super()._reset(state)
        self.held_run = 0
        self.grasped = False

    def _update(self, state: WorldState) -> bool:
        _, lift, displacement = self._track(state)
        held = state.held(self.name) and lift > PUSH_HELD_MIN_LIFT
        self.held_run = self.held_run + 1 if held else 0
        self.grasped = self.grasped or self.held_run >= HELD_DEBOUNCE_STEPS
        self.diagnostics["grasped"] = float(self.grasped)
        return displacement > PUSH_MIN_DISPLACEMENT and self.max_lift <= PUSH_MAX_LIFT and not self.grasped


class DragDetector(_SingleObject):
    """drag ("drag X across the table"): moved > :data:`DRAG_MIN_DISPLACEMENT` by the hand, kept low.

    The xy displacement from the start and the xy path travelled while touching
    the gripper both exceed :data:`DRAG_MIN_DISPLACEMENT`; the object was never
    lifted more than :data:`DRAG_MAX_LIFT`.
    """

    def _reset(self, state: WorldState) -> None:
        super()._reset(state)
        self.contact_path = 0.0
        self._last_xy = self.xy0.copy()

    def _update(self, state: WorldState) -> bool:
        obj, _, displacement = self._track(state)
        xy = _xy(obj.pos)
        step = float(np.linalg.norm(xy - self._last_xy))
        if state.touching(self.name, GRIPPER) and step < WIPE_MAX_STEP:
            self.contact_path += step
        self._last_xy = xy.copy()
        self.diagnostics["contact_path"] = self.contact_path
        return (
            displacement > DRAG_MIN_DISPLACEMENT
            and self.contact_path > DRAG_MIN_DISPLACEMENT
            and self.max_lift < DRAG_MAX_LIFT
        )


def knocked_over(start: ObjectState, now: ObjectState) -> bool:
    """True when ``now`` lies tipped over: tilt > :data:`KNOCK_OVER_TILT` and grown by more
    than :data:`KNOCK_OVER_MIN_CHANGE` since ``start`` (the same object at the episode's start).

    The reference solution of chapter 1's exercise; :class:`KnockOverDetector` adds "not held".
    """
    return bool(now.tilt > KNOCK_OVER_TILT and now.tilt - start.tilt > KNOCK_OVER_MIN_CHANGE)


class KnockOverDetector(_SingleObject):
    """knock-over ("knock the X over"): :func:`knocked_over` since the start, and not held."""

    def _update(self, state: WorldState) -> bool:
        obj, _, _ = self._track(state)
        self.diagnostics["tilt"] = obj.tilt
        return knocked_over(get_object(self.initial, self.name), obj) and not state.held(self.name)


class StandUprightDetector(_SingleObject):
    """stand-upright ("stand the bottle upright"): tilt < :data:`UPRIGHT_TILT`, on the table, released, at rest.

    The object must have been lying (tilt > :data:`LYING_TILT`) at some step
    since the reset; the scene starts it lying down.
    """

    def _reset(self, state: WorldState) -> None:
        super()._reset(state)
        self.was_lying = self.tilt0 > LYING_TILT

    def _update(self, state: WorldState) -> bool:
        obj, _, _ = self._track(state)
        self.was_lying = self.was_lying or obj.tilt > LYING_TILT
        self.diagnostics.update(tilt=obj.tilt, was_lying=float(self.was_lying))
        return (
            self.was_lying
            and obj.tilt < UPRIGHT_TILT
            and state.touching(self.name, TABLE)
            and not state.touching(self.name, GRIPPER)
            and at_rest(obj)
        )


class WipeDetector(SuccessDetector):
    """wipe ("wipe Y with X"): the tool X, touching the gripper and the target, travels > :data:`WIPE_MIN_PATH`.

    The path is the tool's xy motion relative to the target (pushing a bowl
    around is not wiping it), summed over consecutive steps in contact. For the
    ``"table surface"`` target the contact is with ``"table"``.
    """

    def _reset(self, state: WorldState) -> None:
        self.tool = self.task.objects[0]
        self.target = TABLE if self.task.target in (None, TABLE_SURFACE) else self.task.target
        self.path = 0.0
        self._last: np.ndarray | None = None

    def _relative_xy(self, state: WorldState) -> np.ndarray:
        xy = _xy(get_object(state, self.tool).pos)
        if self.target != TABLE:
            xy = xy - _xy(get_object(state, self.target).pos)  # type: ignore[arg-type]
        return xy

    def _update(self, state: WorldState) -> bool:
        in_contact = state.touching(self.tool, GRIPPER) and state.touching(self.tool, self.target)  # type: ignore[arg-type]
        if in_contact:
            xy = self._relative_xy(state)
            if self._last is not None:
                step = float(np.linalg.norm(xy - self._last))
                if step < WIPE_MAX_STEP:
                    self.path += step
            self._last = xy
        else:
            self._last = None
        self.diagnostics.update(path=self.path, in_contact=float(in_contact))
        return self.path > WIPE_MIN_PATH


class StackDetector(SuccessDetector):
    """stack ("stack cups/bowls on top of each other", "... into tray"): one chain of all the objects.

    Some order (bottom to top) of the task's objects where each object is in
    the one below: centre inside its opening and above its floor, lowest point
    at most :data:`STACK_RIM_TOLERANCE` above its rim (nested, or resting on the
    rim), and touching it. For "into tray" the bottom object is :func:`inside`
    the tray. Every object is released and at rest.
    """

    def _reset(self, state: WorldState) -> None:
        self.orders = tuple(itertools.permutations(self.task.objects))

    def _update(self, state: WorldState) -> bool:
        names = self.task.objects
        objs = {name: get_object(state, name) for name in names}
        if any(state.touching(n, GRIPPER) or not at_rest(o) for n, o in objs.items()):
            return False
        # link[(upper, lower)]: upper nests in, or rests on the rim of, lower and touches it
        link = {
            (a, b): state.touching(a, b) and inside(objs[a], objs[b], rim_tolerance=STACK_RIM_TOLERANCE)
            for a in names
            for b in names
            if a != b
        }
        tray = get_object(state, self.task.target) if self.task.target is not None else None
        for order in self.orders:  # bottom to top
            if not all(link[(order[i + 1], order[i])] for i in range(len(order) - 1)):
                continue
            if tray is not None and not inside(objs[order[0]], tray):
                continue
            self.diagnostics["bottom"] = float(names.index(order[0]))
            return True
        return False


class CircleDetector(SuccessDetector):
    """circle ("move the arm in a circular motion", "drag the ceramic bowl in a circle").

    Follows the end effector's xy path (or the object's, while it touches the
    gripper), re-sampled every :data:`CIRCLE_SAMPLE_STEP`, with a
    :class:`~bcz_lib.circle_fit.CircleFit`: a least-squares circle fitted to
    every recent part of the path, and that part's winding angle about its
    centre. Success when some recent part of the path

    * winds more than :data:`CIRCLE_MIN_TURN` (either direction),
    * at a mean distance from the centre above :data:`CIRCLE_MIN_RADIUS`,
    * and is circular: ``max |distance - radius| / radius`` below
      :data:`CIRCLE_MAX_RESIDUAL`.

    Steps sweeping more than :data:`CIRCLE_MAX_TURN_STEP` (a jump across the
    centre) are skipped; at most :data:`CIRCLE_MAX_CANDIDATES` parts are fitted
    per new sample.
    """

    def _reset(self, state: WorldState) -> None:
        self.name = self.task.objects[0] if self.task.objects else None
        self.fit = CircleFit(min_radius=CIRCLE_MIN_RADIUS, max_residual=CIRCLE_MAX_RESIDUAL,
                             max_turn_step=CIRCLE_MAX_TURN_STEP, max_candidates=CIRCLE_MAX_CANDIDATES)

    def _point(self, state: WorldState) -> np.ndarray | None:
        if self.name is None:
            return _xy(state.ee_pos)
        if not state.touching(self.name, GRIPPER):
            return None
        return _xy(get_object(state, self.name).pos)

    def _update(self, state: WorldState) -> bool:
        p = self._point(state)
        fit = self.fit
        if p is not None and (fit.n == 0 or float(np.linalg.norm(p - fit.last)) >= CIRCLE_SAMPLE_STEP):
            fit.add(p)
        self.diagnostics.update(winding=fit.winding, radius=fit.radius, residual=fit.residual, samples=float(fit.n))
        return abs(fit.winding) > CIRCLE_MIN_TURN


#: The detector class of every skill (pick-place dispatches on relation and target).
SKILL_DETECTORS: dict[str, type[SuccessDetector]] = {
    "grasp": GraspDetector,
    "pick-place": PlaceInDetector,
    "push": PushDetector,
    "drag": DragDetector,
    "knock-over": KnockOverDetector,
    "stand-upright": StandUprightDetector,
    "wipe": WipeDetector,
    "stack": StackDetector,
    "circle": CircleDetector,
}
assert set(SKILL_DETECTORS) == set(SKILLS)

_PLACE_DETECTORS: dict[str, type[SuccessDetector]] = {
    "in": PlaceInDetector,
    "on": PlaceOnDetector,
    "over": PlaceOverDetector,
}


def detector_for(task: Task | str) -> SuccessDetector:
    """A fresh success detector for ``task`` (a :class:`Task` or one of the 128 sentences)."""
    task = get_task(task)
    if task.skill == "pick-place":
        if task.target == TABLE_SURFACE:
            return PlaceOnTableDetector(task)
        return _PLACE_DETECTORS[task.relation or "in"](task)
    try:
        return SKILL_DETECTORS[task.skill](task)
    except KeyError:
        raise ValueError(f"no success detector for skill {task.skill!r}") from None


def evaluate(task: Task | str, states: Iterable[WorldState]) -> bool:
    """Run ``task``'s detector over a sequence of states (the first one resets it); True if any step succeeded."""
    detector = detector_for(task)
    iterator = iter(states)
    first = next(iterator, None)
    if first is None:
        return False
    detector.reset(first)
    detector.update(first)
    for state in iterator:
        detector.update(state)
    return detector.succeeded


__all__ = [
    "SuccessDetector",
    "GraspDetector",
    "PlaceInDetector",
    "PlaceOnTableDetector",
    "PlaceOnDetector",
    "PlaceOverDetector",
    "PushDetector",
    "DragDetector",
    "KnockOverDetector",
    "StandUprightDetector",
    "WipeDetector",
    "StackDetector",
    "CircleDetector",
    "SKILL_DETECTORS",
    "detector_for",
    "evaluate",
]
