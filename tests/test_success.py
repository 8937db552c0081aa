"""Success detectors on hand-built WorldStates: a positive and negatives per skill (chapter 1; App. B)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bcz_lib import success
from bcz_lib.sim.objects import object_spec
from bcz_lib.world_state import ObjectState, WorldState
from bcz_lib.tasks import all_tasks, get_task

UP = (1.0, 0.0, 0.0, 0.0)


def quat(axis, angle: float) -> tuple[float, ...]:
    """(w, x, y, z) of a rotation by ``angle`` about ``axis``."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return (math.cos(angle / 2), *(a * math.sin(angle / 2)))


LYING = quat((1, 0, 0), math.pi / 2)  # body z axis horizontal
UPSIDE_DOWN = quat((1, 0, 0), math.pi)


def obj(name: str, x: float = 0.5, y: float = 0.0, z: float | None = None, q=UP, vel=(0.0, 0.0, 0.0)) -> ObjectState:
    """An object with the scene's real half size and container; ``z`` defaults to resting upright on the table."""
    spec = object_spec(name)
    half = np.asarray(spec.half_size, float)
    if z is None:
        rot = ObjectState(name, np.zeros(3), np.asarray(q, float), np.zeros(3), half).rotation
        z = float(np.abs(rot[2]) @ half)  # lowest point on the table (z = 0)
    return ObjectState(name, np.array([x, y, z], float), np.asarray(q, float), np.asarray(vel, float), half, spec.container)


def inside_pos(content: str, container: ObjectState) -> tuple[float, float, float]:
    """Where ``content`` rests upright on ``container``'s inner floor (centred)."""
    c = container.container
    h = float(object_spec(content).half_size[2])
    return float(container.pos[0]), float(container.pos[1]), float(container.pos[2]) + c.floor_z + h


def world(*objects: ObjectState, contacts=(), ee=(0.5, 0.0, 0.3)) -> WorldState:
    return WorldState(
        objects={o.name: o for o in objects},
        ee_pos=np.asarray(ee, float),
        ee_quat=np.asarray(UP, float),
        gripper_opening=0.04,
        contacts=frozenset(frozenset(pair) for pair in contacts),
    )


def run(task: str, states) -> bool:
    return success.evaluate(task, states)


def last(task: str, states) -> bool:
    """The verdict at the final step (after all the others were fed)."""
    detector = success.detector_for(task)
    detector.reset(states[0])
    verdicts = [detector.update(s) for s in states]
    return verdicts[-1]


# --------------------------------------------------------------------------- #
# grasp
# --------------------------------------------------------------------------- #

GRASP = "pick up the ceramic cup"


def test_grasp_lifted_and_held():
    start = world(obj("ceramic cup"), contacts=[("ceramic cup", "table")])
    lifted = world(obj("ceramic cup", z=0.15), contacts=[("ceramic cup", "gripper")])
    assert run(GRASP, [start, lifted])


@pytest.mark.parametrize(
    "z, contacts",
    [
        (0.15, []),  # lifted but not touching the gripper (falling, thrown)
        (0.048 + 0.03, [("ceramic cup", "gripper")]),  # held but only 3 cm up
        (0.048, [("ceramic cup", "gripper"), ("ceramic cup", "table")]),  # touched on the table
        (0.15, [("ceramic cup", "gripper"), ("ceramic cup", "table")]),  # contact says it is on the table
    ],
)
def test_grasp_negatives(z, contacts):
    start = world(obj("ceramic cup"), contacts=[("ceramic cup", "table")])
    assert not run(GRASP, [start, world(obj("ceramic cup", z=z), contacts=contacts)])


def test_grasp_is_relative_to_the_initial_height():
    # the cup starts on top of the tray, 3 cm up; lifting it 4 cm more is not enough
    start = world(obj("ceramic cup", z=0.078))
    assert not run(GRASP, [start, world(obj("ceramic cup", z=0.118), contacts=[("ceramic cup", "gripper")])])
    assert run(GRASP, [start, world(obj("ceramic cup", z=0.14), contacts=[("ceramic cup", "gripper")])])


# --------------------------------------------------------------------------- #
# pick-place "in"
# --------------------------------------------------------------------------- #

