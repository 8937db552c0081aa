"""Human videos: the same tasks done by a floating hand, 5x faster, filmed from many viewpoints (chapter 6; paper §4, §5.1, App. B).

BC-Z can be told what to do by a video of a person doing it (§5.1). The paper
collected 18,726 such videos of the 100 training tasks "in a variety of home
and office environments", each scene "recorded simultaneously by several
webcams from different viewpoints. Each viewpoint is treated as a different
example of the task", and "human videos could be demonstrated 5x-7x faster
than a teleoperated robot" (App. B, "Human Video Data Collection"). This module
is the simulator's counterpart, and the source of the human-to-robot domain gap
that chapter 6's video encoder must bridge:

* **A different embodiment.** A skin-coloured hand -- a palm, two fingers and a
  thumb made of primitives, a wrist ending in a sleeve cuff -- floating in the
  air, with no arm. Under the skin the hand is the Panda's hand: its fingers
  are the Panda's finger joints, so grasps, contacts and the success detectors
  (:mod:`bcz_lib.success`) work exactly as for the robot, while the arm is
  invisible (its meshes go to a hidden geom group) and intangible (its links
  stop colliding). Six skin tones / sleeves stand for six people
  (:data:`HUMANS`); each moves in its own style (:class:`~bcz_lib.operators.Operator`
  parameters: approach height, a little path noise and grasp offset, never a
  hesitation), at the full speed of the hand.
* **The same tasks.** The scripted experts of chapter 2 (:func:`bcz_lib.experts.expert_for`)
  plan every skill of :data:`bcz_lib.tasks.SKILLS`, closed loop, on the
  task's objects and a random number of distractors at seeded poses.
* **Faster.** The recording keeps one frame every :data:`SPEEDUP` = 5 control
  steps (plus the first and the last), and the video is played back at the
  robot's 10 Hz: a person five times faster than the fastest robot operator
  (``speed=1``), 6-7x faster than the average one -- the paper's 5x-7x.
  ``metadata["robot_steps"]`` keeps the number of steps the motion took at the
  robot's pace.
* **Other places, other cameras.** Each recording happens in one of
  :data:`N_ROOMS` rooms (:func:`room`: table colours and texture, floor, four
  walls, light direction and strength, ambient light, camera field of view; a
  pure function of the room id, like the 12 "robots") and is filmed by
  :data:`VIEWS` webcams at once, each at a random viewpoint around the table
  (:func:`sample_viewpoints`: azimuth +-70 deg around the robot's head camera,
  elevation 30-65 deg, 0.75-1.2 m away). Every view is stored as its own episode.

Episodes (:mod:`bcz_lib.episodes`, ``kind="human"``): ``images`` are the filmed
frames; ``ee_pos`` / ``ee_quat`` / ``gripper`` the hand's pose and closure at
those frames (what a hand tracker would give); ``joints`` are NaN (there is no
arm) and ``actions`` zeros (a person's video has no robot actions; nothing
trains on them -- :func:`bcz_lib.dataset.select_episodes` reads only
``expert`` and ``hgdagger`` episodes); ``timestamps`` are the video's (10 Hz);
metadata add ``embodiment``, ``room``, ``viewpoint``, ``view``, ``views``,
``speedup``, ``robot_steps`` and ``rollout`` (views of one rollout share it).

``bcz human-videos`` (:func:`collect_human_videos`; the command line is
:mod:`bcz_lib.commands.human_videos`) records them resumably and in parallel,
in the manner of ``bcz collect`` (with its helpers and worker pool, :mod:`bcz_lib.pool`): a seeded schedule of
rollouts (task, person, room, env seed, viewpoints), one rollout
per job, its views written atomically to ``<out>/episodes/<rollout>_v<k>.npz``
and catalogued by the parent (``<out>/catalog.sqlite``). Training tasks go to
split ``train``, except the last ``--val-rollouts`` rollouts of each task,
which go to ``val`` (the "held-out videos of training tasks" that measure video
accuracy, ``table:video-batch``); held-out tasks go to ``heldout-eval`` only
(they condition the policy at test time and are never trained on).
"""

from __future__ import annotations

import functools
import math
import os
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.operators import Operator
from bcz_lib.runs import now
from bcz_lib.tasks import Task, get_task

