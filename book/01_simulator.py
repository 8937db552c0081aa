# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3 (bcz)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Chapter 1 — The simulator: tabletop, arm, objects, tasks, success
#
# *Paper: §4 (data collection setup) and Appendix B (object sets, task families,
# collection protocol); the task sentences of Tables `traintasks`,
# `remainingtrainsubtasks` and `holdouttasks`.*
#
# **After this chapter you can**
#
# 1. build the simulated world of any of the paper's 128 tasks and read its observation;
# 2. drive the arm with BC-Z actions (end-effector deltas at 10 Hz) through the
#    differential-IK controller;
# 3. explain how each skill's success is decided from simulator state, and test a detector;
# 4. vary the "robot" (camera, colours, light, table) the way the paper's 12 robots varied;
# 5. show a rollout in meshcat, live or as a static page.

# %% [markdown]
# ## Why a simulator
#
# BC-Z's data came from 12 real robots in three offices: 25,877 demonstrations over
# months. The paper's claims are about what a policy learns from such data, and a
# student cannot rerun them on real hardware. A simulator gives us the same *kinds* of
# things — a 7-DoF arm with a parallel gripper, one head camera, two object sets, 128
# tasks stated in words, randomised scenes and distractors, different robots — in a
# form a laptop can run at a hundred steps a second. It also gives us something the
# paper did not have: a success detector that is a precise, testable predicate, where
# the paper relied on human judges.

# %%
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering; set before mujoco starts

import math

import matplotlib.pyplot as plt
import numpy as np

import bcz_lib
from bcz_lib import modes, success, tasks
from bcz_lib.exercises import ch1 as exercises
from bcz_lib.sim import motion, objects, render, scene, variation

SIZES = modes.sizes()
print("mode:", modes.mode(), "| image size:", SIZES.image_size)

# %% [markdown]
# ## The scene
#
# A Franka Panda stands at the back of a table; a fixed "head" camera looks down at
# the table from behind the arm, like the head camera of the paper's robots. An
# environment is built for one task: its objects, plus distractors drawn from the same
# object set, at random poses. The observation is a dictionary; the policy will see
# only `image`, the rest is for logging and for computing action labels (chapter 3).

# %%
env = bcz_lib.make_env("place the bottle in the ceramic bowl", distractors="4-5", seed=0, image_size=128)
obs, info = env.reset(seed=0)
for key, value in obs.items():
    print(f"{key:>8}: shape {value.shape}, dtype {value.dtype}")
print("objects in this scene:", info["objects"])

wide = env.render_frame(480, 360, render.overview_camera())
fig, axes = plt.subplots(1, 2, figsize=(10, 4))
axes[0].imshow(obs["image"])
axes[0].set_title("head camera (what the policy sees), 128 px")
axes[1].imshow(wide)
axes[1].set_title("an overview camera (for us)")
for ax in axes:
    ax.axis("off")
plt.show()

# %% [markdown]
# The environment is a Gymnasium one, registered as `bcz/Tabletop-v0` when `bcz_lib` is
# imported, so any Gymnasium tool can make it by name (the keyword arguments are
# `make_env`'s):

# %%
import gymnasium

gym_env = gymnasium.make(bcz_lib.ENV_ID, task="place the bottle in the ceramic bowl", distractors="4-5", seed=0,
                         image_size=128)
gym_obs, _ = gym_env.reset(seed=0)
print(gym_env.spec.id, "->", type(gym_env.unwrapped).__name__, "| the same first image as above:",
      bool((gym_obs["image"] == obs["image"]).all()))
assert (gym_obs["image"] == obs["image"]).all()
gym_env.close()

# %% [markdown]
# ## Two object sets
#
# The paper used two sets of household objects (App. B). Set 1 — eraser, bottle,
# ceramic cup, ceramic bowl, pepper, white sponge — serves the 21-task family, which
# has many different skills. Set 2 — fifteen objects from sponges and fruit to bowls,
# cups and a tray — serves the 79-task family, mostly pick-and-place and wiping. Here
# each object is a rigid body made of a few primitive shapes with a recognisable
# colour. The bowls, cups and the tray are hollow: walls around a floor, so that
# something placed in them really stays inside.

