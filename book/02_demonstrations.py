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
# # Chapter 2 — Teleoperated demonstrations and the episode catalog
#
# *Paper: §4 (data collection), Appendix A (the VR teleoperation interface),
# Appendix B (collection protocol), Appendix G (SQL-searchable episodes and
# re-annotation).*
#
# **After this chapter you can**
#
# 1. drive the robot through the paper's teleoperation controls (A, B, X, Y, clutch, trigger);
# 2. record demonstrations by scripted operators with different styles, and one by hand;
# 3. collect a dataset in parallel, resumably, with tasks sampled at random;
# 4. query the episode catalog with SQL and re-annotate a mislabelled episode, in code and in the browser;
# 5. replay any episode in meshcat and as a camera filmstrip.

# %% [markdown]
# ## Why the data matters
#
# BC-Z is imitation learning: the policy can only be as good, and as general, as its
# demonstrations. The paper's recipe for data (§4) is about *scale and diversity*: 25,877
# episodes, 100 tasks, 7 operators, 12 robots, tasks sampled at random for each episode
# (operators who picked their own tasks produced biased data), and a catalog in which
# every episode can be found with an SQL query and relabelled when an operator pressed
# the wrong button (App. G). This chapter builds exactly that pipeline, with scripted
# operators standing in for people — and you as the eighth operator.

# %%
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering; set before mujoco starts

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import bcz_lib
from bcz_lib import catalog as catalogs
from bcz_lib import collect, episodes, modes, operators, teleop
from bcz_lib.exercises import ch2 as exercises
from bcz_lib.experts import expert_for

SIZES = modes.sizes()
WORK = Path(tempfile.mkdtemp(prefix="bcz_ch02_"))  # this chapter's dataset; nothing is written into book/
print("mode:", modes.mode(), "| dataset folder:", WORK)

# %% [markdown]
# ## The teleoperation interface (App. A)
#
# The paper's operators wore a VR headset and held two controllers. The right one moved
# the end effector while its *clutch* was held; its trigger closed the gripper
# continuously. Four buttons ran the session:
#
# | button | meaning |
# |---|---|
# | A | start recording; if recording, stop and mark the episode a **success** |
# | B | stop recording, mark **failure**, and reset the robot |
# | X | stop recording and mark **failure** |
# | Y | engage / disengage the **autonomous policy** (used in chapter 5) |
#
# `bcz_lib.teleop.TeleopSession` keeps these semantics as a plain Python object, so a
# scripted operator, you (through widgets) and the HG-DAgger loop of chapter 5 all drive
# the robot the same way, and their episodes land in the same catalog.

# %%
cat = catalogs.Catalog(WORK / "catalog.sqlite")
env = bcz_lib.make_env("place the pepper in the ceramic bowl", distractors="4-5", seed=11, image_size=SIZES.image_size)
session = teleop.TeleopSession(env, cat, operator="ada", kind="expert")

recorded = teleop.record_scripted(session, expert_for(env.task, "ada", seed=11), seed=11)
print(f"ada's demo: {recorded.length} steps, labelled success={recorded.success}, catalog id {recorded.episode_id}")

# %% [markdown]
# `record_scripted` is nothing more than the buttons in order: **B** (reset), **A**
# (start), hold the clutch and follow the expert's commands, then **A** if the task got
# done or **X** if not. Operators make mistakes: the paper found episodes labelled
# success that were not, and failures that were fine. Here is one such slip, an operator
# who pressed the wrong button:

# %%
slip = teleop.record_scripted(session, expert_for(env.task, "ben", seed=12), seed=12, mislabel=True)
print(f"ben's demo: labelled success={slip.success}; the success detector said {session.last.episode.metadata['detector_success']}")

# %% [markdown]
# ## Seven operators
#
# Each scripted operator has a style (`bcz_lib.operators`): speed, how high it approaches,
# path noise, hesitations and grasp precision. Styles change the demonstrations without
# changing what counts as success — which is what makes a dataset diverse.

