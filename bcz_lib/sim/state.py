"""The world state of a simulated scene (chapter 1; paper App. B).

:func:`world_state` reads MuJoCo's ``MjData`` into the
:class:`~bcz_lib.world_state.WorldState` that success detectors and scripted
experts read: every object's pose, velocity and static shape, the grip site,
the finger opening and the labelled contact pairs. The snapshot type itself
lives below the simulator (:mod:`bcz_lib.world_state`), so the detectors do not
depend on it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from bcz_lib.sim.objects import object_spec
from bcz_lib.sim.scene import TABLE_HEIGHT, Scene, contact_pairs, gripper_opening
from bcz_lib.world_state import ObjectState, WorldState


def world_state(scene: Scene, data: mujoco.MjData, contacts: set[frozenset[str]] | None = None) -> WorldState:
    """Snapshot of ``data`` as a :class:`WorldState` (call after ``mj_forward``/``mj_step``).

    ``contacts`` overrides the instantaneous :func:`contact_pairs`: the env passes
    every pair that touched at any sampled substep of the control step, because
    a sliding or pressed object's soft contact chatters (touches on some
    physics steps, not others) and one instant per 0.1 s would miss it.
    """
    objects = {}
    for name in scene.objects:
        spec = object_spec(name)
        b, d = scene.body[name], scene.obj_dof[name]
        objects[name] = ObjectState(name=name, pos=data.xpos[b].copy(), quat=data.xquat[b].copy(),
                                    vel=data.qvel[d:d + 3].copy(), half_size=spec.half_size.copy(),
                                    container=spec.container)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, data.site_xmat[scene.grip_site])
    pairs = contact_pairs(scene, data) if contacts is None else contacts
    return WorldState(objects=objects, ee_pos=data.site_xpos[scene.grip_site].copy(), ee_quat=quat,
                      gripper_opening=gripper_opening(scene, data), contacts=frozenset(pairs),
                      table_height=TABLE_HEIGHT)


__all__ = ["world_state"]