# %%
camera = render.Camera()
fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
for ax, (title, names) in zip(axes, [("object set 1", objects.OBJECT_SET_1), ("object set 2", objects.OBJECT_SET_2)]):
    gallery_scene, gallery_data = scene.lineup(names)
    ax.imshow(camera.render(gallery_scene.model, gallery_data, 480, 360,
                            render.overview_camera(lookat=(0.55, 0.0, 0.0), distance=1.0, azimuth=180, elevation=-45)))
    ax.set_title(f"{title}: " + ", ".join(names), fontsize=7, wrap=True)
    ax.axis("off")
plt.show()

# %% [markdown]
# ## The tasks, in the paper's words
#
# A task is a sentence. The 21-task family and the 79-task family make the 100
# training tasks; the 28 held-out tasks are the zero-shot test of chapter 7. Each task
# carries its skill and its objects, parsed from the sentence. `bcz tasks` prints the
# same list from the shell. An unknown sentence is an error that suggests the nearest
# known ones.

# %%
families = ("21-task", "79-task", "heldout")
skills = tasks.SKILLS
counts = np.array([[sum(t.skill == s for t in tasks.all_tasks() if t.family == f) for s in skills] for f in families])
fig, ax = plt.subplots(figsize=(9, 3))
left = np.zeros(len(skills))
for row, family in zip(counts, families):
    ax.barh(skills, row, left=left, label=family)
    left += row
ax.set_xlabel("number of tasks")
ax.legend()
ax.set_title("128 tasks by skill and family")
plt.show()

try:
    tasks.get_task("put the grapes into the red bowl")
except tasks.UnknownTaskError as error:
    print(error)

# %% [markdown]
# ## Actions: end-effector deltas through differential IK
#
# BC-Z's action (§5.2) is a change of the end-effector pose — $\Delta\mathbf{p}$ in
# metres and $\Delta\boldsymbol\theta$ as an axis-angle in radians, both in the world
# frame — plus a gripper closure $g \in [0, 1]$, sent 10 times a second. The Panda's
# joints are position servos, so a controller turns each delta into joint targets by
# damped least squares on MuJoCo's Jacobian $J$:
#
# $$\Delta\mathbf{q} = J^\top \left(J J^\top + \lambda^2 I\right)^{-1} \mathbf{e},$$
#
# where $\mathbf{e}$ is the 6-D error between the target pose and the current one;
# the result is clipped to the joint ranges. A finite action outside the limits (more
# than 5 cm or 0.25 rad in one step) is clipped; a NaN is rejected with an error, since
# it always means a bug upstream.
#
# Below, the grip point is sent to three targets in turn with `motion.move_to`, which
# steps the environment with the (capped) remaining error as its action.

# %%
reach_env = bcz_lib.make_env("move the arm in a circular motion", distractors=0, seed=0, image_size=64)
reach_env.reset(seed=0)
trace, errors = [], []
for target in exercises.REACH_TARGETS:
    target = np.array(target)
    for _ in motion.move_to(reach_env, target, 0.0):
        position = reach_env.data.site_xpos[reach_env.scene.grip_site].copy()
        trace.append(position)
        errors.append(np.linalg.norm(position - target))
print(f"{len(errors)} control steps; final error {1000 * errors[-1]:.1f} mm")
fig, ax = plt.subplots(figsize=(7, 3))
ax.semilogy(np.array(errors) * 1000)
ax.set_xlabel("control step (10 Hz)")
ax.set_ylabel("distance to target (mm)")
ax.set_title("three reaches: at most 5 cm per step, then the servos settle")
plt.show()
assert errors[-1] < 0.005

try:
    reach_env.step(np.array([np.nan, 0, 0, 0, 0, 0, 0]))
except ValueError as error:
    print("rejected:", error)
reach_env.close()

# %% [markdown]
# ## Success detectors: predicates on simulator state
#
# The paper's evaluations were scored by people. Here every task has a detector that
# reads the *world state* — object poses, velocities and shapes, the gripper, and which
# things touch — every control step. "Place X in Y" means: X's centre is inside Y's
# opening, X sits between Y's floor and rim, the gripper has let go, and X is at rest.
# "Knock X over" means: X's tilt passed 60° and grew by more than 45° since the start.
# Every threshold is a named constant with a reason (see `bcz_lib/success.py`).
#
# We test the detector of "place the bottle in the ceramic bowl" on real simulator
# states: the scene as it starts, then the bottle teleported into the bowl and left to
# settle.

