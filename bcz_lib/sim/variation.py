"""The 12 "robots" and seeded object poses (chapter 1; paper §4 and App. B).

BC-Z collected data on 12 real robots whose cameras, lighting and surroundings
differ a little; the sim's counterpart is a :class:`RobotVariant` selected by an
id in ``0..11``: camera pose jitter, arm and table colours, table texture and
lighting. Variant 0 is the nominal one (no jitter). Every variant is a pure
function of its id, so ``robot=3`` is the same world on every machine.

Object poses are sampled by :func:`sample_layout` from a ``numpy`` generator:
non-overlapping footprints on the table in front of the robot, within reach.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_ROBOTS = 12

#: Nominal head camera: high, behind and to the left of the arm, looking down at the table.
CAMERA_POS = np.array([0.05, 0.5, 0.95])
CAMERA_LOOKAT = np.array([0.55, -0.03, 0.0])
CAMERA_FOVY = 50.0

#: Where objects are placed (x, y ranges, metres; table top is z = 0).
SPAWN_X = (0.38, 0.68)
SPAWN_Y = (-0.28, 0.28)

_TEXTURES = ("flat", "checker", "grid", "flat")


@dataclass(frozen=True)
class RobotVariant:
    """One simulated "robot": what differs between the paper's 12 robots, in sim."""

    id: int
    camera_pos: tuple[float, float, float]
    camera_lookat: tuple[float, float, float]
    camera_fovy: float
    arm_rgba: tuple[float, float, float, float]
    table_rgb1: tuple[float, float, float]
    table_rgb2: tuple[float, float, float]
    table_texture: str  # "flat" | "checker" | "grid"
    light_dir: tuple[float, float, float]
    light_diffuse: float
    ambient: float


def robot_variant(robot: int) -> RobotVariant:
    """The variant with id ``robot`` (0..11), deterministic per id; 0 is nominal."""
    if not isinstance(robot, (int, np.integer)) or not 0 <= int(robot) < N_ROBOTS:
        raise ValueError(f"robot must be an int in 0..{N_ROBOTS - 1}, got {robot!r}")
    robot = int(robot)
    if robot == 0:
        return RobotVariant(0, tuple(CAMERA_POS), tuple(CAMERA_LOOKAT), CAMERA_FOVY, (0.95, 0.95, 0.92, 1.0),
                            (0.62, 0.5, 0.38), (0.55, 0.44, 0.33), "flat", (0.3, 0.2, -1.0), 0.7, 0.35)
    rng = np.random.default_rng(7919 * robot + 17)
    pos = CAMERA_POS + rng.uniform(-0.03, 0.03, 3)
    lookat = CAMERA_LOOKAT + rng.uniform([-0.03, -0.03, 0.0], [0.03, 0.03, 0.0])
    grey = rng.uniform(0.55, 0.98)
    arm = (grey, grey * rng.uniform(0.95, 1.0), grey * rng.uniform(0.9, 1.0), 1.0)
    base = rng.uniform([0.35, 0.3, 0.25], [0.8, 0.7, 0.6])
    rgb2 = np.clip(base * rng.uniform(0.75, 0.95), 0, 1)
    light = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), -1.0])
    return RobotVariant(
        robot, tuple(pos.round(4)), tuple(lookat.round(4)), float(CAMERA_FOVY + rng.uniform(-3, 3)),
        tuple(float(v) for v in arm), tuple(float(v) for v in base), tuple(float(v) for v in rgb2),
        _TEXTURES[robot % len(_TEXTURES)], tuple(float(v) for v in light),
        float(rng.uniform(0.5, 0.85)), float(rng.uniform(0.25, 0.45)),
    )


def yaw_quat(yaw: float) -> np.ndarray:
    """(w, x, y, z) rotation by ``yaw`` about world z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of two (w, x, y, z) quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


#: Lying on its side: body z axis along world x (rotate +90 deg about y).
ON_SIDE = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])


def sample_layout(half_sizes: dict[str, np.ndarray], rng: np.random.Generator, *,
                  lying: frozenset[str] = frozenset(), optional: frozenset[str] = frozenset(),
                  table_height: float = 0.0, clearance: float = 0.015,
                  tries: int = 200) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Non-overlapping resting poses ``{name: (pos, quat)}`` on the table, random yaw.

    Footprints are discs of the bounding box's xy half-diagonal plus ``clearance``.
    The required objects (those not in ``optional``: the task's own) are placed
    first, big ones first, then the ``optional`` ones (distractors); an optional
    object that finds no free spot is left out of the result (a crowded table of
    a tray, two bowls and five distractors has fewer distractors), a required
    one that finds none raises ``RuntimeError``. Objects in ``lying`` rest on
    their side (the "stand upright" tasks). Positions start 2 mm above the
    table; the env lets them settle.
    """
    for attempt in range(LAYOUT_ATTEMPTS):  # an unlucky first placement can block a big object
        try:
            return _sample_layout_once(half_sizes, rng, lying, optional, table_height, clearance, tries)
        except RuntimeError:
            if attempt == LAYOUT_ATTEMPTS - 1:
                raise
    raise AssertionError("unreachable")


LAYOUT_ATTEMPTS = 20


def _sample_layout_once(half_sizes: dict[str, np.ndarray], rng: np.random.Generator, lying: frozenset[str],
                        optional: frozenset[str], table_height: float, clearance: float,
                        tries: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    order = sorted(half_sizes, key=lambda n: (n in optional, -float(np.linalg.norm(half_sizes[n][:2]))))
    placed: list[tuple[np.ndarray, float]] = []
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name in order:
        h = np.asarray(half_sizes[name], float)
        yaw = rng.uniform(-np.pi, np.pi)
        if name in lying:
            quat = quat_mul(yaw_quat(yaw), ON_SIDE)
            radius, z = float(np.hypot(h[2], h[1])), float(h[0])
        else:
            quat = yaw_quat(yaw)
            radius, z = float(np.hypot(h[0], h[1])), float(h[2])
        for _ in range(tries):
            xy = rng.uniform([SPAWN_X[0], SPAWN_Y[0]], [SPAWN_X[1], SPAWN_Y[1]])
            if all(np.linalg.norm(xy - p) >= radius + r + clearance for p, r in placed):
                break
        else:  # crowded: widen the area rather than overlap
            for _ in range(tries):
                xy = rng.uniform([SPAWN_X[0] - 0.08, SPAWN_Y[0] - 0.15], [SPAWN_X[1] + 0.05, SPAWN_Y[1] + 0.15])
                if all(np.linalg.norm(xy - p) >= radius + r + clearance for p, r in placed):
                    break
            else:
                if name in optional:
                    continue
                raise RuntimeError(f"could not place {name!r} without overlap; too many objects")
        placed.append((xy, radius))
        out[name] = (np.array([xy[0], xy[1], table_height + z + 0.002]), quat)
    return out