#: Frames kept per control step of the motion: the person is this many times faster than the robot.
SPEEDUP = 5
#: Webcams filming each recording (each view is one episode).
VIEWS = 2
#: Rooms the recordings happen in ("a variety of home and office environments").
N_ROOMS = 16
#: Distractors on the table during a recording (object configurations vary more than the robot's).
DEFAULT_DISTRACTORS = "1-5"
EPISODE_DIR = "episodes"
HIDDEN_GROUP = 3  # geom group the default MjvOption does not draw (the Panda's collision geoms live there)
HAND_GROUP = 1


# --------------------------------------------------------------------------- 1. people
@dataclass(frozen=True)
class Demonstrator:
    """One person of the human videos: how the hand looks (skin, sleeve) and moves (``style``)."""

    name: str
    style: Operator
    skin: tuple[float, float, float, float]
    sleeve: tuple[float, float, float, float]


def _person(name: str, approach: float, noise: float, offset: float, skin: tuple, sleeve: tuple) -> Demonstrator:
    return Demonstrator(name, Operator(f"human:{name}", speed=1.0, approach_height=approach, path_noise=noise,
                                       pause_prob=0.0, pause_steps=0, grasp_offset=offset),
                        (*skin, 1.0), (*sleeve, 1.0))


#: The six people of the videos. They all move at the hand's full speed (``speed=1``) without hesitating.
HUMANS: tuple[Demonstrator, ...] = (
    _person("hana", 0.06, 0.001, 0.002, (0.96, 0.80, 0.69), (0.15, 0.25, 0.55)),
    _person("ivo", 0.09, 0.002, 0.003, (0.87, 0.67, 0.52), (0.55, 0.12, 0.12)),
    _person("jun", 0.07, 0.001, 0.001, (0.78, 0.58, 0.42), (0.85, 0.85, 0.82)),
    _person("kemi", 0.05, 0.002, 0.002, (0.55, 0.37, 0.25), (0.95, 0.65, 0.10)),
    _person("lars", 0.10, 0.003, 0.003, (0.98, 0.86, 0.78), (0.10, 0.10, 0.12)),
    _person("maya", 0.08, 0.001, 0.002, (0.36, 0.24, 0.16), (0.20, 0.55, 0.30)),
)


def get_human(who: int | str | Demonstrator) -> Demonstrator:
    """A person of :data:`HUMANS` by index or name."""
    if isinstance(who, Demonstrator):
        return who
    if isinstance(who, (int, np.integer)):
        return HUMANS[int(who) % len(HUMANS)]
    for h in HUMANS:
        if who in (h.name, h.style.name):
            return h
    raise KeyError(f"unknown person {who!r}; the people of the human videos are {', '.join(h.name for h in HUMANS)}")


# --------------------------------------------------------------------------- 2. rooms and viewpoints
@dataclass(frozen=True)
class Room:
    """Where a recording happens: table, floor, walls, light and the webcams' field of view."""

    id: int
    table_rgb1: tuple[float, float, float]
    table_rgb2: tuple[float, float, float]
    table_texture: str  # "flat" | "checker" | "grid"
    floor_rgb: tuple[float, float, float]
    wall_rgb: tuple[float, float, float]
    light_dir: tuple[float, float, float]
    light_diffuse: float
    ambient: float
    fovy: float


def room(room_id: int) -> Room:
    """Room ``room_id`` (0..N_ROOMS-1), a pure function of its id."""
    if not isinstance(room_id, (int, np.integer)) or not 0 <= int(room_id) < N_ROOMS:
        raise ValueError(f"room must be an int in 0..{N_ROOMS - 1}, got {room_id!r}")
    rng = np.random.default_rng(104729 * int(room_id) + 31)
    t = lambda v: tuple(float(x) for x in np.round(v, 4))  # noqa: E731
    base = rng.uniform(0.15, 0.95, 3)
    return Room(int(room_id), t(base), t(np.clip(base * rng.uniform(0.6, 0.9), 0, 1)),
                ("flat", "checker", "grid")[int(rng.integers(3))], t(rng.uniform(0.1, 0.8, 3)),
                t(rng.uniform(0.2, 0.95, 3)), t([rng.uniform(-0.7, 0.7), rng.uniform(-0.7, 0.7), -1.0]),
                float(round(rng.uniform(0.4, 0.9), 3)), float(round(rng.uniform(0.2, 0.5), 3)),
                float(round(rng.uniform(40.0, 55.0), 2)))


