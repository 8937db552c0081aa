"""The objects' geometry: every object is a few MuJoCo primitives (chapter 1; paper App. B).

The objects are the paper's two sets (:mod:`bcz_lib.object_sets`, names only);
this module gives each its shape. Shapes are written in a convenient
"authoring" frame (z up, usually the object's base at z = 0); :func:`object_spec`
then shifts every geom so the body origin is the centre of the axis-aligned
bounding box, which is the :class:`~bcz_lib.world_state.WorldState` contract.
Sizes are realistic and graspable by the Panda hand (at most ~8 cm between the
fingers). Containers are hollow: a ring of box walls (8 mm thick, so nothing
tunnels at a 2 ms timestep) on a floor, so things really go inside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# the names this geometry is keyed by, re-exported: readers of the objects (chapter 1) find the sets beside the shapes
from bcz_lib.object_sets import ALL_OBJECTS, OBJECT_SET_1, OBJECT_SET_2, TABLE_SURFACE  # noqa: F401
from bcz_lib.world_state import Container

WALL = 0.008  # container wall and floor thickness, metres


@dataclass(frozen=True)
class Geom:
    """One primitive: MuJoCo ``type`` and ``size`` (MuJoCo's conventions), pose in the object frame."""

    type: str  # "box" | "cylinder" | "sphere" | "capsule" | "ellipsoid"
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    euler: tuple[float, float, float] = (0.0, 0.0, 0.0)  # xyz intrinsic, radians
    rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)

    def rotation(self) -> np.ndarray:
        """3x3 rotation of this geom in the object frame (intrinsic x-y-z Euler)."""
        rx, ry, rz = self.euler
        cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
        mx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
        my = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        mz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        return mx @ my @ mz

    def local_half(self) -> np.ndarray:
        """Half extents of the geom's own bounding box (geom frame)."""
        s = self.size
        if self.type == "box" or self.type == "ellipsoid":
            return np.array(s[:3], float)
        if self.type == "sphere":
            return np.array([s[0]] * 3, float)
        if self.type == "cylinder":
            return np.array([s[0], s[0], s[1]], float)
        if self.type == "capsule":
            return np.array([s[0], s[0], s[1] + s[0]], float)
        raise ValueError(f"unknown geom type {self.type!r}")

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) corners of this geom's bounding box in the object frame."""
        half = np.abs(self.rotation()) @ self.local_half()
        p = np.array(self.pos, float)
        return p - half, p + half

    def volume(self) -> float:
        """Volume, for splitting an object's mass between its geoms."""
        s = self.size
        if self.type == "box":
            return 8 * s[0] * s[1] * s[2]
        if self.type == "sphere":
            return 4 / 3 * math.pi * s[0] ** 3
        if self.type == "ellipsoid":
            return 4 / 3 * math.pi * s[0] * s[1] * s[2]
        if self.type == "cylinder":
            return math.pi * s[0] ** 2 * 2 * s[1]
        return math.pi * s[0] ** 2 * 2 * s[1] + 4 / 3 * math.pi * s[0] ** 3  # capsule

    def shifted(self, offset: np.ndarray) -> "Geom":
        """The same geom moved by ``offset``."""
        return Geom(self.type, self.size, tuple(float(v) for v in np.array(self.pos) + offset),
                    self.euler, self.rgba)


@dataclass(frozen=True)
class ObjectSpec:
    """An object's geometry: geoms (body frame, origin = bounding-box centre), mass, half size, container."""

    name: str
    geoms: tuple[Geom, ...]
    mass: float  # kg
    half_size: np.ndarray = field(compare=False)
    container: Container | None = None
    friction: float = 1.0
    #: Armature (kg m^2) on the free joint's dofs: inertia added isotropically, see :data:`ARMATURE`.
    armature: float = 0.0


