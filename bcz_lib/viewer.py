"""Show any MuJoCo model in meshcat (chapter 1: the simulated world, paper App. B).

:class:`MeshcatScene` builds every visual geom of a ``mujoco.MjModel`` as meshcat
geometry, moves it from ``MjData`` and records rollouts as meshcat animations. The
scene is exported as static HTML, which a notebook shows inline with no live server
(JupyterLab, VS Code, a rendered book); the live viewer is an option
(:meth:`MeshcatScene.live_url`).

Conventions: one viewer per chapter, and the chapter ends with
``scene.close()`` (or uses ``with MeshcatScene(model) as scene:``), which terminates
meshcat's zmq/web server subprocess so that nothing is left running.

Layout of the meshcat tree: ``/meshcat/<root>/<body>/<geom>``. Each geom node holds
its pose in the body frame (set once); each body node gets one ``set_transform`` per
update, from ``data.xpos`` / ``data.xmat``. Visual geoms are those MuJoCo's own
viewer shows by default: groups 0-2 and alpha > 0 (models such as the Franka Panda
put their collision duplicates in group 3). Textures, height fields and SDFs are not
drawn.
"""

from __future__ import annotations

import contextlib
import io
import re
import subprocess
import weakref
from collections.abc import Iterable, Sequence
from typing import Any

import meshcat
import meshcat.animation
import meshcat.geometry as g
import mujoco
import numpy as np
from IPython.display import HTML

__all__ = ["MeshcatScene", "geom_rgba", "inline_html"]

_G = mujoco.mjtGeom
_ROT_Y_TO_Z = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], float)
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], np.float32)


def _pose(pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a position and a 3x3 rotation (or 9-vector)."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(rot, float).reshape(3, 3)
    m[:3, 3] = pos
    return m


def _translation(z: float) -> np.ndarray:
    m = np.eye(4)
    m[2, 3] = z
    return m


def geom_rgba(model: mujoco.MjModel, geom_id: int) -> np.ndarray:
    """The colour MuJoCo draws a geom with: its material's rgba when the geom has a
    material and kept the default geom rgba, else ``geom_rgba``."""
    rgba = model.geom_rgba[geom_id]
    mat = model.geom_matid[geom_id]
    if mat >= 0 and np.allclose(rgba, _DEFAULT_RGBA):
        return model.mat_rgba[mat].copy()
    return rgba.copy()


def _material(rgba: np.ndarray) -> g.MeshPhongMaterial:
    r, gr, b, a = (float(x) for x in np.clip(rgba, 0.0, 1.0))
    color = (int(round(r * 255)) << 16) | (int(round(gr * 255)) << 8) | int(round(b * 255))
    return g.MeshPhongMaterial(color=color, opacity=a, transparent=a < 1.0)


def _shapes(model: mujoco.MjModel, i: int) -> list[tuple[str, g.Geometry, np.ndarray]]:
    """meshcat geometries for geom ``i`` as (sub-name, geometry, transform in the
    geom frame); empty for types not drawn. meshcat cylinders run along Y: rotate."""
    t, s = model.geom_type[i], model.geom_size[i]
    eye = np.eye(4)
    if t == _G.mjGEOM_BOX:
        return [("box", g.Box(2 * s), eye)]
    if t == _G.mjGEOM_SPHERE:
        return [("sphere", g.Sphere(s[0]), eye)]
    if t == _G.mjGEOM_ELLIPSOID:
        return [("ellipsoid", g.Ellipsoid(s[:3].copy()), eye)]
    if t == _G.mjGEOM_CYLINDER:
        return [("cylinder", g.Cylinder(2 * s[1], s[0]), _ROT_Y_TO_Z)]
    if t == _G.mjGEOM_CAPSULE:
        return [("cylinder", g.Cylinder(2 * s[1], s[0]), _ROT_Y_TO_Z),
                ("cap_top", g.Sphere(s[0]), _translation(s[1])),
                ("cap_bottom", g.Sphere(s[0]), _translation(-s[1]))]
    if t == _G.mjGEOM_PLANE:  # a thin box; an infinite plane (size 0) is drawn 10 m wide
        half = [x if x > 0 else 5.0 for x in s[:2]]
        return [("plane", g.Box([2 * half[0], 2 * half[1], 1e-3]), _translation(-5e-4))]
    if t == _G.mjGEOM_MESH:
        m = model.geom_dataid[i]
        v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
        f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
        verts, faces = model.mesh_vert[v0:v0 + nv], model.mesh_face[f0:f0 + nf]
        return [("mesh", g.TriangularMeshGeometry(verts, faces), eye)]
    return []


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int, prefix: str) -> str:
    name = mujoco.mj_id2name(model, obj, i) or ""
    return f"{prefix}{i}" + (("_" + re.sub(r"[^A-Za-z0-9_.-]", "_", name)) if name else "")


def _stop_server(proc: subprocess.Popen | None) -> None:
    """Terminate meshcat's server subprocess and reap it (idempotent)."""
    if proc is None:
        return
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    for pipe in (proc.stdout, proc.stderr):
        if pipe is not None:
            pipe.close()


def inline_html(page: str, height: int = 400) -> HTML:
    """``page``, a self-contained HTML page such as :meth:`MeshcatScene.static_html`, for a notebook cell or a
    web page: an iframe with ``srcdoc``, sandboxed to run scripts alone. Its own origin keeps it apart
    from the notebook or page around it and lets the browser throttle its drawing while it is scrolled
    out of view (Chromium does: a page with scenes drawn by software WebGL stays responsive)."""
    doc = page.replace("&", "&amp;").replace('"', "&quot;")
    return HTML(f'<div style="height: {int(height)}px; width: 100%; resize: both; overflow: hidden">'
                f'<iframe sandbox="allow-scripts" srcdoc="{doc}" style="width: 100%; height: 100%; border: none">'
                '</iframe></div>')


