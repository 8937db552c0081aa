"""The MuJoCo scene: Panda, table, head camera and objects (chapter 1; paper App. B).

The Franka Panda is loaded from the installed ``gymnasium-robotics`` package
(``envs/assets/kitchen_franka/franka_assets``; nothing is copied into this repo)
and edited with :class:`mujoco.MjSpec`: absolute mesh paths (the fragments'
relative ``meshdir`` does not resolve when included from elsewhere),
``gravcomp=1`` on every arm body (the position servos sag ~30 mm without it),
an elliptic friction cone with ``impratio=10`` (grasped objects do not slip),
a 2 ms timestep, and a ``grip`` site between the fingertips (5 cm below the
package's ``end_effector`` site), which is what the controller moves.

Per-episode model, cached. Each episode's model contains only the objects
present (task objects + distractors), built by :func:`build_scene` and cached
by ``(objects, robot)``. Measured on the book's 2-core machine: the robot's
``MjSpec`` is parsed once (~20 ms) and copied; building and compiling a scene
then costs about 5 ms, and the renderer's upload of a new model (see
:mod:`bcz_lib.sim.render`) some tens of ms once per model, against about
1-2 s for an episode of 100-300 control steps; a cache hit costs nothing. The
alternative, one model with all 19 objects "parked" out of sight, costs
nothing per episode but has 123 degrees of freedom and 211 geoms instead of
~40 and ~70 in every physics step and render of every episode, and needs
run-time tricks (switching off gravity and contacts of parked bodies).
Compiling per episode is cheaper and keeps the model honest: what is in
``model`` is what is on the table.

The arm is drawn with its low-poly collision meshes (2.3k triangles, not the
package's 140k visual ones): at 64-128 px they look the same and software GL
renders about 3x faster.

What success detectors read of a scene, the
:class:`~bcz_lib.world_state.WorldState`, is :func:`bcz_lib.sim.state.world_state`'s.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import os
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import mujoco
import numpy as np

from bcz_lib.sim.objects import ALL_OBJECTS, object_spec
from bcz_lib.sim.variation import CAMERA_FOVY, RobotVariant, robot_variant

TIMESTEP = 0.002  # seconds of physics per mj_step
TABLE_HEIGHT = 0.0  # the table top is the plane z = 0; the robot base stands on it
ARM_JOINTS: tuple[str, ...] = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
FINGER_JOINTS: tuple[str, ...] = ("robot:panda0_finger_joint1", "robot:panda0_finger_joint2")
#: Home: gripper pointing down over the table. In this model joints 6 and 7
#: carry offsets (its 0 is the usual Panda's pi/2 and pi/4).
HOME_QPOS = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 0.0, 0.0])
FINGER_MAX = 0.04  # each finger's travel, metres (opening = sum of both, max 8 cm)
GRIP_SITE_Z = 0.245  # grip site in link7's frame: ~1.5 cm above the fingertips
GRIPPER_BODIES = ("panda0_leftfinger", "panda0_rightfinger")
CAMERA = "head"
#: Contact time constant of objects and table (MuJoCo's default 0.02 s is soft:
#: an apple dropped 5 cm into a bowl sank 1 cm, through the 8 mm floor, before the
#: contact stopped it). 0.005 s = 2.5 timesteps, stiff but still stable.
CONTACT_TIMECONST = 0.005


def franka_assets_dir() -> str:
    """Directory of the Panda model fragments inside the installed gymnasium-robotics."""
    # Located without importing the package (its import registers every env and prints a notice).
    found = importlib.util.find_spec("gymnasium_robotics")
    if found is None or not found.submodule_search_locations:
        raise ImportError("gymnasium-robotics is not installed: `pip install gymnasium-robotics` (it ships the Panda)")
    root = os.path.join(list(found.submodule_search_locations)[0], "envs", "assets", "kitchen_franka", "franka_assets")
    if not os.path.isfile(os.path.join(root, "chain.xml")):
        raise FileNotFoundError(f"the Panda model fragments are missing from {root}")
    return root


@functools.lru_cache(maxsize=1)
def _robot_spec() -> mujoco.MjSpec:
    """The Panda as an ``MjSpec``, parsed once (callers copy it)."""
    root = franka_assets_dir()
    xml = f"""<mujoco model="bcz_tabletop">
      <include file="{root}/assets.xml"/>
      <include file="{root}/actuator.xml"/>
      <worldbody><include file="{root}/chain.xml"/></worldbody>
    </mujoco>"""
    spec = mujoco.MjSpec.from_string(xml)
    for mesh in spec.meshes:  # relative meshdir does not resolve from an include: make paths absolute
        mesh.file = os.path.join(root, "meshes", *mesh.file.replace("\\", "/").split("/")[-2:])
    # Draw the arm with its low-poly collision meshes (2.3k triangles instead of
    # 140k): at 64-128 px they look the same and software GL renders ~3x faster.
    for g in spec.geoms:
        if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.meshname.endswith("_viz"):
            g.meshname = g.meshname[: -len("_viz")] + "_col"
    for mesh in list(spec.meshes):
        if mesh.name.endswith("_viz"):
            spec.delete(mesh)
    return spec


@dataclass
class Scene:
    """A compiled model and the indices the rest of ``bcz_lib.sim`` needs."""

    model: mujoco.MjModel
    objects: tuple[str, ...]
    variant: RobotVariant
    arm_qpos: np.ndarray  # qpos addresses of the 7 arm joints
    arm_dof: np.ndarray  # dof addresses of the 7 arm joints
    finger_qpos: np.ndarray  # qpos addresses of the 2 finger joints
    arm_act: np.ndarray  # actuator ids of the arm servos
    finger_act: np.ndarray  # actuator ids of the finger servos
    grip_site: int
    camera: int
    body: dict[str, int]  # object name -> body id
    obj_qpos: dict[str, int]  # object name -> qpos address of its free joint
    obj_dof: dict[str, int]  # object name -> dof address of its free joint
    geom_label: list[str]  # per geom: object name, "gripper", "table", "arm" or "" (visual)
    jnt_range: np.ndarray = field(init=False)
    label_id: np.ndarray = field(init=False)  # per geom: index into label_names (0 = unlabelled)
    label_names: tuple[str, ...] = field(init=False)  # "" then the sorted labels

    def __post_init__(self) -> None:
        m = self.model
        self.jnt_range = np.array([m.jnt_range[m.joint(n).id] for n in ARM_JOINTS])
        names = tuple(sorted({lab for lab in self.geom_label if lab}))
        index = {name: i + 1 for i, name in enumerate(names)}
        self.label_id = np.array([index.get(lab, 0) for lab in self.geom_label], np.int32)
        self.label_names = ("",) + names


def _add_object(body_parent: mujoco.MjsBody, name: str) -> None:
    spec = object_spec(name)
    body = body_parent.add_body(name=name, pos=[0, 0, -1.0])
    joint = body.add_freejoint(name=f"{name}/free")
    joint.armature = spec.armature  # thin bodies only (objects.ARMATURE)
    total = sum(g.volume() for g in spec.geoms)
    gtype = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
             "sphere": mujoco.mjtGeom.mjGEOM_SPHERE, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
             "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID}
    for k, g in enumerate(spec.geoms):
        size = list(g.size) + [0.0] * (3 - len(g.size))
        geom = body.add_geom(name=f"{name}/{k}", type=gtype[g.type], size=size, pos=list(g.pos), rgba=list(g.rgba),
                             quat=list(_mat_quat(g.rotation())))
        geom.mass = spec.mass * g.volume() / total
        geom.friction = [spec.friction, 0.01, 0.0005]
        geom.condim = 4
        geom.solref = [CONTACT_TIMECONST, 1.0]
        geom.contype, geom.conaffinity = 1, 1


def _mat_quat(mat: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat, dtype=float).ravel())
    return quat


def _lookat_quat(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Orientation of a camera at ``pos`` looking at ``target`` (MuJoCo cameras look along -z)."""
    fwd = (target - pos) / np.linalg.norm(target - pos)
    x = np.cross(fwd, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, fwd)
    return _mat_quat(np.stack([x, y, -fwd], axis=1))