def _ring(radius: float, height: float, rgba, n: int, z0: float = 0.0, floor: bool = True) -> list[Geom]:
    """A hollow round container: ``n`` box walls on a circle plus a floor (outer radius ``radius``)."""
    r_mid = radius - WALL / 2
    half_chord = r_mid * math.tan(math.pi / n) + 0.0015  # slight overlap: no gaps between walls
    # Floor: three squares turned by 30 degrees, their corners on the outer radius, so
    # nothing sticks out of the walls and the floor reaches within ~0.82 of the radius
    # (under the walls' inner face for cups, a centimetre short of it for the bowls).
    # Boxes, not a cylinder: MuJoCo's dedicated box-box/box-sphere collisions hold flat
    # things reliably, while a flat cylinder-on-cylinder contact is degenerate and let an
    # apple sink through.
    half_side = (radius - 0.001) / math.sqrt(2.0)
    geoms = [Geom("box", (half_side, half_side, WALL / 2), (0, 0, z0 + WALL / 2), (0, 0, yaw), rgba)
             for yaw in (0.0, math.pi / 6, math.pi / 3)] if floor else []
    base = z0 + 0.001  # walls end 1 mm above the table: only the floor touches it (fewer contacts)
    for k in range(n):
        a = 2 * math.pi * k / n
        geoms.append(Geom("box", (WALL / 2, half_chord, (z0 + height - base) / 2),
                          (r_mid * math.cos(a), r_mid * math.sin(a), (base + z0 + height) / 2), (0, 0, a), rgba))
    return geoms


def _round_container(radius: float, height: float, rgba, n: int) -> tuple[list[Geom], dict]:
    geoms = _ring(radius, height, rgba, n)
    info = dict(inner_radius=radius - WALL, inner_half_xy=None, floor_auth=WALL, rim_auth=height)
    return geoms, info


def _round(radius: float, height: float, rgba, n: int, mass: float) -> tuple[list[Geom], float, dict]:
    """A bowl or cup: (geoms, mass, container info)."""
    geoms, info = _round_container(radius, height, rgba, n)
    return geoms, mass, info