@dataclass(frozen=True)
class Viewpoint:
    """A webcam: MuJoCo free-camera parameters (metres, degrees) looking at ``lookat``."""

    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float

    def camera(self) -> Any:
        """This viewpoint as a ``mujoco.MjvCamera``."""
        from bcz_lib.sim.render import overview_camera

        return overview_camera(self.lookat, self.distance, self.azimuth, self.elevation)

    def position(self) -> np.ndarray:
        """Where the camera is (world, metres)."""
        az, el = math.radians(self.azimuth), math.radians(self.elevation)
        forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        return np.asarray(self.lookat) - self.distance * forward


#: The robot's nominal head camera as a free camera looks along azimuth -46.7, elevation -52.5 deg.
HEAD_AZIMUTH = -46.7
AZIMUTH_RANGE = 70.0  # +- degrees around it
ELEVATION = (-65.0, -30.0)
DISTANCE = (0.75, 1.2)
LOOKAT = (0.53, 0.0, 0.03)
LOOKAT_JITTER = 0.06


def sample_viewpoints(rng: np.random.Generator, n: int = VIEWS) -> list[Viewpoint]:
    """``n`` random webcam viewpoints around the table (see the module docstring for the ranges)."""
    out = []
    for _ in range(int(n)):
        lookat = np.asarray(LOOKAT) + np.r_[rng.uniform(-LOOKAT_JITTER, LOOKAT_JITTER, 2), 0.0]
        out.append(Viewpoint(tuple(float(v) for v in np.round(lookat, 4)), float(round(rng.uniform(*DISTANCE), 4)),
                             float(round(HEAD_AZIMUTH + rng.uniform(-AZIMUTH_RANGE, AZIMUTH_RANGE), 3)),
                             float(round(rng.uniform(*ELEVATION), 3))))
    return out


# --------------------------------------------------------------------------- 3. the hand scene
def _room_variant(r: Room) -> Any:
    """The :class:`~bcz_lib.sim.variation.RobotVariant` fields :func:`bcz_lib.sim.scene._build` reads, for a room."""
    from bcz_lib.sim.variation import CAMERA_FOVY, CAMERA_LOOKAT, CAMERA_POS, RobotVariant

    return RobotVariant(1000 + r.id, tuple(CAMERA_POS), tuple(CAMERA_LOOKAT), CAMERA_FOVY, (1.0, 1.0, 1.0, 1.0),
                        r.table_rgb1, r.table_rgb2, r.table_texture, r.light_dir, r.light_diffuse, r.ambient)