# %%
env.reset(seed=0)
detector = success.detector_for(env.task)
detector.reset(env.world_state())
print("at the start:            ", detector.update(env.world_state()))
bowl = env.world_state().objects["ceramic bowl"]
container = bowl.container
env.set_object_pose("bottle", bowl.pos + [0, 0, container.floor_z + objects.object_spec("bottle").half_size[2] + 0.01])
for _ in range(15):
    obs, _, terminated, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, 0], np.float32))
print("bottle dropped in the bowl:", info["success"], "| env terminated:", terminated)
assert info["success"] and terminated
plt.imshow(env.render_frame(320, 240, render.overview_camera(lookat=tuple(bowl.pos), distance=0.6, elevation=-50)))
plt.axis("off")
plt.title("success: the bottle is in the ceramic bowl")
plt.show()

# %%
knock = bcz_lib.make_env("knock the bottle over", distractors=1, seed=1, image_size=64)
knock.reset(seed=1)
bottle = knock.world_state().objects["bottle"]
print(f"tilt at the start: {math.degrees(bottle.tilt):.1f} deg")
lying = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)
knock.set_object_pose("bottle", [bottle.pos[0], bottle.pos[1], 0.04], lying)
for _ in range(10):
    _, _, done, _, info = knock.step(np.array([0, 0, 0, 0, 0, 0, 0], np.float32))
    if done:
        break
print(f"tilt after: {math.degrees(knock.world_state().objects['bottle'].tilt):.1f} deg; success: {info['success']}")
assert info["success"]
knock.close()

# %% [markdown]
# ## Many robots
#
# The paper collected data on 12 robots whose cameras, lighting and surroundings
# differed slightly, which helps a policy not overfit to one view. The simulator has
# 12 "robot" variants chosen by id: each jitters the camera pose and field of view,
# and changes the arm and table colours, the lighting and the table texture. The same
# task and seed on four robots:

# %%
fig, axes = plt.subplots(1, 4, figsize=(12, 3))
for ax, robot in zip(axes, (0, 3, 7, 11)):
    robot_env = bcz_lib.make_env("place the bottle in the ceramic bowl", distractors=1, robot=robot, seed=0, image_size=128)
    ax.imshow(robot_env.reset(seed=0)[0]["image"])
    ax.set_title(f"robot {robot}")
    ax.axis("off")
    robot_env.close()
plt.show()
robot7 = variation.robot_variant(7)
print(f"robot 7: camera at {np.round(robot7.camera_pos, 3)}, field of view {robot7.camera_fovy:.1f} deg, "
      f"table texture {robot7.table_texture!r}")

# %% [markdown]
# ## The robot in meshcat
#
# meshcat draws the MuJoCo scene in the browser in 3-D: rotate, zoom, scrub through a
# recorded rollout. `bcz_lib.viewer.MeshcatScene` converts every visual geom of the
# model; `record` turns a list of simulator states into an animation; and the scene is
# embedded below as a static page, which works without a running server. The rollout
# is a scripted top-down pick of the bottle (`motion.pick_up`), the simplest use of the
# action space. (`scene.live_url()` gives the address of the live viewer.)

# %%
from bcz_lib.viewer import MeshcatScene

pick_env = bcz_lib.make_env("pick up bottle", distractors=1, seed=1, image_size=SIZES.image_size)
pick_env.reset(seed=1)
qpos_frames = [pick_env.data.qpos.copy()]
filmstrip = []
for frame_obs in motion.pick_up(pick_env, "bottle"):
    qpos_frames.append(pick_env.data.qpos.copy())
    filmstrip.append(frame_obs["image"])
print(f"pick-up: {len(qpos_frames) - 1} control steps; success detector: {pick_env._detector.succeeded}")
assert pick_env.world_state().held("bottle")

viewer = MeshcatScene(pick_env.model, pick_env.data)
viewer.set_camera([1.6, -0.9, 0.9])
viewer.record(qpos_frames, fps=10)
viewer.display_inline(height=420)