IN_BOWL = "place the pepper in the ceramic bowl"


def _bowl_scene(pepper: ObjectState, contacts=(), bowl: ObjectState | None = None) -> WorldState:
    bowl = bowl if bowl is not None else obj("ceramic bowl", x=0.6, y=0.1)
    return world(pepper, bowl, contacts=contacts)


def test_place_in_bowl():
    bowl = obj("ceramic bowl", x=0.6, y=0.1)
    start = _bowl_scene(obj("pepper", x=0.4, y=-0.1))
    placed = _bowl_scene(obj("pepper", *inside_pos("pepper", bowl)), [("pepper", "ceramic bowl")], bowl)
    assert run(IN_BOWL, [start, placed])
    off_centre = obj("pepper", 0.6 + 0.04, 0.1 - 0.03, inside_pos("pepper", bowl)[2])
    assert run(IN_BOWL, [start, _bowl_scene(off_centre, [("pepper", "ceramic bowl")], bowl)])


def test_place_in_negatives():
    bowl = obj("ceramic bowl", x=0.6, y=0.1)
    x, y, z = inside_pos("pepper", bowl)
    start = _bowl_scene(obj("pepper", x=0.4, y=-0.1))
    held_inside = _bowl_scene(obj("pepper", x, y, z), [("pepper", "gripper"), ("pepper", "ceramic bowl")], bowl)
    held_above = _bowl_scene(obj("pepper", x, y, z + 0.15), [("pepper", "gripper")], bowl)
    falling_in = _bowl_scene(obj("pepper", x, y, z + 0.01, vel=(0, 0, -0.5)), [], bowl)
    hovering = _bowl_scene(obj("pepper", x, y, z + 0.08), [], bowl)  # above the rim (dropped, mid-air)
    beside = _bowl_scene(obj("pepper", x + 0.12, y), [("pepper", "table")], bowl)
    under = _bowl_scene(obj("pepper", x, y, z - 0.05), [], bowl)  # below the floor
    tipped_bowl = obj("ceramic bowl", x=0.6, y=0.1, q=LYING)
    in_tipped = _bowl_scene(obj("pepper", x, y, float(tipped_bowl.pos[2])), [], tipped_bowl)
    for state in (held_inside, held_above, falling_in, hovering, beside, under, in_tipped):
        assert not run(IN_BOWL, [start, state])


def test_held_object_is_not_placed_until_released():
    bowl = obj("ceramic bowl", x=0.6, y=0.1)
    x, y, z = inside_pos("pepper", bowl)
    detector = success.detector_for(IN_BOWL)
    detector.reset(_bowl_scene(obj("pepper", x=0.4)))
    assert not detector.update(_bowl_scene(obj("pepper", x, y, z), [("pepper", "gripper")], bowl))
    assert detector.update(_bowl_scene(obj("pepper", x, y, z), [("pepper", "ceramic bowl")], bowl))
    assert detector.succeeded


def test_place_in_cup_and_tall_objects():
    cup = obj("ceramic cup", x=0.55)
    start = world(obj("eraser", x=0.4), cup)
    assert run("place the eraser in the ceramic cup", [start, world(obj("eraser", *inside_pos("eraser", cup)), cup)])
    bowl = obj("ceramic bowl", x=0.6)
    bottle = obj("bottle", *inside_pos("bottle", bowl))  # a bottle standing in a bowl sticks out far above the rim
    assert run("place the bottle in the ceramic bowl", [world(obj("bottle", x=0.3), bowl), world(bottle, bowl)])
    cup_in_bowl = obj("ceramic cup", *inside_pos("ceramic cup", bowl))
    assert run("place the ceramic cup in the ceramic bowl", [world(obj("ceramic cup", x=0.3), bowl), world(cup_in_bowl, bowl)])