class MeshcatScene:
    """A MuJoCo model drawn in meshcat (chapter 1).

    >>> with MeshcatScene(model, data) as scene:     # doctest: +SKIP
    ...     scene.record(qpos_frames, fps=10)
    ...     scene.display_inline(height=400)

    In a notebook keep the scene open while cells use it and call ``close()`` in
    the last cell; it terminates meshcat's server subprocess.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData | None = None, *,
                 root: str = "mujoco", groups: Sequence[int] = (0, 1, 2)) -> None:
        """Start a meshcat server and draw ``model``'s visual geoms (geom groups in
        ``groups``, alpha > 0) under ``/meshcat/<root>``, posed from ``data``
        (after ``mj_forward``) or from ``qpos0`` when ``data`` is None."""
        self.model = model
        self._data = mujoco.MjData(model)  # scratch copy for qpos frames
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
            self.vis = meshcat.Visualizer()
        self.server_proc: subprocess.Popen | None = getattr(self.vis.window, "server_proc", None)
        self._finalizer = weakref.finalize(self, _stop_server, self.server_proc)
        self.root = self.vis[root]
        self.body_paths: dict[int, str] = {}  # body id -> node name under root
        try:
            self._build(groups)
            if data is None:
                mujoco.mj_kinematics(model, self._data)
                data = self._data
            self.update(data)
        except BaseException:
            self.close()
            raise

    def _build(self, groups: Sequence[int]) -> None:
        model = self.model
        for i in range(model.ngeom):
            if model.geom_group[i] not in groups or geom_rgba(model, i)[3] <= 0:
                continue
            shapes = _shapes(model, i)
            if not shapes:
                continue
            b = int(model.geom_bodyid[i])
            bname = self.body_paths.setdefault(b, _name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body"))
            node = self.root[bname][_name(model, mujoco.mjtObj.mjOBJ_GEOM, i, "geom")]
            quat_mat = np.empty(9)
            mujoco.mju_quat2Mat(quat_mat, model.geom_quat[i])
            node.set_transform(_pose(model.geom_pos[i], quat_mat))
            material = _material(geom_rgba(model, i))
            for sub, geometry, local in shapes:
                node[sub].set_object(geometry, material)
                if not np.array_equal(local, np.eye(4)):
                    node[sub].set_transform(local)

    # -- poses ---------------------------------------------------------------
    def _body_transforms(self, data: mujoco.MjData) -> Iterable[tuple[str, np.ndarray]]:
        for b, name in self.body_paths.items():
            yield name, _pose(data.xpos[b], data.xmat[b])

    def _as_data(self, frame: Any) -> mujoco.MjData:
        if isinstance(frame, mujoco.MjData):
            return frame
        if isinstance(frame, tuple) and len(frame) == 2 and isinstance(frame[1], mujoco.MjData):
            return frame[1]
        qpos = np.asarray(frame, float)
        if qpos.shape != (self.model.nq,):
            raise ValueError(f"a qpos frame must have shape ({self.model.nq},), got {qpos.shape}")
        self._data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self._data)
        return self._data

    def update(self, data: mujoco.MjData) -> None:
        """Move every body to its pose in ``data`` (``xpos``/``xmat``: run
        ``mj_forward`` or ``mj_step`` first): one ``set_transform`` per body.
        Only bodies that carry a drawn geom have a node."""
        for name, pose in self._body_transforms(data):
            self.root[name].set_transform(pose)

    def record(self, frames: Iterable[Any], fps: float = 10, *, play: bool = True,
               repetitions: int = 1) -> meshcat.animation.Animation:
        """Record a rollout as a meshcat animation and attach it to the scene.

        ``frames``: qpos vectors (an array of shape (T, nq) works; poses come from
        ``mj_kinematics`` on a scratch ``MjData``), or ``MjData`` states / ``(model,
        data)`` pairs whose ``xpos``/``xmat`` are current. Frame k is shown at time
        k / fps; the live viewer and the static HTML both play it. Returns the
        ``Animation``.
        """
        anim = meshcat.animation.Animation(default_framerate=fps)
        for k, frame in enumerate(frames):
            data = self._as_data(frame)
            with anim.at_frame(self.root, k) as f:
                for name, pose in self._body_transforms(data):
                    f[name].set_transform(pose)
        self.vis.set_animation(anim, play=play, repetitions=repetitions)
        return anim

    def set_camera(self, eye: Sequence[float]) -> None:
        """Put meshcat's orbit camera at ``eye`` (world coordinates, Z up); it looks
        at the world origin (meshcat 0.3.2 cannot move the orbit target). Kept in
        the static HTML."""
        x, y, z = (float(v) for v in eye)  # the camera node below "rotated" is Y-up
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])

    # -- output --------------------------------------------------------------
    def static_html(self) -> str:
        """A self-contained HTML page (three.js viewer, scene and animation
        inlined) that needs no server; write it to a file or embed it."""
        return self.vis.static_html()

    def display_inline(self, height: int = 400) -> HTML:
        """An IPython HTML object showing the static scene in an iframe (:func:`inline_html`)."""
        return inline_html(self.static_html(), height)

    def live_url(self) -> str:
        """URL of the live viewer (served by the subprocess until ``close()``)."""
        return self.vis.url()

    def close(self) -> None:
        """Terminate meshcat's server subprocess (safe to call twice)."""
        with contextlib.suppress(Exception):
            self.vis.window.zmq_socket.close(linger=0)
        self._finalizer()

    @property
    def closed(self) -> bool:
        return not self._finalizer.alive

    def __enter__(self) -> MeshcatScene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