# %%
for op in operators.OPERATORS:
    print(f"{op.name:>6}: speed {op.speed:.1f}, approach {100 * op.approach_height:.0f} cm, "
          f"noise {1000 * op.path_noise:.0f} mm, pauses {op.pause_prob:.2f}, grasp offset {1000 * op.grasp_offset:.0f} mm")

fig, ax = plt.subplots(figsize=(6, 4))
for name, seed in (("ada", 21), ("gus", 21), ("dev", 21)):
    session.operator = name
    rec = teleop.record_scripted(session, expert_for(env.task, name, seed=seed), seed=seed)
    path = rec.episode.ee_pos
    ax.plot(np.arange(len(path)) / 10, path[:, 2], label=f"{name}: {rec.length} steps, success {rec.success}")
ax.set_xlabel("time (s)")
ax.set_ylabel("end-effector height (m)")
ax.set_title("the same task and scene, three operators")
ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# ## Your turn: a demonstration by hand
#
# Below are the interface's controls as widgets: the buttons, a clutch toggle, sliders
# for the end-effector motion and the gripper trigger, and a *step* button that runs one
# 10 Hz control step. In JupyterLab: press **A**, switch the clutch on, move towards the
# pepper with the sliders and *step*, close the trigger, lift, carry it over the bowl,
# open, and press **A** (success) or **X** (failure). Your episode lands in the catalog
# with operator "you".
#
# When the notebook runs headless there is nobody to click, so the cell after the widgets
# plays the same button presses from code: it drives the robot to a point above the pepper
# and back, and marks the demo a failure — a real (if unambitious) human-style recording.

# %%
you = teleop.TeleopSession(env, cat, operator="you", kind="human")
you.reset(seed=31)
teleop.teleop_widgets(you)

# %%
you.reset(seed=31)
you.press_a()                      # start recording
you.hold_clutch()                  # take the controls
pepper = env.world_state().objects["pepper"].pos
for _ in range(8):                 # move towards a point above the pepper
    grip = env.data.site_xpos[env.scene.grip_site]
    you.step(np.r_[np.clip(pepper + [0, 0, 0.12] - grip, -0.05, 0.05), 0, 0, 0])
you.release_clutch()
mine = you.press_x()               # stop, mark failure
print(f"your demo: {mine.length} steps, success={mine.success}, catalog id {mine.episode_id}")

# %% [markdown]
# ## Collecting a dataset
#
# `bcz collect` (here `collect.collect`) runs many episodes in worker processes. Each
# episode's task is drawn at random (App. B: uniformly, not by operator choice), with its
# operator, robot and scene seed, all from one seeded generator, so a dataset is a function
# of its arguments. Workers write episode files atomically; only the parent writes the
# catalog, in transactions. Killed at any moment and restarted with the same arguments,
# it finishes the job and keeps everything already done (a test kills it with SIGKILL to
# prove it).

# %%
TASKS = [
    "place the pepper in the ceramic bowl",
    "knock the bottle over",
    "push the ceramic bowl across the table",
    "pick up the ceramic cup",
]
result = collect.collect(TASKS, SIZES.episodes_per_task, WORK / "demos", workers=2, distractors="4-5",
                         image_size=SIZES.image_size, seed=0, mislabel_rate=0.1, progress=False)
print(f"{result.collected} episodes, {result.steps} control steps, {result.episodes_per_s:.2f} episodes/s "
      f"with {result.workers} workers")
demos = catalogs.Catalog(WORK / "demos" / "catalog.sqlite")

# %% [markdown]
# ## The catalog, queried with SQL (App. G)
#
# Every episode is one row: task, family, kind (expert / hgdagger / human), operator,
# robot, seed, success, length, interventions, split, file. Queries go through a
# read-only connection, so a query can never damage the data. Success per task:

# %%
print(demos.query("SELECT task, COUNT(*) AS n, AVG(success) AS success, AVG(length) AS mean_length "
                  "FROM episodes GROUP BY task ORDER BY mean_length"))
print(demos.query("SELECT robot, COUNT(*) AS n, AVG(success) AS success FROM episodes GROUP BY robot"))

try:
    demos.query("UPDATE episodes SET success = 1")
except catalogs.ReadOnlyQueryError as error:
    print("refused:", error)

# %% [markdown]
# ## Finding and fixing a mislabelled episode
#
# Our catalog from the first section has ben's slip in it. Each episode file also stores
# what the simulator's success detector said, so mislabels can be found — something the
# paper's annotators had to do by watching videos. `relabel` fixes the label in place,
# logs the old value, and can be undone.

# %%
print(cat.query("SELECT id, operator, success, length FROM episodes ORDER BY id"))
wrong = catalogs.mislabelled_episodes(cat)
print("mislabelled:", wrong)
assert slip.episode_id in wrong
for episode_id in wrong:
    cat.relabel(episode_id, success=not cat.get(episode_id)["success"])
assert catalogs.mislabelled_episodes(cat) == []
print("after re-annotation:", cat.query("SELECT id, operator, success FROM episodes WHERE id = ?", [slip.episode_id]))
print(cat.check())

# %% [markdown]
# ## The episode browser (App. G)
#
# The paper's annotators did this in "a data browsing and reannotation web interface":
# episodes searchable with SQL, metadata edited in place. `bcz browse` is that interface
# for our catalog:
#
# ```bash
# bcz browse --catalog data/demos      # then open http://127.0.0.1:8765/ (Ctrl-C stops it)
# ```
#
# The search page runs one read-only SQL statement (at most 500 rows and 2 s; writes,
# `ATTACH` and multi-statement strings are refused and change nothing), with saved examples:
# the failed episodes of a task, one operator's episodes, the longest demonstrations, the
# most interventions. Every episode id links to its page: a head-camera filmstrip and the
# episode played at 10 frames/s, the commanded actions and the gripper plotted, a meshcat
# replay, and buttons that flip the label, add a note or a flag ("hardware fault",
# "occluded target", ...) and undo. The buttons call the same `Catalog.relabel`,
# `add_note`, `set_flag` and `undo_last_edit` as the cells above, so every change is
# logged in `edits` with its old value and is visible to `bcz db query` at once. It
# listens on this machine only unless you ask for another `--host`.
#
# Here it runs for a moment in the background, on a free port, over the dataset we just
# collected: the cell fetches two pages the way your browser would and stops the server
# when the `with` block ends.

# %%
import urllib.request

from bcz_lib.browse import BrowserServer

first = int(demos.query("SELECT MIN(id) FROM episodes")[0][0])
with BrowserServer(WORK / "demos" / "catalog.sqlite", port=0) as server:  # stopped at the end of the block
    search = urllib.request.urlopen(server.url + "?example=longest").read().decode()
    page = urllib.request.urlopen(f"{server.url}episode/{first}").read().decode()
linked = search.count('class="episode-link"')
print(f"{server.url}: the longest demos link {linked} episodes; "
      f"episode {first}'s page has the re-annotation buttons: {'flip-success' in page}")
assert "flip-success" in page and "episode-link" in search

# %% [markdown]
# What the episode page looks like after fixing a mislabelled demo (flag "wrong label",
# then *Mark as success*). The screenshot was taken in headless Chromium by
# `bcz browse --screenshots docs/browser` (the tests take the same ones in a temporary folder).

# %%
from IPython.display import Image as ScreenImage, display

screenshot = Path(bcz_lib.__file__).resolve().parents[1] / "docs" / "browser" / "reannotate.png"
if screenshot.exists():
    display(ScreenImage(filename=str(screenshot), width=800))
else:
    print(f"no screenshot at {screenshot}: `bcz browse --screenshots docs/browser` makes one")