def _authoring() -> dict[str, tuple[list[Geom], float, dict | None]]:
    """Every object's geoms in its authoring frame, its mass, and its container (authoring heights)."""
    out: dict[str, tuple[list[Geom], float, dict | None]] = {}
    white, cream = (0.95, 0.95, 0.93, 1), (0.93, 0.9, 0.82, 1)
    # --- set 1 ---
    out["eraser"] = ([Geom("box", (0.03, 0.016, 0.008), (0, 0, 0.008), rgba=(0.85, 0.85, 0.85, 1)),
                      Geom("box", (0.03, 0.016, 0.009), (0, 0, 0.025), rgba=(0.15, 0.3, 0.75, 1))], 0.05, None)
    out["bottle"] = ([Geom("cylinder", (0.03, 0.065), (0, 0, 0.065), rgba=(0.2, 0.7, 0.35, 1)),
                      Geom("cylinder", (0.02, 0.012), (0, 0, 0.138), rgba=(0.2, 0.7, 0.35, 1)),
                      Geom("cylinder", (0.013, 0.018), (0, 0, 0.165), rgba=(0.2, 0.7, 0.35, 1)),
                      Geom("cylinder", (0.015, 0.008), (0, 0, 0.19), rgba=(0.9, 0.9, 0.9, 1))], 0.2, None)
    g, c = _round_container(0.045, 0.09, white, 12)
    g += [  # the handle: an upright bar and two struts
Geom("box", (0.004, 0.008, 0.026), (0.059, 0, 0.068), rgba=white),
              Geom("box", (0.008, 0.008, 0.004), (0.051, 0, 0.092), rgba=white),
              Geom("box", (0.008, 0.008, 0.004), (0.051, 0, 0.044), rgba=white)]
    out["ceramic cup"] = (g, 0.2, c)
    out["ceramic bowl"] = _round(0.08, 0.055, cream, 16, 0.35)
    out["pepper"] = ([Geom("ellipsoid", (0.03, 0.028, 0.032), (0, 0, 0.032), rgba=(0.85, 0.1, 0.05, 1)),
                      Geom("box", (0.014, 0.014, 0.003), (0, 0, 0.003), rgba=(0.85, 0.1, 0.05, 1)),  # flat base: no rolling
                      Geom("cylinder", (0.005, 0.01), (0, 0, 0.07), rgba=(0.2, 0.5, 0.1, 1))], 0.1, None)
    out["white sponge"] = ([Geom("box", (0.035, 0.024, 0.015), (0, 0, 0.015), rgba=(0.96, 0.96, 0.9, 1))], 0.03, None)
    # --- set 2 ---
    out["sponge"] = ([Geom("box", (0.035, 0.024, 0.011), (0, 0, 0.011), rgba=(0.95, 0.85, 0.2, 1)),
                      Geom("box", (0.035, 0.024, 0.005), (0, 0, 0.027), rgba=(0.1, 0.55, 0.25, 1))], 0.03, None)
    out["towel"] = ([Geom("box", (0.045, 0.03, 0.01), (0, 0, 0.01), rgba=(0.3, 0.55, 0.9, 1)),
                     Geom("box", (0.045, 0.004, 0.0102), (0, 0.012, 0.01), rgba=(0.95, 0.95, 0.95, 1))], 0.05, None)
    wood, bristle = (0.6, 0.4, 0.2, 1), (0.15, 0.15, 0.15, 1)
    out["brush"] = ([Geom("box", (0.055, 0.012, 0.01), (-0.05, 0, 0.025), rgba=wood),
                     Geom("box", (0.035, 0.025, 0.01), (0.035, 0, 0.025), rgba=wood),
                     Geom("box", (0.033, 0.023, 0.0075), (0.035, 0, 0.0075), rgba=bristle)], 0.08, None)
    purple = (0.4, 0.1, 0.55, 1)
    grape_pts = [(0, 0, 0.012), (0.022, 0, 0.012), (-0.022, 0, 0.012), (0.011, 0.019, 0.012),
                 (-0.011, 0.019, 0.012), (0.011, -0.019, 0.012), (-0.011, -0.019, 0.012),
                 (0.011, 0.0, 0.03), (-0.011, 0.0, 0.03)]
    out["grapes"] = ([Geom("sphere", (0.0125,), p, rgba=purple) for p in grape_pts]
                     + [Geom("capsule", (0.003, 0.008), (0, 0, 0.045), rgba=(0.4, 0.3, 0.1, 1))], 0.1, None)
    yellow = (0.95, 0.8, 0.15, 1)
    arc = []
    n_seg, r_arc = 4, 0.09
    for k in range(n_seg):  # four capsules along an arc of radius 9 cm
        a0, a1 = -0.6 + 1.2 * k / n_seg, -0.6 + 1.2 * (k + 1) / n_seg
        am = (a0 + a1) / 2
        half_len = r_arc * math.sin((a1 - a0) / 2)
        arc.append(Geom("capsule", (0.016, half_len), (r_arc * math.sin(am), r_arc * (1 - math.cos(am)), 0.016),
                        (-math.pi / 2, math.pi / 2 - am, 0), yellow))
    arc.append(Geom("capsule", (0.006, 0.008), (r_arc * math.sin(0.68), r_arc * (1 - math.cos(0.68)), 0.016),
                    (-math.pi / 2, math.pi / 2 - 0.68, 0), (0.35, 0.25, 0.1, 1)))
    out["banana"] = (arc, 0.12, None)
    out["apple"] = ([Geom("sphere", (0.036,), (0, 0, 0.036), rgba=(0.8, 0.08, 0.1, 1)),
                     Geom("box", (0.013, 0.013, 0.003), (0, 0, 0.003), rgba=(0.8, 0.08, 0.1, 1)),  # flat base
                     Geom("cylinder", (0.003, 0.008), (0, 0, 0.076), rgba=(0.35, 0.25, 0.1, 1))], 0.15, None)
    steel = (0.75, 0.75, 0.78, 1)
    fork = [Geom("box", (0.055, 0.008, 0.005), (-0.04, 0, 0.005), rgba=steel),
            Geom("box", (0.012, 0.013, 0.005), (0.025, 0, 0.005), rgba=steel)]
    fork += [Geom("box", (0.02, 0.0025, 0.005), (0.057, y, 0.005), rgba=steel) for y in (-0.0105, -0.0035, 0.0035, 0.0105)]
    out["fork"] = (fork, 0.04, None)
    out["purple bowl"] = _round(0.085, 0.05, purple, 16, 0.18)  # a plastic bowl; 0.3 kg slipped out of a rim grasp
    red = (0.85, 0.12, 0.1, 1)
    out["red bowl"] = _round(0.07, 0.045, red, 16, 0.25)
    tray_rgba, hx, hy, h = (0.3, 0.45, 0.4, 1), 0.15, 0.11, 0.03
    out["tray"] = ([Geom("box", (hx, hy, WALL / 2), (0, 0, WALL / 2), rgba=tray_rgba),
                    Geom("box", (WALL / 2, hy, (h - WALL) / 2), (hx - WALL / 2, 0, (h + WALL) / 2), rgba=tray_rgba),
                    Geom("box", (WALL / 2, hy, (h - WALL) / 2), (-hx + WALL / 2, 0, (h + WALL) / 2), rgba=tray_rgba),
                    Geom("box", (hx, WALL / 2, (h - WALL) / 2), (0, hy - WALL / 2, (h + WALL) / 2), rgba=tray_rgba),
                    Geom("box", (hx, WALL / 2, (h - WALL) / 2), (0, -hy + WALL / 2, (h + WALL) / 2), rgba=tray_rgba)],
                   0.4, dict(inner_radius=None, inner_half_xy=(hx - WALL, hy - WALL), floor_auth=WALL, rim_auth=h))
    out["metal cup"] = _round(0.042, 0.095, steel, 12, 0.12)
    out["plastic cup"] = _round(0.046, 0.1, (0.25, 0.6, 0.95, 1), 12, 0.06)
    out["paper cup"] = _round(0.05, 0.105, (0.92, 0.88, 0.78, 1), 12, 0.04)
    return out