def test_place_in_tray_uses_the_tray_frame():
    task = "place sponge in tray"
    tray = obj("tray", x=0.5, y=0.0)
    z = inside_pos("sponge", tray)[2]
    start = world(obj("sponge", x=0.3, y=0.3), tray)
    assert run(task, [start, world(obj("sponge", 0.5, 0.09, z), tray)])  # within the 10.2 cm half width
    turned = obj("tray", x=0.5, y=0.0, q=quat((0, 0, 1), math.pi / 2))
    assert run(task, [start, world(obj("sponge", 0.5, 0.12, z), turned)])  # along the turned tray's long side
    assert not run(task, [start, world(obj("sponge", 0.5, 0.12, z), tray)])  # across the unturned tray: outside
    assert not run(task, [start, world(obj("sponge", 0.5 + 0.14, 0.0, z), turned)])


# --------------------------------------------------------------------------- #
# pick-place "in table surface"
# --------------------------------------------------------------------------- #

ON_TABLE = "place eraser in table surface"


def _table_states(end: ObjectState, end_contacts, lift: float = 0.12) -> list[WorldState]:
    start = world(obj("eraser", x=0.4), contacts=[("eraser", "table")])
    carried = world(obj("eraser", x=0.45, z=0.017 + lift), contacts=[("eraser", "gripper")])
    return [start, carried, world(end, contacts=end_contacts)]


def test_place_in_table_surface():
    assert run(ON_TABLE, _table_states(obj("eraser", x=0.55), [("eraser", "table")]))


def test_place_in_table_surface_negatives():
    # slid, never lifted
    assert not run(ON_TABLE, _table_states(obj("eraser", x=0.55), [("eraser", "table")], lift=0.02))
    # put back where it was
    assert not run(ON_TABLE, _table_states(obj("eraser", x=0.43), [("eraser", "table")]))
    # still in the hand
    assert not run(ON_TABLE, _table_states(obj("eraser", x=0.55), [("eraser", "table"), ("eraser", "gripper")]))
    # still moving
    assert not run(ON_TABLE, _table_states(obj("eraser", x=0.55, vel=(0.3, 0, 0)), [("eraser", "table")]))
    # on something else, not the table
    assert not run(ON_TABLE, _table_states(obj("eraser", x=0.55, z=0.05), []))
    # dropped into a container (even if a contact with the table is reported)
    tray = obj("tray", x=0.6)
    in_tray = obj("eraser", *inside_pos("eraser", tray))
    states = _table_states(in_tray, [("eraser", "table")])
    states = [WorldState({**s.objects, "tray": tray}, s.ee_pos, s.ee_quat, s.gripper_opening, s.contacts) for s in states]
    assert not run(ON_TABLE, states)


# --------------------------------------------------------------------------- #
# pick-place "on" and "over"
# --------------------------------------------------------------------------- #

ON_SPONGE = "place the eraser on the white sponge"


def test_place_on():
    sponge = obj("white sponge", x=0.6)
    top = float(sponge.pos[2] + sponge.half_size[2])
    start = world(obj("eraser", x=0.4), sponge)
    on = world(obj("eraser", 0.61, 0.01, top + 0.017), sponge, contacts=[("eraser", "white sponge")])
    assert run(ON_SPONGE, [start, on])


def test_place_on_negatives():
    sponge = obj("white sponge", x=0.6)
    top = float(sponge.pos[2] + sponge.half_size[2])
    start = world(obj("eraser", x=0.4), sponge)
    beside = world(obj("eraser", x=0.6 + 0.065), sponge, contacts=[("eraser", "white sponge"), ("eraser", "table")])
    held_on = world(obj("eraser", 0.6, 0, top + 0.017), sponge, contacts=[("eraser", "white sponge"), ("eraser", "gripper")])
    above = world(obj("eraser", 0.6, 0, top + 0.06), sponge)  # over it but not touching
    under = world(obj("eraser", 0.6, 0, 0.017), obj("white sponge", 0.6, 0, 0.05), contacts=[("eraser", "white sponge")])
    for state in (beside, held_on, above, under):
        assert not run(ON_SPONGE, [start, state])


OVER = "place the ceramic cup over the eraser"


