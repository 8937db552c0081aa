"""Fast offscreen rendering of the head camera (chapter 1; paper App. B).

BC-Z's policy sees only the head camera's RGB image. Rendering is offscreen
through EGL (set ``MUJOCO_GL=egl`` before importing mujoco; no default works
headless). MuJoCo's defaults (shadows, reflections, skybox) cost about 6
frames/s on the book's CPU-only machine (Mesa's software GL); with those three
switched off it renders about 100 frames/s at 64-128 px on one core, so
:class:`Camera` turns them off in the scene flags of every render.

One :class:`Camera` holds one GL context for its lifetime and uploads a model's
meshes and textures (``MjrContext``, ~70 ms) only when it sees a new model, so
environments whose episodes switch models (a new set of objects) pay that once
per model, not per episode.
"""

from __future__ import annotations

import os
from collections import OrderedDict

import mujoco
import numpy as np

MAX_WIDTH, MAX_HEIGHT = 640, 480  # the offscreen buffer size compiled into every scene


def _gl_context(width: int, height: int):
    backend = os.environ.get("MUJOCO_GL", "").lower()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        raise RuntimeError(
            "offscreen rendering needs MUJOCO_GL set before mujoco is imported; "
            "use `export MUJOCO_GL=egl` (headless)"
        )
    return GLContext(width, height)


class Camera:
    """Renders RGB frames of a model's cameras, offscreen, with shadows/reflections/skybox off."""

    def __init__(self, cache_size: int = 4) -> None:
        self._ctx = _gl_context(MAX_WIDTH, MAX_HEIGHT)
        self._ctx.make_current()
        self._contexts: OrderedDict[int, tuple[mujoco.MjModel, mujoco.MjrContext, mujoco.MjvScene]] = OrderedDict()
        self._cache_size = cache_size
        self._option = mujoco.MjvOption()
        self._free = mujoco.MjvCamera()
        self._closed = False

    def _for_model(self, model: mujoco.MjModel) -> tuple[mujoco.MjrContext, mujoco.MjvScene]:
        key = id(model)
        hit = self._contexts.get(key)
        if hit is not None and hit[0] is model:
            self._contexts.move_to_end(key)
            # Re-select this context's own offscreen buffer: creating (or using) another model's
            # MjrContext in the same GL context leaves *its* framebuffer bound, and the next frame of
            # this model came out wrong (another model's table texture: a robot-5 frame rendered after
            # a robot-3 one differed by up to 177 levels). Costs one glBindFramebuffer.
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, hit[1])
            return hit[1], hit[2]
        con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
        scn = mujoco.MjvScene(model, maxgeom=1000)
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX, mujoco.mjtRndFlag.mjRND_FOG):
            scn.flags[flag] = 0
        self._contexts[key] = (model, con, scn)
        while len(self._contexts) > self._cache_size:
            _, (_, old, _) = self._contexts.popitem(last=False)
            old.free()
        return con, scn

    def render(self, model: mujoco.MjModel, data: mujoco.MjData, width: int, height: int,
               camera: int | str | mujoco.MjvCamera = "head") -> np.ndarray:
        """An (height, width, 3) uint8 frame from ``camera`` (a model camera id/name or an ``MjvCamera``)."""
        if self._closed:
            raise RuntimeError("this Camera is closed")
        if not (0 < width <= MAX_WIDTH and 0 < height <= MAX_HEIGHT):
            raise ValueError(f"frame size must be within {MAX_WIDTH}x{MAX_HEIGHT}, got {width}x{height}")
        self._ctx.make_current()
        con, scn = self._for_model(model)
        if isinstance(camera, mujoco.MjvCamera):
            cam = camera
        else:
            cam = self._free
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = model.camera(camera).id if isinstance(camera, str) else int(camera)
        mujoco.mjv_updateScene(model, data, self._option, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn)
        rect = mujoco.MjrRect(0, 0, width, height)
        mujoco.mjr_render(rect, scn, con)
        out = np.empty((height, width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(out, None, rect, con)
        return np.ascontiguousarray(out[::-1])

    def close(self) -> None:
        """Free the GPU contexts (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for _, con, _ in self._contexts.values():
            con.free()
        self._contexts.clear()
        try:
            self._ctx.free()
        except Exception:  # noqa: BLE001 - freeing at interpreter exit may fail harmlessly
            pass

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass


def overview_camera(lookat: tuple[float, float, float] = (0.45, 0.0, 0.1), distance: float = 1.5,
                    azimuth: float = 200.0, elevation: float = -30.0) -> mujoco.MjvCamera:
    """A free camera for wide shots of the scene (for the book's figures, not the policy's input).

    ``lookat`` is the point looked at (world, metres), ``distance`` the camera's
    distance from it, ``azimuth`` and ``elevation`` its direction in degrees
    (MuJoCo's free-camera convention).
    """
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    return cam
