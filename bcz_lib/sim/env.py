"""The BC-Z tabletop as a Gymnasium environment (chapter 1; paper §4, App. B).

``make_env(task)`` builds the scene of one of the paper's 128 tasks: the Panda
at home, the task's objects plus distractors at seeded random poses on the
table, the head camera of one of the 12 "robots". Each step executes one 10 Hz
BC-Z action through the differential-IK controller.

Observation (a ``Dict``):

* ``"image"``   -- (H, W, 3) uint8, the head camera (the only input of the policy)
* ``"ee_pos"``  -- (3,) float32, the grip point between the fingertips, metres, world frame
* ``"ee_quat"`` -- (4,) float32, its orientation (w, x, y, z)
* ``"gripper"`` -- (1,) float32, the *measured closure* in [0, 1]: ``1 - opening / 0.08 m``,
  on the same scale as the action's gripper command (1 = closed); App. C's
  adaptive state differences compare it against 0.01
* ``"joints"``  -- (7,) float32, the arm joint positions, radians

Action: (7,) float32 ``[dx, dy, dz, dax, day, daz, closure]`` -- see
:mod:`bcz_lib.sim.controller` (NaN/inf rejected with ``ValueError``; finite
out-of-range values clipped).

``info["success"]`` is the task's success detector (:func:`bcz_lib.success.detector_for`)
on :func:`~bcz_lib.sim.state.world_state`; an episode terminates on success and
is truncated at a per-skill step limit (:data:`STEP_LIMITS`). ``info["unstable"]``
flags a non-finite or exploding physics state (the episode is then truncated).

Initial conditions: "knock over" tasks start the object upright (every object's
resting pose is upright); "stand upright" tasks start it lying on its side;
everything else is a random yaw and position on the table within reach.
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.sim import scene as _scene
from bcz_lib.sim import state as _state
from bcz_lib.sim.controller import CONTROL_DT, MAX_DAA, MAX_DXYZ, DiffIKController
from bcz_lib.sim.objects import ALL_OBJECTS, object_spec
from bcz_lib.sim.render import Camera
from bcz_lib.sim.scene import TABLE_HEIGHT, TIMESTEP, Scene
from bcz_lib.sim.variation import CAMERA_FOVY, sample_layout
from bcz_lib.success import detector_for
from bcz_lib.tasks import Task, distractor_pool, get_task, scene_objects
from bcz_lib.world_state import WorldState

SUBSTEPS = int(round(CONTROL_DT / TIMESTEP))  # 50 physics steps per control step
SETTLE_STEPS = 150  # physics steps (0.3 s) that let spawned objects come to rest
MAX_OPENING = 2 * _scene.FINGER_MAX
#: Control steps before truncation, by skill (10 Hz: 100 steps = 10 s).
STEP_LIMITS: dict[str, int] = {
    "grasp": 100, "push": 120, "drag": 150, "knock-over": 100, "stand-upright": 150,
    "pick-place": 150, "wipe": 200, "circle": 200,
    # three pick-places in a row (the paper's longest demos are 186 +- 55 steps); at 250 the
    # slowest operators ran out on "stack cups on top of each other" (seeds 13, 14, 16)
    "stack": 300,
}
DEFAULT_STEP_LIMIT = 150
CONTACT_SAMPLE_EVERY = 5  # physics steps between contact samples: 10 per control step
UNSTABLE_SPEED = 20.0  # m/s or rad/s of any dof: the simulation has blown up


def _resolve_task(task: Task | str) -> Task:
    return task if isinstance(task, Task) else get_task(task)


def parse_distractors(distractors: int | str) -> tuple[int, int]:
    """``1`` / ``"4-5"`` / an int 0-5 -> the (low, high) number of distractors, inclusive."""
    if isinstance(distractors, str):
        parts = distractors.strip().split("-")
        try:
            lo, hi = (int(parts[0]), int(parts[-1]))
        except ValueError:
            raise ValueError(f"distractors must be an int 0-5 or a range like '4-5', got {distractors!r}") from None
    elif isinstance(distractors, (int, np.integer)) and not isinstance(distractors, bool):
        lo = hi = int(distractors)
    else:
        raise ValueError(f"distractors must be an int 0-5 or a range like '4-5', got {distractors!r}")
    if not 0 <= lo <= hi <= 5:
        raise ValueError(f"distractors must lie in 0..5, got {distractors!r}")
    return lo, hi


class BCZEnv(gym.Env):
    """One BC-Z task in the MuJoCo tabletop (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / CONTROL_DT))}

    def __init__(self, task: Any, *, distractors: int | str = 1, robot: int = 0, seed: int | None = None,
                 image_size: int = IMAGE_SIZE, max_steps: int | None = None, render_mode: str | None = "rgb_array",
                 render_images: bool = True, camera: Camera | None = None, camera_fovy: float = CAMERA_FOVY) -> None:
        self.task = _resolve_task(task)
        if not 10.0 <= float(camera_fovy) <= 90.0:
            raise ValueError(f"camera_fovy must be in 10..90 degrees (the book's head camera has {CAMERA_FOVY:g}), "
                             f"got {camera_fovy}")
        self.camera_fovy = float(camera_fovy)
        self.render_images = bool(render_images)
        if not 16 <= int(image_size) <= 480:
            raise ValueError(f"image_size must be in 16..480 (the book uses 64-128), got {image_size}")
        self.image_size = int(image_size)
        self.distractor_range = parse_distractors(distractors)
        self.robot = int(robot)
        self.render_mode = render_mode
        self.max_steps = int(max_steps) if max_steps is not None else STEP_LIMITS.get(self.task.skill, DEFAULT_STEP_LIMIT)
        self.task_objects = tuple(scene_objects(self.task))
        self.pool = tuple(n for n in distractor_pool(self.task) if n not in self.task_objects)
        self._seed = seed
        self._owns_camera = camera is None  # a camera passed in is shared and outlives the env
        self._camera = camera  # made at the first frame when not given: its GL context costs ~0.2 s
        self._detector = detector_for(self.task)
        self.scene: Scene | None = None
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.controller: DiffIKController | None = None
        self.steps = 0
        self._touched: set[frozenset[str]] | None = None

        s = self.image_size
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0, 255, (s, s, 3), np.uint8),
            "ee_pos": spaces.Box(-2.0, 2.0, (3,), np.float32),
            "ee_quat": spaces.Box(-1.0, 1.0, (4,), np.float32),
            "gripper": spaces.Box(0.0, 1.0, (1,), np.float32),
            "joints": spaces.Box(-3.2, 3.2, (7,), np.float32),  # every Panda joint range lies inside
        })
        high = np.array([MAX_DXYZ] * 3 + [MAX_DAA] * 3 + [1.0], np.float32)
        low = -high
        low[6] = 0.0
        self.action_space = spaces.Box(low, high, (7,), np.float32)

    # ------------------------------------------------------------------ episode
    def _sample_objects(self, rng: np.random.Generator) -> tuple[str, ...]:
        lo, hi = self.distractor_range
        n = min(int(rng.integers(lo, hi + 1)), len(self.pool))
        chosen = set(rng.choice(len(self.pool), size=n, replace=False).tolist()) if n else set()
        present = set(self.task_objects) | {self.pool[i] for i in chosen}
        return tuple(o for o in ALL_OBJECTS if o in present)  # canonical order: better cache hits

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is None and self._seed is not None:
            seed, self._seed = self._seed, None
        super().reset(seed=seed)
        rng = self.np_random
        wanted = self._sample_objects(rng)
        lying = frozenset(self.task.objects[:1]) if self.task.skill == "stand-upright" else frozenset()
        layout = sample_layout({n: object_spec(n).half_size for n in wanted}, rng, lying=lying,
                               optional=frozenset(wanted) - set(self.task_objects), table_height=TABLE_HEIGHT)
        objects = tuple(o for o in wanted if o in layout)  # distractors that did not fit are left out
        scene = self._build_scene(objects)
        if scene is not self.scene:
            self.scene, self.model = scene, scene.model
            self.data = mujoco.MjData(scene.model)
            self.controller = DiffIKController(scene)
        else:
            mujoco.mj_resetData(self.model, self.data)
        d = self.data
        _scene.reset_robot(scene, d)
        for name, (pos, quat) in layout.items():
            _scene.set_object_pose(scene, d, name, pos, quat)
        mujoco.mj_forward(self.model, d)
        for _ in range(SETTLE_STEPS):
            mujoco.mj_step(self.model, d)
        self.controller.reset(d)
        self._touched = None
        self.steps = 0
        state = self.world_state()
        self._detector.reset(state)
        return self._obs(), {"success": False, "unstable": False, "objects": objects}

    def _build_scene(self, objects: tuple[str, ...]) -> Scene:
        """The compiled scene of one episode's ``objects`` (cached; chapter 6's hand env builds another)."""
        return _scene.build_scene(objects, self.robot, self.camera_fovy)

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        if self.data is None:
            raise RuntimeError("call reset() before step()")
        executed = self.controller.apply(self.data, action)
        m, d = self.model, self.data
        codes = []
        for k in range(1, SUBSTEPS + 1):
            mujoco.mj_step(m, d)
            if k % CONTACT_SAMPLE_EVERY == 0:
                codes.append(_scene.contact_codes(self.scene, d))
        self._touched = _scene.pair_names(self.scene, np.concatenate(codes))
        self.steps += 1
        unstable = not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
                        and float(np.abs(d.qvel).max(initial=0.0)) < UNSTABLE_SPEED)
        success = False if unstable else bool(self._detector.update(self.world_state()))
        truncated = unstable or self.steps >= self.max_steps
        info = {"success": success, "unstable": unstable, "action": executed}
        return self._obs(), float(success), success, truncated, info

    # ------------------------------------------------------------------ views
    def _obs(self) -> dict[str, np.ndarray]:
        sc, d = self.scene, self.data
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[sc.grip_site])
        closure = 1.0 - _scene.gripper_opening(sc, d) / MAX_OPENING
        return {
            "image": (self.render_frame(self.image_size, self.image_size) if self.render_images
                      else np.zeros((self.image_size, self.image_size, 3), np.uint8)),
            "ee_pos": d.site_xpos[sc.grip_site].astype(np.float32),
            "ee_quat": quat.astype(np.float32),
            "gripper": np.array([np.clip(closure, 0.0, 1.0)], np.float32),
            "joints": d.qpos[sc.arm_qpos].astype(np.float32),
        }

    def world_state(self) -> WorldState:
        """The :class:`WorldState` of the current step (what success detectors read).

        Its contacts are every pair that touched at any of the step's sampled
        substeps (:data:`CONTACT_SAMPLE_EVERY`), since soft contacts of sliding or
        pressed objects chatter; after ``reset`` or a teleport, the contacts of now.
        """
        return _state.world_state(self.scene, self.data, self._touched)

    def set_object_pose(self, name: str, pos: Sequence[float], quat: Sequence[float] = (1, 0, 0, 0)) -> None:
        """Teleport object ``name`` (zero velocity) and recompute derived quantities."""
        _scene.set_object_pose(self.scene, self.data, name, pos, quat)
        mujoco.mj_forward(self.model, self.data)
        self._touched = None

    def render_frame(self, width: int, height: int | None = None,
                     camera: int | str | mujoco.MjvCamera = _scene.CAMERA) -> np.ndarray:
        """An RGB frame of any size (up to 640x480) from the head camera or any ``MjvCamera``."""
        if self._camera is None:
            self._camera = Camera()  # ours (_owns_camera): none was passed in
        return self._camera.render(self.model, self.data, int(width), int(height or width), camera)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self.data is None:
            return None
        return self.render_frame(self.image_size, self.image_size)

    def close(self) -> None:
        if getattr(self, "_camera", None) is not None:
            if self._owns_camera:
                self._camera.close()
            self._camera = None