def test_place_over():
    eraser = obj("eraser", x=0.6)
    start = world(obj("ceramic cup", x=0.4), eraser)
    covering = world(obj("ceramic cup", 0.6, 0.0, q=UPSIDE_DOWN), eraser,
                     contacts=[("ceramic cup", "table"), ("ceramic cup", "eraser")])
    assert run(OVER, [start, covering])
    covering_no_contact = world(obj("ceramic cup", 0.61, 0.01, q=UPSIDE_DOWN), eraser, contacts=[("ceramic cup", "table")])
    assert run(OVER, [start, covering_no_contact])  # around it is enough


def test_place_over_negatives():
    eraser = obj("eraser", x=0.6)
    start = world(obj("ceramic cup", x=0.4), eraser)
    beside = world(obj("ceramic cup", 0.7, 0.0, q=UPSIDE_DOWN), eraser, contacts=[("ceramic cup", "eraser")])
    held = world(obj("ceramic cup", 0.6, 0.0, q=UPSIDE_DOWN), eraser, contacts=[("ceramic cup", "gripper")])
    lying = world(obj("ceramic cup", 0.6, 0.0, q=LYING), eraser, contacts=[("ceramic cup", "eraser")])
    high_above = world(obj("ceramic cup", 0.6, 0.0, z=0.3, q=UPSIDE_DOWN), eraser)
    for state in (beside, held, lying, high_above):
        assert not run(OVER, [start, state])


# --------------------------------------------------------------------------- #
# push and drag
# --------------------------------------------------------------------------- #

PUSH = "push the eraser across the table"


def _slide(n: int, dist: float, lift: float = 0.0, contacts=(("eraser", "gripper"), ("eraser", "table"))):
    return [world(obj("eraser", x=0.4 + dist * k / (n - 1), z=0.017 + (lift if 0 < k < n - 1 else 0.0)), contacts=contacts)
            for k in range(n)]


def test_push_across_the_table():
    assert run(PUSH, _slide(10, 0.2))
    flicker = _slide(10, 0.2)
    flicker[4] = world(flicker[4].objects["eraser"], contacts=[("eraser", "gripper")])  # one step off the table
    assert run(PUSH, flicker)


def test_pushing_by_lifting_fails():
    assert not run(PUSH, _slide(10, 0.2, lift=0.10, contacts=[("eraser", "gripper")]))  # carried
    assert not run(PUSH, _slide(10, 0.2, lift=0.02, contacts=[("eraser", "gripper")]))  # grasped, kept low
    assert not run(PUSH, _slide(10, 0.2, lift=0.05, contacts=[("eraser", "table")]))  # tossed 5 cm up
    assert not run(PUSH, _slide(10, 0.10))  # not far enough


DRAG = "drag the pepper across the table"


def _drag(n: int, dist: float, lift: float, contacts=(("pepper", "gripper"),)):
    states = [world(obj("pepper", x=0.4), contacts=[("pepper", "table")])]
    states += [world(obj("pepper", x=0.4 + dist * k / n, z=0.04 + lift), contacts=contacts) for k in range(1, n + 1)]
    return states


def test_drag_across_the_table():
    assert run(DRAG, _drag(10, 0.2, lift=0.01))
    assert run(DRAG, _drag(10, 0.2, lift=0.0, contacts=[("pepper", "gripper"), ("pepper", "table")]))


def test_drag_negatives():
    assert not run(DRAG, _drag(10, 0.2, lift=0.08))  # carried high
    assert not run(DRAG, _drag(10, 0.2, lift=0.0, contacts=[("pepper", "table")]))  # moved without the hand
    assert not run(DRAG, _drag(10, 0.1, lift=0.01))  # not far enough


# --------------------------------------------------------------------------- #
# knock over and stand upright
# --------------------------------------------------------------------------- #

KNOCK = "knock the bottle over"


def test_knock_over():
    start = world(obj("bottle"), contacts=[("bottle", "table")])
    tilted = [world(obj("bottle", q=quat((1, 0, 0), math.radians(a))), contacts=[("bottle", "table")]) for a in (20, 50, 90)]
    assert not run(KNOCK, [start, *tilted[:2]])
    assert run(KNOCK, [start, *tilted])