#: Free-joint armature per object (kg m^2; isotropic, so frame-independent). The fork is a
#: 17 cm bar 1 cm thick of 40 g: its roll inertia about the long axis is 1.9e-6 kg m^2, 50x
#: below the other two axes. Contact impulses from a pinch or from the walls of the narrow
#: metal cup it leans in then spun it about that axis past ``UNSTABLE_SPEED`` (20 rad/s,
#: "place fork in metal cup" seeds 3 and 12 flagged unstable). 2e-5 raises the roll inertia
#: ~12x, the other axes by ~20% and the translational mass by 0.05%.
ARMATURE: dict[str, float] = {"fork": 2e-5}


def _build_specs() -> dict[str, ObjectSpec]:
    specs = {}
    for name, (geoms, mass, cont) in _authoring().items():
        lows, highs = zip(*(g.aabb() for g in geoms))
        low, high = np.min(lows, axis=0), np.max(highs, axis=0)
        centre = (low + high) / 2
        shifted = tuple(g.shifted(-centre) for g in geoms)
        container = None
        if cont is not None:
            floor_z = cont["floor_auth"] - centre[2]
            container = Container(inner_radius=cont["inner_radius"], inner_half_xy=cont["inner_half_xy"],
                                  floor_z=float(floor_z), wall_height=float(cont["rim_auth"] - cont["floor_auth"]))
        specs[name] = ObjectSpec(name, shifted, mass, (high - low) / 2, container, armature=ARMATURE.get(name, 0.0))
    return specs


OBJECT_SPECS: dict[str, ObjectSpec] = _build_specs()
"""Geometry of every object of :data:`ALL_OBJECTS`, by canonical name."""

assert set(OBJECT_SPECS) == set(ALL_OBJECTS), set(ALL_OBJECTS) ^ set(OBJECT_SPECS)


def object_spec(name: str) -> ObjectSpec:
    """The geometry of object ``name`` (a canonical name of :data:`ALL_OBJECTS`)."""
    try:
        return OBJECT_SPECS[name]
    except KeyError:
        raise KeyError(f"unknown object {name!r}; known objects: {', '.join(ALL_OBJECTS)}") from None