def _build(objects: tuple[str, ...], variant: RobotVariant,
           customize: "Callable[[mujoco.MjSpec], None] | None" = None) -> Scene:
    """Compile the scene; ``customize(spec)`` may edit the spec just before compiling
    (chapter 6's human-video rooms hide the arm, add a hand and walls: :mod:`bcz_lib.human_videos`)."""
    spec = _robot_spec().copy()
    spec.option.timestep = TIMESTEP
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.iterations = 30  # the solver converges well before; default 100 only costs time
    spec.option.ls_iterations = 20
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    spec.visual.quality.offsamples = 0  # no multisampling: ~3x faster software rendering
    spec.visual.quality.shadowsize = 0  # shadows off (also switched off per render)
    spec.visual.headlight.ambient = [variant.ambient] * 3
    spec.visual.headlight.diffuse = [0.3, 0.3, 0.3]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.stat.center = [0.4, 0.0, 0.2]
    spec.stat.extent = 1.2

    for b in spec.bodies:
        if b.name.startswith("panda0_link") and b.name != "panda0_link0" or b.name in GRIPPER_BODIES:
            b.gravcomp = 1.0
    for g in spec.geoms:  # arm colour of this robot variant (visual meshes only)
        if g.contype == 0 and g.conaffinity == 0 and g.type == mujoco.mjtGeom.mjGEOM_MESH:
            g.rgba = list(variant.arm_rgba)
    link7 = spec.body("panda0_link7")
    link7.add_site(name="grip", pos=[0, 0, GRIP_SITE_Z], size=[0.006, 0, 0], rgba=[1, 0, 0, 0],
                   quat=[math.cos(-math.pi / 8), 0, 0, math.sin(-math.pi / 8)])

    world = spec.worldbody
    spec.add_texture(name="table_tex", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin={"flat": mujoco.mjtBuiltin.mjBUILTIN_FLAT,
                                    "checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                                    "grid": mujoco.mjtBuiltin.mjBUILTIN_CHECKER}[variant.table_texture],
                           rgb1=list(variant.table_rgb1), rgb2=list(variant.table_rgb2), width=64, height=64)
    mat = spec.add_material(name="table_mat", reflectance=0.0, specular=0.1, shininess=0.1,
                            texrepeat=[6, 6] if variant.table_texture == "checker" else [20, 20])
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "table_tex"
    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.6, 0.7, 0.02],
                   pos=[0.45, 0.0, TABLE_HEIGHT - 0.02], material="table_mat", friction=[1.0, 0.01, 0.0005],
                   condim=4, contype=1, conaffinity=1, solref=[CONTACT_TIMECONST, 1.0])
    for sx in (-0.55, 0.55):
        for sy in (-0.65, 0.65):
            world.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.025, 0.025, 0.37],
                           pos=[0.45 + sx, sy, TABLE_HEIGHT - 0.41], rgba=[0.3, 0.3, 0.3, 1], contype=0, conaffinity=0)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], pos=[0, 0, TABLE_HEIGHT - 0.78],
                   rgba=[0.45, 0.47, 0.5, 1], contype=0, conaffinity=0)
    world.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=0, pos=[0.4, 0, 2.0], dir=list(variant.light_dir),
                    diffuse=[variant.light_diffuse] * 3, specular=[0.1, 0.1, 0.1])
    cam_pos = np.array(variant.camera_pos)
    world.add_camera(name=CAMERA, pos=list(cam_pos), fovy=variant.camera_fovy,
                     quat=list(_lookat_quat(cam_pos, np.array(variant.camera_lookat))))
    for name in objects:
        _add_object(world, name)
    if customize is not None:
        customize(spec)

    model = spec.compile()
    labels = []
    gripper_ids = {model.body(n).id for n in GRIPPER_BODIES}
    link7_id = model.body("panda0_link7").id
    hand_mesh = model.mesh("hand_col").id
    obj_body = {model.body(n).id: n for n in objects}
    table_id = model.geom("table").id
    for gid in range(model.ngeom):
        b = int(model.geom_bodyid[gid])
        if model.geom_contype[gid] == 0 and model.geom_conaffinity[gid] == 0:
            labels.append("")
        elif gid == table_id:
            labels.append("table")
        elif b in obj_body:
            labels.append(obj_body[b])
        elif b in gripper_ids or (b == link7_id and model.geom_dataid[gid] == hand_mesh):
            labels.append("gripper")
        else:
            labels.append("arm")

    def adr(names: Sequence[str], kind: str) -> np.ndarray:
        return np.array([getattr(model, kind)[model.joint(n).id] for n in names])

    return Scene(
        model=model, objects=objects, variant=variant,
        arm_qpos=adr(ARM_JOINTS, "jnt_qposadr"), arm_dof=adr(ARM_JOINTS, "jnt_dofadr"),
        finger_qpos=adr(FINGER_JOINTS, "jnt_qposadr"),
        arm_act=np.array([model.actuator(f"panda0_joint{i}").id for i in range(1, 8)]),
        finger_act=np.array([model.actuator(n).id for n in ("r_gripper_finger_joint", "l_gripper_finger_joint")]),
        grip_site=model.site("grip").id, camera=model.camera(CAMERA).id,
        body={n: model.body(n).id for n in objects},
        obj_qpos={n: int(model.jnt_qposadr[model.joint(f"{n}/free").id]) for n in objects},
        obj_dof={n: int(model.jnt_dofadr[model.joint(f"{n}/free").id]) for n in objects},
        geom_label=labels,
    )