def test_knock_over_negatives():
    lying = world(obj("bottle", q=LYING), contacts=[("bottle", "table")])
    assert not run(KNOCK, [lying, lying])  # started lying: nothing was knocked over
    start = world(obj("bottle"), contacts=[("bottle", "table")])
    in_hand = world(obj("bottle", z=0.2, q=LYING), contacts=[("bottle", "gripper")])
    assert not run(KNOCK, [start, in_hand])  # tilted in the hand is not knocked over


STAND = "stand the bottle upright"


def test_stand_upright():
    start = world(obj("bottle", q=LYING), contacts=[("bottle", "table")])
    up = world(obj("bottle", q=quat((1, 0, 0), math.radians(5))), contacts=[("bottle", "table")])
    assert run(STAND, [start, up])


def test_stand_upright_negatives():
    start = world(obj("bottle", q=LYING), contacts=[("bottle", "table")])
    held = world(obj("bottle"), contacts=[("bottle", "table"), ("bottle", "gripper")])
    leaning = world(obj("bottle", q=quat((0, 1, 0), math.radians(30))), contacts=[("bottle", "table")])
    wobbling = world(obj("bottle", vel=(0.2, 0, 0)), contacts=[("bottle", "table")])
    in_air = world(obj("bottle", z=0.3))
    for state in (held, leaning, wobbling, in_air):
        assert not run(STAND, [start, state])


# --------------------------------------------------------------------------- #
# wipe
# --------------------------------------------------------------------------- #

WIPE_TABLE = "wipe the white sponge on the table"


def _strokes(tool: str, n: int, amplitude: float, contacts, target: ObjectState | None = None, target_follows=False):
    """Back-and-forth strokes of ``tool`` along x (amplitude per stroke, 5 steps a stroke)."""
    states = []
    for k in range(n):
        phase = (k % 10) / 5.0
        dx = amplitude * (phase if phase <= 1 else 2 - phase)
        tool_obj = obj(tool, x=0.5 + dx, z=0.03)
        objs = [tool_obj]
        if target is not None:
            objs.append(obj(target.name, x=float(target.pos[0]) + (dx if target_follows else 0.0), y=float(target.pos[1])))
        states.append(world(*objs, contacts=contacts))
    return states


def test_wipe_table():
    contacts = [("white sponge", "gripper"), ("white sponge", "table")]
    assert run(WIPE_TABLE, _strokes("white sponge", 30, 0.06, contacts))  # ~35 cm of strokes


def test_wipe_table_negatives():
    assert not run(WIPE_TABLE, _strokes("white sponge", 30, 0.06, [("white sponge", "gripper")]))  # in the air
    assert not run(WIPE_TABLE, _strokes("white sponge", 30, 0.06, [("white sponge", "table")]))  # not in hand
    assert not run(WIPE_TABLE, _strokes("white sponge", 8, 0.03, [("white sponge", "gripper"), ("white sponge", "table")]))


def test_wipe_a_bowl():
    task = "wipe purple bowl with sponge"
    bowl = obj("purple bowl", x=0.5)
    contacts = [("sponge", "gripper"), ("sponge", "purple bowl")]
    assert run(task, _strokes("sponge", 30, 0.06, contacts, bowl))
    # shoving the bowl along with the sponge is not wiping it
    assert not run(task, _strokes("sponge", 30, 0.06, contacts, bowl, target_follows=True))
    # rubbing the table next to the bowl is not wiping the bowl
    assert not run(task, _strokes("sponge", 30, 0.06, [("sponge", "gripper"), ("sponge", "table")], bowl))


# --------------------------------------------------------------------------- #
# stack
# --------------------------------------------------------------------------- #

STACK_BOWLS = "stack bowls on top of each other"


def _nested(upper: str, lower: ObjectState) -> ObjectState:
    return obj(upper, *inside_pos(upper, lower))


def _on_rim(upper: str, lower: ObjectState) -> ObjectState:
    top = float(lower.pos[2] + lower.container.floor_z + lower.container.wall_height)
    return obj(upper, float(lower.pos[0]), float(lower.pos[1]), top + float(object_spec(upper).half_size[2]))