def _dress(spec: Any, r: Room, human: Demonstrator) -> None:
    """Edit the robot scene into a room with a floating hand: hide and disarm the Panda, add the hand and walls."""
    import mujoco

    g_box, g_cap, g_cyl = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER
    for body in spec.bodies:
        if not body.name.startswith("panda0_"):
            continue
        is_arm = body.name.startswith("panda0_link") and body.name != "panda0_link7"
        for g in body.geoms:
            if g.contype == 0 and g.conaffinity == 0:
                g.group = HIDDEN_GROUP  # the Panda's visual meshes: not drawn
            elif is_arm or g.meshname == "link7_col":
                g.contype, g.conaffinity = 0, 0  # the invisible arm (and the wrist flange) touches nothing
    skin, sleeve = list(human.skin), list(human.sleeve)

    def visual(body: Any, **kw: Any) -> None:
        body.add_geom(contype=0, conaffinity=0, group=HAND_GROUP, **kw)

    # The fingers close along link7's (1, 1, 0) diagonal (the finger bodies sit at +-(0.028, 0.028, 0.165)).
    diag = [math.cos(math.pi / 8), 0.0, 0.0, math.sin(math.pi / 8)]
    link7 = spec.body("panda0_link7")
    visual(link7, type=g_box, size=[0.05, 0.02, 0.027], pos=[0, 0, 0.145], quat=diag, rgba=skin)  # palm
    visual(link7, type=g_cyl, size=[0.024, 0.025], pos=[0, 0, 0.094], rgba=skin)  # wrist
    visual(link7, type=g_cyl, size=[0.034, 0.025], pos=[0, 0, 0.045], rgba=sleeve)  # sleeve cuff
    for x in (-0.009, 0.009):  # index and middle finger
        visual(spec.body("panda0_leftfinger"), type=g_cap, size=[0.0085, 0, 0],
               fromto=[x, 0.012, 0.008, x, 0.011, 0.092], rgba=skin)
    visual(spec.body("panda0_rightfinger"), type=g_cap, size=[0.0105, 0, 0],  # thumb
           fromto=[0.0, -0.012, 0.01, 0.0, -0.011, 0.088], rgba=skin)

    spec.visual.global_.fovy = r.fovy  # the webcams' field of view (free cameras use it)
    floor = spec.geom("floor")
    floor.rgba = [*r.floor_rgb, 1.0]
    wall = [*r.wall_rgb, 1.0]
    for pos, size in (([2.0, 0, 0.2], [0.02, 2.2, 1.0]), ([-1.1, 0, 0.2], [0.02, 2.2, 1.0]),
                      ([0.45, 1.6, 0.2], [1.6, 0.02, 1.0]), ([0.45, -1.6, 0.2], [1.6, 0.02, 1.0])):
        visual(spec.worldbody, type=g_box, size=size, pos=pos, rgba=wall)


_SCENES: "OrderedDict[tuple, Any]" = OrderedDict()
SCENE_CACHE_SIZE = 16


def hand_scene(objects: Sequence[str], room_id: int = 0, human: int | str | Demonstrator = 0) -> Any:
    """The compiled :class:`~bcz_lib.sim.scene.Scene` of ``objects`` in room ``room_id`` with ``human``'s hand (cached)."""
    from bcz_lib.sim import scene as _scene

    r, h = room(room_id), get_human(human)
    objs = tuple(objects)
    key = (objs, r.id, h.name)
    if key in _SCENES:
        _SCENES.move_to_end(key)
        return _SCENES[key]
    built = _scene._build(objs, _room_variant(r), customize=lambda spec: _dress(spec, r, h))
    _SCENES[key] = built
    while len(_SCENES) > SCENE_CACHE_SIZE:
        _SCENES.popitem(last=False)
    return built


@functools.lru_cache(maxsize=1)
def _hand_env_class() -> type:
    from bcz_lib.sim.env import BCZEnv

    class HandEnv(BCZEnv):
        """:class:`~bcz_lib.sim.env.BCZEnv` whose scenes are :func:`hand_scene` s (same layouts, detectors, limits)."""

        def __init__(self, task: Any, *, room_id: int = 0, human: int | str | Demonstrator = 0, **kwargs: Any) -> None:
            self.room = room(room_id)
            self.human = get_human(human)
            super().__init__(task, robot=0, **kwargs)

        def _build_scene(self, objects: tuple[str, ...]) -> Any:
            return hand_scene(objects, self.room.id, self.human)

    return HandEnv


def make_hand_env(task: Task | str, *, room_id: int = 0, human: int | str | Demonstrator = 0,
                  distractors: int | str = DEFAULT_DISTRACTORS, seed: int | None = None, image_size: int = IMAGE_SIZE,
                  max_steps: int | None = None, camera: Any = None) -> Any:
    """The environment of ``task`` with the floating hand in room ``room_id`` (no head-camera rendering per step)."""
    return _hand_env_class()(task, room_id=room_id, human=human, distractors=distractors, seed=seed,
                             image_size=image_size, max_steps=max_steps, render_images=False, camera=camera)


# --------------------------------------------------------------------------- 4. one recording
@dataclass
class HumanRecording:
    """One rollout of the hand and its views: ``episodes[k]`` is the video of webcam ``k``."""

    episodes: list[Any]
    robot_steps: int  # control steps the motion took at the robot's pace
    success: bool  # the task's success detector fired
    wall_s: float

    @property
    def length(self) -> int:
        """Steps of each video (all views have the same)."""
        return self.episodes[0].length if self.episodes else 0