# %%
picks = np.linspace(0, len(filmstrip) - 1, 6).astype(int)
fig, axes = plt.subplots(1, len(picks), figsize=(12, 2.4))
for ax, k in zip(axes, picks):
    ax.imshow(filmstrip[k])
    ax.set_title(f"step {k + 1}")
    ax.axis("off")
plt.suptitle("the same rollout through the head camera")
plt.show()

# %% [markdown]
# ## How fast is it?
#
# A control step is 50 physics substeps of 2 ms, the IK solve, the success detector and
# one camera render. `bcz bench env` measures control steps per second at 64, 96 and
# 128 px against a same-run ceiling (the bare physics and render cost). One short
# measurement here:

# %%
from bcz_lib.commands import bench

speed = bench.bench_env(sizes=(SIZES.image_size,), steps=30 if modes.is_quick() else 200)
print(speed)

# %% [markdown]
# ## Paper vs ours
#
# | | paper (App. B) | this book |
# |---|---|---|
# | arm | Everyday Robots 7-DoF arm, parallel gripper | Franka Panda (7 DoF + 2 fingers), from `gymnasium-robotics` |
# | control | VR teleop, end-effector deltas, 10 Hz | BC-Z actions at 10 Hz through damped-least-squares IK |
# | camera | one head camera, RGB | one head camera, RGB, 64–128 px |
# | objects | two sets of real household objects | the same 19 names built from primitives; containers hollow |
# | tasks | 21 + 79 training, 28 held out | the same 128 sentences |
# | success | judged by people | predicates on simulator state, unit-tested |
# | robots | 12 robots, 3 buildings | 12 variants: camera jitter, colours, lighting, table |
#
# Where the simulator differs: its objects are rigid (the towel and sponges do not
# deform), its camera sees perfectly sharp images without motion blur, its physics has
# no sensor noise, and its detectors never disagree with themselves. Tasks are
# therefore *cleaner* here; they are also *harder* in one way, because the policy will
# see tiny images and train for minutes, not days.

# %% [markdown]
# ## Summary
#
# * `bcz_lib.make_env(task, distractors=..., robot=..., seed=..., image_size=...)` builds
#   the world of any of the 128 tasks; the policy sees only the head-camera image.
# * Actions are end-effector deltas plus a gripper closure at 10 Hz; a damped
#   least-squares IK controller executes them; NaNs are rejected, large values clipped.
# * Every task has a success detector: a stateful predicate on the world state, with
#   documented thresholds.
# * 12 robot variants and random poses and distractors give the visual diversity the
#   paper got from 12 robots and many scenes.
# * meshcat shows the scene in 3-D, as a static page or live.

# %% [markdown]
# ## Exercises
#
# **Exercise 1.1 — the knock-over detector.** Write `my_knocked_over(start, now)`: both
# are `ObjectState`s of the same object (at the episode's start, and now). Return True
# when the object is knocked over: its tilt (`.tilt`, radians, the angle between its
# body z axis and world up) is above 60° *and* has grown by more than 45° since the
# start (so a bottle that started lying down is not "knocked over" by doing nothing).

# %%
def my_knocked_over(start, now):
    # Your code here.
    raise NotImplementedError


exercises.check_knocked_over(my_knocked_over)

# %% [markdown]
# **Exercise 1.2 — reach a target with the IK controller.** Write `my_reach(env,
# target)` that steps `env` until the grip point (`env.data.site_xpos[env.scene.grip_site]`)
# is within 5 mm of `target` (a world-frame position in metres), in at most 40 control
# steps. An action is `[dx, dy, dz, dax, day, daz, gripper]`; each step may move at most
# 5 cm. Keep the gripper open (0) and the orientation unchanged (zeros).

# %%
def my_reach(env, target):
    # Your code here: call env.step(action) until close enough.
    raise NotImplementedError


exercises.check_reach(my_reach)

# %% [markdown]
# **Exercise 1.3 (open).** Change `distractors="4-5"` to `1` in the first cell and
# compare the head-camera images. Which objects could a policy confuse with the
# bottle? Which robot variant above would you expect to be hardest for a policy trained
# mostly on robot 0, and why?

# %%
viewer.close()
pick_env.close()
env.close()
camera.close()
assert viewer.closed
