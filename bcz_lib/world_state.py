"""The world state that success detectors read (chapter 1; paper App. B).

A :class:`WorldState` is a plain snapshot of what a task's success detector may
look at: object poses and velocities, each object's static geometry, the end
effector, the gripper, and which things touch. It is built from MuJoCo's
``MjData`` by :func:`bcz_lib.sim.state.world_state` and can equally be written by
hand, which is how the unit tests build positive and negative examples. It
imports nothing of the simulator, so the detectors (:mod:`bcz_lib.success`) read
it without depending on :mod:`bcz_lib.sim`, whose environment runs them.

Conventions
-----------
* World frame: z up, metres; the table top is the plane ``z = table_height``.
* An object's body origin is the centre of its axis-aligned bounding box in its
  own frame; ``half_size`` is that box's half extents. "Upright" means the body
  z axis points up.
* ``quat`` is MuJoCo's (w, x, y, z).
* Contacts are unordered name pairs. Names are object names (``"bottle"``),
  ``"table"`` and ``"gripper"`` (either finger of the hand).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Container:
    """The hollow inside of a bowl, cup or tray, in the object's own frame.

    ``inner_radius`` is the radius of the opening for round containers;
    ``inner_half_xy`` the half extents of the floor for rectangular ones (the
    tray). ``floor_z`` is the height of the inner floor above the body origin
    (negative: below it), ``wall_height`` the height of the rim above the floor.
    """

    inner_radius: float | None
    inner_half_xy: tuple[float, float] | None
    floor_z: float
    wall_height: float


@dataclass(frozen=True)
class ObjectState:
    """One object's pose, velocity and static shape."""

    name: str
    pos: np.ndarray  # (3,) world position of the body origin
    quat: np.ndarray  # (4,) orientation, (w, x, y, z)
    vel: np.ndarray  # (3,) linear velocity, m/s
    half_size: np.ndarray  # (3,) half extents of the bounding box, body frame
    container: Container | None = None

    @property
    def rotation(self) -> np.ndarray:
        """3x3 rotation matrix of the body frame in the world frame."""
        w, x, y, z = (float(v) for v in self.quat)
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )

    @property
    def up(self) -> np.ndarray:
        """The body z axis in the world frame."""
        return self.rotation[:, 2]

    @property
    def tilt(self) -> float:
        """Angle between the body z axis and world up, in radians."""
        return float(np.arccos(np.clip(self.up[2], -1.0, 1.0)))


@dataclass(frozen=True)
class WorldState:
    """Everything a success detector may read at one control step."""

    objects: dict[str, ObjectState]
    ee_pos: np.ndarray  # (3,) end-effector (between the fingertips) position
    ee_quat: np.ndarray  # (4,) end-effector orientation (w, x, y, z)
    gripper_opening: float  # distance between the fingers, metres
    contacts: frozenset[frozenset[str]] = field(default_factory=frozenset)
    table_height: float = 0.0

    def touching(self, a: str, b: str) -> bool:
        """True when ``a`` and ``b`` are in contact at this step."""
        return frozenset((a, b)) in self.contacts

    def held(self, name: str) -> bool:
        """True when the gripper touches ``name`` and ``name`` is off the table."""
        return self.touching(name, "gripper") and not self.touching(name, "table")