_CACHE: "OrderedDict[tuple, Scene]" = OrderedDict()
CACHE_SIZE = 32


def build_scene(objects: Sequence[str], robot: int = 0, camera_fovy: float = CAMERA_FOVY) -> Scene:
    """The compiled scene with ``objects`` on the table for robot variant ``robot``.

    ``camera_fovy``: the nominal head camera's vertical field of view, degrees; each
    variant's own field of view is scaled by ``camera_fovy / CAMERA_FOVY`` (a narrower
    one puts more pixels on the workspace). Cached (LRU, :data:`CACHE_SIZE` entries) by
    ``(objects, robot, camera_fovy)``: a model is compiled once and shared by every
    environment that uses it. Do not mutate the returned model.
    """
    objs = tuple(objects)
    for n in objs:
        if n not in ALL_OBJECTS:
            raise KeyError(f"unknown object {n!r}; known objects: {', '.join(ALL_OBJECTS)}")
    if len(set(objs)) != len(objs):
        raise ValueError(f"duplicate objects in {objs}")
    key = (objs, int(robot), float(camera_fovy))
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    variant = robot_variant(robot)
    if camera_fovy != CAMERA_FOVY:
        variant = replace(variant, camera_fovy=variant.camera_fovy * float(camera_fovy) / CAMERA_FOVY)
    scene = _build(objs, variant)
    _CACHE[key] = scene
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.popitem(last=False)
    return scene