def make_env(task: Any, *, distractors: int | str = 1, robot: int = 0, seed: int | None = None,
             image_size: int = IMAGE_SIZE, max_steps: int | None = None, render_images: bool = True,
             camera: Camera | None = None, camera_fovy: float = CAMERA_FOVY) -> BCZEnv:
    """The environment of ``task`` (a sentence of the paper or a :class:`~bcz_lib.tasks.Task`; chapter 1).

    ``distractors``: 1, ``"4-5"`` or an int 0-5 (the paper's 1 vs 4-5 setting).
    ``robot``: one of the 12 robot variants (:mod:`bcz_lib.sim.variation`).
    ``seed``: seeds the first ``reset()`` (same seed, same world: identical first
    image and states). ``image_size``: side of the square head-camera image
    (64-128 in the book; default :data:`~bcz_lib.modes.IMAGE_SIZE`). ``max_steps``: override the per-skill limit.
    ``render_images=False`` skips the camera (the observation's image is black):
    for scripted experts measured without a policy, about 3x faster.
    ``camera``: a :class:`~bcz_lib.sim.render.Camera` to render with instead of a
    new one (its GL context costs ~0.2 s to create); the env does not close it.
    ``camera_fovy``: the head camera's field of view, degrees (default the nominal 50;
    narrower frames the workspace tighter, every robot variant scaled alike).
    """
    return BCZEnv(task, distractors=distractors, robot=robot, seed=seed, image_size=image_size,
                  max_steps=max_steps, render_images=render_images, camera=camera, camera_fovy=camera_fovy)