def record_human_video(task: Task | str, *, seed: int = 0, room_id: int = 0, human: int | str | Demonstrator = 0,
                       viewpoints: Sequence[Viewpoint] | None = None, views: int = VIEWS, image_size: int = IMAGE_SIZE,
                       distractors: int | str = DEFAULT_DISTRACTORS, speedup: int = SPEEDUP,
                       max_steps: int | None = None, camera: Any = None, rollout: int | None = None,
                       view_ids: Sequence[int] | None = None) -> HumanRecording:
    """Record ``task`` done by ``human``'s hand in room ``room_id``, filmed from ``viewpoints`` (chapter 6).

    The scene is the one ``make_env(task, seed=seed, distractors=...)`` builds
    (same objects, same poses), with the hand instead of the robot. The
    scripted expert of the task drives the hand in ``human``'s style until the
    success detector fires or the skill's step limit; every ``speedup``-th
    state is filmed (and the first and last). ``viewpoints`` default to
    ``views`` random ones drawn from ``seed``. ``view_ids`` renders only those
    views (resuming a partly written rollout); the rest are not rendered.
    Returns a :class:`HumanRecording` whose episodes are ready for
    :func:`bcz_lib.episodes.write_episode`.
    """
    from bcz_lib.episodes import Episode
    from bcz_lib.experts import expert_for
    from bcz_lib.sim.controller import CONTROL_DT
    from bcz_lib.sim.env import parse_distractors

    if int(speedup) < 1:
        raise ValueError(f"speedup must be >= 1, got {speedup}")
    t0 = time.perf_counter()
    task = get_task(task)
    person = get_human(human)
    if viewpoints is None:
        viewpoints = sample_viewpoints(np.random.default_rng([int(seed), 7]), views)
    viewpoints = list(viewpoints)
    chosen = list(range(len(viewpoints))) if view_ids is None else [int(k) for k in view_ids]
    cams = {k: viewpoints[k].camera() for k in chosen}
    lo, hi = parse_distractors(distractors)
    env = make_hand_env(task, room_id=room_id, human=person, distractors=distractors, seed=seed,
                        image_size=image_size, max_steps=max_steps, camera=camera)
    frames: dict[int, list[np.ndarray]] = {k: [] for k in chosen}
    states: dict[str, list[np.ndarray]] = {"ee_pos": [], "ee_quat": [], "gripper": []}

    def film(obs: dict) -> None:
        for k, cam in cams.items():
            frames[k].append(env.render_frame(image_size, image_size, camera=cam))
        for key in states:
            states[key].append(np.asarray(obs[key], np.float32))

    try:
        obs, info = env.reset(seed=int(seed))
        objects = [str(o) for o in info.get("objects", env.scene.objects)]
        expert = expert_for(task, person.style, int(seed))
        expert.reset(env)
        film(obs)
        steps, success, done = 0, False, False
        while not done:
            obs, _, terminated, truncated, info = env.step(expert.act(env))
            steps += 1
            success = success or bool(info.get("success", False))
            done = bool(terminated or truncated)
            if steps % int(speedup) == 0 or done:
                film(obs)
    finally:
        env.close()
    n = len(states["ee_pos"]) - 1
    meta = {"task": task.sentence, "family": task.family, "kind": "human", "operator": person.style.name,
            "robot": None, "seed": int(seed), "distractors": str(lo) if lo == hi else f"{lo}-{hi}",
            "success": bool(success), "detector_success": bool(success), "embodiment": "floating hand",
            "room": int(room_id), "views": len(viewpoints), "speedup": int(speedup), "robot_steps": int(steps),
            "objects": objects, "has_actions": False, "rollout": None if rollout is None else int(rollout),
            "created_at": now()}
    episodes = []
    for k in chosen:
        episodes.append(Episode(
            images=np.stack(frames[k]).astype(np.uint8), ee_pos=np.stack(states["ee_pos"]),
            ee_quat=np.stack(states["ee_quat"]), gripper=np.stack(states["gripper"]).reshape(n + 1, 1),
            joints=np.full((n + 1, 7), np.nan, np.float32), actions=np.zeros((n, 7), np.float32),
            interventions=np.zeros(n, bool), engaged=np.zeros(n, bool),
            timestamps=np.arange(n + 1, dtype=np.float64) * CONTROL_DT,
            metadata={**meta, "view": k, "viewpoint": asdict(viewpoints[k])}))
    return HumanRecording(episodes, int(steps), bool(success), time.perf_counter() - t0)