def test_stack_bowls():
    start = world(obj("purple bowl", x=0.4), obj("red bowl", x=0.6))
    purple = obj("purple bowl", x=0.5)
    stacked = world(purple, _nested("red bowl", purple), contacts=[("red bowl", "purple bowl")])
    assert run(STACK_BOWLS, [start, stacked])
    red = obj("red bowl", x=0.5)  # the other order: purple bowl resting on the red one's rim
    assert run(STACK_BOWLS, [start, world(red, _on_rim("purple bowl", red), contacts=[("red bowl", "purple bowl")])])


def test_stack_bowls_negatives():
    start = world(obj("purple bowl", x=0.4), obj("red bowl", x=0.6))
    purple = obj("purple bowl", x=0.5)
    nested = _nested("red bowl", purple)
    held = world(purple, nested, contacts=[("red bowl", "purple bowl"), ("red bowl", "gripper")])
    apart = world(purple, obj("red bowl", x=0.7), contacts=[])
    no_contact = world(purple, obj("red bowl", 0.5, 0.0, float(nested.pos[2]) + 0.06))  # hovering above
    for state in (held, apart, no_contact):
        assert not run(STACK_BOWLS, [start, state])


def test_stack_cups_any_order_and_into_tray():
    start = world(obj("metal cup", x=0.3), obj("plastic cup", x=0.5), obj("paper cup", x=0.7), obj("tray", y=0.3))
    tray = obj("tray", x=0.5, y=0.0)
    bottom = _nested("paper cup", tray)
    middle = _on_rim("plastic cup", bottom)
    top = _on_rim("metal cup", middle)
    contacts = [("paper cup", "tray"), ("plastic cup", "paper cup"), ("metal cup", "plastic cup")]
    in_tray = world(top, middle, bottom, tray, contacts=contacts)
    assert run("stack cups on top of each other", [start, in_tray])
    assert run("stack cups into tray", [start, in_tray])
    # the same tower on the table, next to the tray: stacked, but not into the tray
    b = obj("paper cup", x=0.5, y=0.3)
    m = _on_rim("plastic cup", b)
    t = _on_rim("metal cup", m)
    beside = world(t, m, b, tray, contacts=[("plastic cup", "paper cup"), ("metal cup", "plastic cup")])
    assert run("stack cups on top of each other", [start, beside])
    assert not run("stack cups into tray", [start, beside])
    # only two of the three cups stacked
    partial = world(obj("metal cup", x=0.3), m, b, tray, contacts=[("plastic cup", "paper cup")])
    assert not run("stack cups on top of each other", [start, partial])


# --------------------------------------------------------------------------- #
# circle
# --------------------------------------------------------------------------- #

ARM_CIRCLE = "move the arm in a circular motion"