def reset_robot(scene: Scene, data: mujoco.MjData, qpos: np.ndarray | None = None, opening: float = 0.08) -> None:
    """Put the arm at ``qpos`` (home by default), fingers at ``opening``, servos holding there."""
    q = HOME_QPOS if qpos is None else np.asarray(qpos, float)
    data.qpos[scene.arm_qpos] = q
    data.qvel[scene.arm_dof] = 0.0
    data.ctrl[scene.arm_act] = q
    f = np.clip(opening / 2, 0.0, FINGER_MAX)
    data.qpos[scene.finger_qpos] = f
    data.ctrl[scene.finger_act] = f


def set_object_pose(scene: Scene, data: mujoco.MjData, name: str, pos: Sequence[float],
                    quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0)) -> None:
    """Teleport object ``name`` (body origin = bounding-box centre) and zero its velocity."""
    if name not in scene.obj_qpos:
        raise KeyError(f"{name!r} is not in this scene; objects present: {', '.join(scene.objects)}")
    q = np.asarray(quat, float)
    a = scene.obj_qpos[name]
    data.qpos[a:a + 3] = pos
    data.qpos[a + 3:a + 7] = q / np.linalg.norm(q)
    d = scene.obj_dof[name]
    data.qvel[d:d + 6] = 0.0