# %% [markdown]
# ## Replaying an episode
#
# An episode file holds the head-camera images, end-effector poses, joints, gripper,
# commanded actions and per-step intervention flags. Here is ada's demonstration as a
# filmstrip, and in meshcat, re-posed from its recorded joint and object states.

# %%
episode = cat.load(recorded.episode_id)
frames = np.linspace(0, episode.length, 6).astype(int)
fig, axes = plt.subplots(1, len(frames), figsize=(12, 2.4))
for ax, k in zip(axes, frames):
    ax.imshow(episode.images[k])
    ax.set_title(f"t = {k / 10:.1f} s")
    ax.axis("off")
plt.suptitle(episode.metadata["task"])
plt.show()

# %%
from bcz_lib.viewer import MeshcatScene

replay_env = bcz_lib.make_env(episode.metadata["task"], distractors="4-5", robot=episode.metadata["robot"],
                              seed=episode.metadata["seed"], image_size=SIZES.image_size)
replay_env.reset(seed=episode.metadata["seed"])
qpos = []
for action in episode.actions:  # the same seed rebuilds the scene; the recorded actions replay the demo
    qpos.append(replay_env.data.qpos.copy())
    replay_env.step(action)
qpos.append(replay_env.data.qpos.copy())
viewer = MeshcatScene(replay_env.model, replay_env.data)
viewer.set_camera([1.6, -0.9, 0.9])
viewer.record(qpos, fps=10)
viewer.display_inline(height=400)

# %% [markdown]
# ## Paper vs ours
#
# | | paper (§4, App. A, B, G) | this book |
# |---|---|---|
# | operators | 7 people with VR controllers | 7 scripted styles through the same button semantics, and you |
# | episodes | 25,877 (expert + HG-DAgger) | as many as `bcz collect` runs; this chapter a few dozen |
# | task choice | uniformly random per episode | the same (`collect.schedule`) |
# | storage | episodes + SQL-searchable metadata, web browser | one `.npz` per episode + SQLite catalog, `bcz db`, `bcz browse` |
# | re-annotation | humans relabel in the web interface | `relabel` with an undo log; mislabels found by the success detector |
#
# Our operators are tireless and consistent where people are not; the styles and the
# `mislabel_rate` are there to put some of the human variation back.

# %% [markdown]
# ## Summary
#
# * A teleop session implements the paper's controls: A / B / X / Y, clutch, trigger.
# * Scripted operators with seven styles record demonstrations through it; so can you.
# * `bcz collect` samples tasks at random, runs workers, writes atomically and resumes.
# * The SQLite catalog answers SQL queries read-only; `relabel` fixes labels, with undo.
# * `bcz browse` puts search, replay and re-annotation in a web page (App. G's interface).
# * Any episode replays as a filmstrip and in meshcat.

# %% [markdown]
# ## Exercises
#
# **Exercise 2.1 — an SQL query.** Write a query over `demos` that returns, for the
# *expert* episodes, one row per operator with three columns: the operator, the number of
# episodes, and the success rate (a fraction), best success rate first (ties by name).

# %%
my_sql = """
-- your query here
"""
exercises.check_success_by_operator(demos, my_sql)

# %% [markdown]
# **Exercise 2.2 — find the mislabelled episodes.** `collect` above pressed the wrong
# button on about one episode in ten (`mislabel_rate=0.1`). Write
# `my_find_mislabelled(catalog)` returning the ids of the episodes whose catalog label
# disagrees with the simulator's success detector. The detector's verdict is in each
# episode file's metadata: `episodes.read_metadata(catalog.abspath(path))["detector_success"]`.

# %%
def my_find_mislabelled(catalog):
    # Your code here: return a list of episode ids.
    raise NotImplementedError


exercises.check_mislabelled(demos, my_find_mislabelled)

# %%
viewer.close()
for e in (env, replay_env):
    e.close()
assert viewer.closed