# --------------------------------------------------------------------------- 5. the schedule
@dataclass(frozen=True)
class RolloutSpec:
    """One scheduled recording: its task, person, room, env seed, webcams and split."""

    index: int
    task: str
    human: str
    room: int
    seed: int
    viewpoints: tuple[Viewpoint, ...]
    split: str

    def relpath(self, view: int) -> str:
        return f"{EPISODE_DIR}/{self.index:06d}_v{view}.npz"

    @property
    def relpaths(self) -> list[str]:
        return [self.relpath(k) for k in range(len(self.viewpoints))]


def rollouts_per_task(videos_per_task: int, views: int = VIEWS) -> int:
    """Recordings needed for ``videos_per_task`` videos with ``views`` webcams each."""
    return max(1, math.ceil(int(videos_per_task) / max(1, int(views))))


def schedule_videos(tasks: Sequence[str | Task], videos_per_task: int, seed: int = 0, *, views: int = VIEWS,
                    val_rollouts: int = 1) -> list[RolloutSpec]:
    """The seeded recordings of a collection, in random order (a pure function of the arguments).

    Each task gets :func:`rollouts_per_task` recordings; for a training task the
    last ``val_rollouts`` of them (never all) go to split ``val``, the rest to
    ``train``; every recording of a held-out task goes to ``heldout-eval``.
    """
    resolved = [get_task(t) for t in tasks]
    per = rollouts_per_task(videos_per_task, views)
    rng = np.random.default_rng(seed)
    order = rng.permutation(np.repeat(np.arange(len(resolved)), per))
    seen: dict[int, int] = {}
    specs = []
    for i, k in enumerate(order):
        task = resolved[int(k)]
        j = seen.get(int(k), 0)
        seen[int(k)] = j + 1
        if task.family == "heldout":
            split = "heldout-eval"
        else:
            split = "val" if j >= per - min(int(val_rollouts), per - 1) else "train"
        specs.append(RolloutSpec(i, task.sentence, HUMANS[int(rng.integers(len(HUMANS)))].name,
                                 int(rng.integers(N_ROOMS)), int(rng.integers(2**31 - 1)),
                                 tuple(sample_viewpoints(rng, views)), split))
    return specs


# --------------------------------------------------------------------------- 6. collection (like `bcz collect`)
def _record_one(job: tuple[RolloutSpec, list[int], dict, str]) -> tuple[int, list[str], float]:
    """Run one rollout and write its missing views (in a worker); ``(index, relpaths, cpu s)``. No catalog."""
    from bcz_lib.episodes import write_episode
    from bcz_lib.pool import shared_camera

    spec, view_ids, cfg, out = job
    cpu0 = time.process_time()
    try:
        rec = record_human_video(spec.task, seed=spec.seed, room_id=spec.room, human=spec.human,
                                 viewpoints=spec.viewpoints, image_size=cfg["image_size"],
                                 distractors=cfg["distractors"], speedup=cfg["speedup"], max_steps=cfg["max_steps"],
                                 camera=shared_camera(), rollout=spec.index, view_ids=view_ids)
        written = []
        for k, episode in zip(view_ids, rec.episodes):
            write_episode(Path(out) / spec.relpath(k), episode)
            written.append(spec.relpath(k))
    except Exception as e:  # noqa: BLE001 - name the recording; the finished ones stay catalogued
        raise RuntimeError(f"human video {spec.index} ({spec.task!r}, {spec.human}, room {spec.room}, seed "
                           f"{spec.seed}) failed: {type(e).__name__}: {e}. Videos finished so far are kept; rerun "
                           f"the same command to resume.") from None
    return spec.index, written, time.process_time() - cpu0