def _arc(degrees: float, radius: float = 0.06, step_deg: float = 3.0, noise: float = 0.0, sign: float = 1.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    angles = np.radians(np.arange(0.0, degrees + 1e-9, step_deg)) * sign
    states = [world(ee=(0.5, 0.0, 0.3))]  # the arm starts off the circle
    for a in angles:
        p = np.array([0.5 + radius * math.cos(a), radius * math.sin(a), 0.25]) + rng.normal(0, noise, 3)
        states.append(world(ee=p))
    return states


def test_circle_full_turn():
    assert run(ARM_CIRCLE, _arc(360))
    assert run(ARM_CIRCLE, _arc(360, sign=-1))  # clockwise
    assert run(ARM_CIRCLE, _arc(380, noise=0.003, seed=1))  # 3 mm noise per step
    assert run(ARM_CIRCLE, _arc(360, step_deg=15))  # a fast circle, 24 steps


def test_circle_negatives():
    assert not run(ARM_CIRCLE, _arc(200))  # a 200 deg arc is not a circle
    assert not run(ARM_CIRCLE, _arc(280))
    assert not run(ARM_CIRCLE, _arc(720, radius=0.015))  # tiny circles
    hover = [world(ee=np.array([0.5, 0.0, 0.3]) + np.random.default_rng(2).normal(0, 0.004, 3)) for _ in range(200)]
    assert not run(ARM_CIRCLE, hover)  # jitter in place
    line = [world(ee=(0.5 + 0.1 * math.sin(k / 3), 0.0, 0.3)) for k in range(200)]
    assert not run(ARM_CIRCLE, line)  # back and forth along a line


def _approach_then_arc(degrees: float, start_from) -> list[WorldState]:
    """The arm comes straight from ``start_from`` to the circle (radius 6 cm around (0.5, 0)), then traces an arc."""
    begin = np.array([0.56, 0.0])
    states = [world(ee=(*(np.asarray(start_from) + (begin - start_from) * t), 0.3)) for t in np.linspace(0, 1, 15)]
    for a in np.radians(np.arange(0.0, degrees + 1e-9, 3.0)):
        states.append(world(ee=(0.5 + 0.06 * math.cos(a), 0.06 * math.sin(a), 0.3)))
    return states


@pytest.mark.parametrize("start_from", [(0.3, 0.2), (0.7, 0.0), (0.5, 0.0)])
def test_circle_after_a_straight_approach(start_from):
    assert run(ARM_CIRCLE, _approach_then_arc(360, np.array(start_from)))
    assert not run(ARM_CIRCLE, _approach_then_arc(200, np.array(start_from)))


def test_circle_is_tracked_incrementally():
    detector = success.detector_for(ARM_CIRCLE)
    states = _arc(360)
    detector.reset(states[0])
    verdicts = [detector.update(s) for s in states]
    first = verdicts.index(True)
    assert 0.8 * len(states) < first < len(states)  # succeeds near the end of the turn, not before
    assert detector.diagnostics["radius"] == pytest.approx(0.06, rel=0.1)


BOWL_CIRCLE = "drag the ceramic bowl in a circle"


def test_bowl_circle_needs_the_hand():
    def states(contacts):
        out = []
        for a in np.radians(np.arange(0, 366, 4)):
            bowl = obj("ceramic bowl", x=0.5 + 0.07 * math.cos(a), y=0.07 * math.sin(a))
            out.append(world(bowl, contacts=contacts, ee=(0.5, 0.0, 0.3)))
        return out

    assert run(BOWL_CIRCLE, states([("ceramic bowl", "gripper"), ("ceramic bowl", "table")]))
    assert not run(BOWL_CIRCLE, states([("ceramic bowl", "table")]))


# --------------------------------------------------------------------------- #
# the machinery
# --------------------------------------------------------------------------- #


def test_detector_for_every_task_and_relation():
    kinds = {}
    for task in all_tasks():
        kinds.setdefault((task.skill, task.relation, task.target == "table surface"), type(success.detector_for(task)))
    assert kinds[("pick-place", "in", False)] is success.PlaceInDetector
    assert kinds[("pick-place", "in", True)] is success.PlaceOnTableDetector
    assert kinds[("pick-place", "on", False)] is success.PlaceOnDetector
    assert kinds[("pick-place", "over", False)] is success.PlaceOverDetector
    assert kinds[("wipe", None, True)] is success.WipeDetector


def test_update_without_reset_and_latching():
    bowl = obj("ceramic bowl", x=0.6, y=0.1)
    placed = _bowl_scene(obj("pepper", *inside_pos("pepper", bowl)), [], bowl)
    taken = _bowl_scene(obj("pepper", x=0.3), [("pepper", "gripper")], bowl)
    detector = success.detector_for(get_task(IN_BOWL))
    assert detector.update(placed)  # resets on the first state
    assert not detector.update(taken) and detector.succeeded
    detector.reset(taken)
    assert not detector.succeeded


def test_missing_object_is_a_clear_error():
    with pytest.raises(KeyError, match="ceramic bowl"):
        success.detector_for(IN_BOWL).reset(world(obj("pepper")))


def test_evaluate_empty_sequence():
    assert not success.evaluate(IN_BOWL, [])


def test_all_128_detectors_run_on_a_plain_scene():
    """No task is 'done' in a scene where nothing happened."""
    for task in all_tasks():
        names = set(task.objects) | ({task.target} if task.target not in (None, "table surface") else set())
        xs = np.linspace(0.3, 0.8, max(len(names), 1))
        state = world(*(obj(n, x=float(x), y=0.2 * (i % 2)) for i, (n, x) in enumerate(zip(sorted(names), xs))),
                      contacts=[(n, "table") for n in names])
        assert not success.evaluate(task, [state, state, state]), task.sentence