def gripper_opening(scene: Scene, data: mujoco.MjData) -> float:
    """Distance between the fingers, metres (0 closed .. 0.08 open)."""
    return float(data.qpos[scene.finger_qpos].sum())


CONTACT_DIST = 1e-3  # metres: a contact counts as touching up to 1 mm apart


def contact_codes(scene: Scene, data: mujoco.MjData) -> np.ndarray:
    """The labelled pairs touching now as integer codes ``lo * 256 + hi`` (cheap: no Python objects).

    :func:`pair_names` turns codes back into name pairs; the env collects codes over the
    substeps of a control step and decodes them once.
    """
    n = data.ncon
    if n == 0:
        return np.empty(0, np.int64)
    ids = scene.label_id
    contact = data.contact
    close = contact.dist[:n] <= CONTACT_DIST
    geoms = contact.geom[:n][close]
    a, b = ids[geoms[:, 0]], ids[geoms[:, 1]]
    keep = (a > 0) & (b > 0) & (a != b)
    a, b = a[keep], b[keep]
    return np.minimum(a, b).astype(np.int64) * 256 + np.maximum(a, b)


def pair_names(scene: Scene, codes: np.ndarray) -> set[frozenset[str]]:
    """Integer pair codes of :func:`contact_codes` -> ``{frozenset((name_a, name_b))}``."""
    names = scene.label_names
    return {frozenset((names[c // 256], names[c % 256])) for c in np.unique(codes).tolist()}


def contact_pairs(scene: Scene, data: mujoco.MjData) -> set[frozenset[str]]:
    """The labelled things touching now: pairs of object names, ``"gripper"``, ``"table"``, ``"arm"``."""
    return pair_names(scene, contact_codes(scene, data))


def lineup(objects: Sequence[str], robot: int = 0, *, spacing: float = 0.04,
           row_width: float = 0.62) -> tuple[Scene, mujoco.MjData]:
    """A scene with ``objects`` standing in rows in front of the arm (chapter 1's object gallery).

    Objects are placed left to right, ``spacing`` apart, wrapping to a new row
    after ``row_width`` metres; the arm is at home. Physics is settled briefly.
    """
    scene = build_scene(tuple(objects), robot)
    data = mujoco.MjData(scene.model)
    reset_robot(scene, data)
    x, y, row_depth = 0.34, -row_width / 2, 0.0
    for name in objects:
        half = object_spec(name).half_size
        if y + 2 * half[1] > row_width / 2:
            x, y, row_depth = x + row_depth + spacing, -row_width / 2, 0.0
        set_object_pose(scene, data, name, (x + half[0], y + half[1], TABLE_HEIGHT + half[2] + 0.002))
        y += 2 * half[1] + spacing
        row_depth = max(row_depth, 2 * half[0])
    mujoco.mj_forward(scene.model, data)
    for _ in range(100):
        mujoco.mj_step(scene.model, data)
    return scene, data