def collect_human_videos(tasks: Sequence[str | Task], videos_per_task: int, out: str | os.PathLike, *,
                         workers: int = 1, views: int = VIEWS, distractors: int | str = DEFAULT_DISTRACTORS,
                         image_size: int = IMAGE_SIZE, seed: int = 0, speedup: int = SPEEDUP, val_rollouts: int = 1,
                         max_steps: int | None = None, progress: bool = True) -> Any:
    """Record (or resume recording) about ``videos_per_task`` human videos of each task into ``out``.

    Resumable like :func:`bcz_lib.collect.collect`: the arguments are stored in
    ``<out>/collect.json`` (a rerun with others is refused); catalogued videos
    are skipped, complete files not yet catalogued are catalogued, stray temp
    files and unreadable files are deleted, and the missing views of each
    recording are recorded again (same seed, same video). Returns a
    :class:`bcz_lib.collect.CollectResult` (counting videos).
    """
    from tqdm import tqdm

    from bcz_lib.collect import CollectArgumentsError, CollectResult, open_collection, resume_status
    from bcz_lib.episodes import read_metadata
    from bcz_lib.pool import run_jobs
    from bcz_lib.sim.env import parse_distractors

    resolved = [get_task(t) for t in tasks]  # unknown sentences fail here, before any work
    if not resolved:
        raise CollectArgumentsError("no tasks given (use --tasks SENTENCE ..., --all-train or --heldout)")
    if videos_per_task < 1 or workers < 1 or views < 1 or speedup < 1:
        raise CollectArgumentsError("--videos-per-task, --workers, --views and --speedup must be at least 1")
    lo, hi = parse_distractors(distractors)
    distractors = str(lo) if lo == hi else f"{lo}-{hi}"
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("LP_NUM_THREADS", "1")
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cfg = {"kind": "human", "tasks": [t.sentence for t in resolved], "videos_per_task": int(videos_per_task),
           "views": int(views), "seed": int(seed), "distractors": distractors, "image_size": int(image_size),
           "speedup": int(speedup), "val_rollouts": int(val_rollouts),
           "max_steps": None if max_steps is None else int(max_steps)}
    specs = schedule_videos(resolved, videos_per_task, seed, views=views, val_rollouts=val_rollouts)
    cat = open_collection(out, cfg)
    try:
        catalogued = cat.paths()
        already = recovered = repaired = 0
        jobs: list[tuple[RolloutSpec, list[int], dict, str]] = []
        for s in specs:
            missing = []
            for k, rel in enumerate(s.relpaths):
                status = resume_status(cat, catalogued, out, rel, s.task, s.split)
                already += status == "already"
                recovered += status == "recovered"
                repaired += status == "repaired"
                if status in ("repaired", "missing"):
                    missing.append(k)
            if missing:
                jobs.append((s, missing, cfg, str(out)))
        total = sum(len(s.viewpoints) for s in specs)
        pending = sum(len(j[1]) for j in jobs)
        bar = tqdm(total=total, initial=total - pending, desc="human videos", unit="video", disable=not progress,
                   dynamic_ncols=True)
        split_of = {s.index: s.split for s in specs}
        steps = 0
        worker_cpu = 0.0

        def record(index: int, rels: list[str], cpu_s: float) -> None:
            nonlocal steps, worker_cpu
            worker_cpu += cpu_s
            for rel in rels:
                if rel not in catalogued:  # (a repaired file keeps its catalog row)
                    cat.add(out / rel, split=split_of[index])
                steps += int(read_metadata(out / rel)["length"])
                bar.update(1)

        n_workers, startup, elapsed, parent_cpu = run_jobs(jobs, _record_one, record, workers)
        parent_cpu -= worker_cpu if n_workers == 1 else 0.0
        bar.close()
        return CollectResult(str(out), str(cat.path), total, already, recovered, repaired, pending, steps,
                             n_workers, round(startup, 3), round(elapsed, 3), round(worker_cpu, 3),
                             round(parent_cpu, 3))
    finally:
        cat.close()


__all__ = ["DEFAULT_DISTRACTORS", "Demonstrator", "HUMANS", "HumanRecording", "N_ROOMS", "Room", "RolloutSpec",
           "SPEEDUP", "VIEWS", "Viewpoint", "collect_human_videos", "get_human", "hand_scene", "make_hand_env",
           "record_human_video", "room", "rollouts_per_task", "sample_viewpoints", "schedule_videos"]
