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
# # Chapter 3 — Adaptive state differences and the training dataset
#
# *Paper: §5.2 ("State Differences as Actions"), Appendix C (featurization details),
# §5.3 (the 10-step open-loop trajectory), §6 and `table:ablation-results` (the N = 1
# ablation).*
#
# **After this chapter you can**
#
# 1. explain why labels taken one 10 Hz step apart are tiny and noisy;
# 2. state and compute App. C's adaptive horizon $N_t$, and see where it grows and shrinks;
# 3. turn a recorded episode into action targets: delta XYZ, delta axis-angle, gripper, and
#    the 10-step open-loop trajectory with its mask;
# 4. draw that trajectory in the head-camera image and in meshcat;
# 5. build the training set from the catalog, split it by episode, draw a batch, and know
#    why it refuses held-out tasks.

# %% [markdown]
# ## Why not clone the commands?
#
# The obvious way to do behaviour cloning is to pair each camera image with the command
# the operator sent at that moment and regress one onto the other. BC-Z tried that and it
# went badly (§5.2): at 10 Hz one command moves the arm only a little, a good part of that
# little is noise, and a policy trained on such labels "learned very small actions, as
# well as dithering behavior" — it "fits the noise and moves too slowly" (§6). The fix has two parts. First, the label is not
# the command but a **state difference**: where the end effector actually went. Second,
# the difference is taken not to the next state but to a state **N steps ahead**, with N
# chosen per state by a small rule (App. C), so that every label describes a motion big
# enough to learn. Without it the paper's multi-task policy fell from 45% to 3% success on
# "place the bottle in the ceramic bowl" (`table:ablation-results`).
#
# This chapter collects a few demonstrations of its own, labels them both ways, looks at
# the difference, and then builds the in-memory dataset that chapter 4 trains on.

# %%
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering; set before mujoco starts

import shutil
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import bcz_lib
from bcz_lib import catalog as catalogs
from bcz_lib import batches, collect, conditioning, dataset, labels, modes, operators, tasks
from bcz_lib.camera_projection import project_points
from bcz_lib.exercises import ch3 as exercises

SIZES = modes.sizes()
WORK = Path(tempfile.mkdtemp(prefix="bcz_ch03_"))  # this chapter's demonstrations; nothing is written into book/
print("mode:", modes.mode(), "| dataset folder:", WORK)

# %% [markdown]
# ## Demonstrations to label
#
# Four tasks of the 21-task family, among them the paper's ablation task, each
# demonstrated `episodes_per_task` times by the scripted operators of chapter 2 (their
# speed, noise and hesitations differ), with 4-5 distractors. This is the same
# `collect` as `bcz collect`: tasks, operators, robots and scenes are drawn from one seed.

# %%
TASKS = [
    "place the bottle in the ceramic bowl",
    "pick up the ceramic cup",
    "push the ceramic bowl across the table",
    "knock the bottle over",
]
result = collect.collect(TASKS, SIZES.episodes_per_task, WORK / "demos", workers=2, distractors="4-5",
                         image_size=SIZES.image_size, seed=3, progress=False)
demos = catalogs.Catalog(WORK / "demos" / "catalog.sqlite")
print(f"{result.collected} episodes, {result.steps} control steps in {result.elapsed_s:.1f} s")
print(demos.query("SELECT id, task, operator, robot, success, length FROM episodes ORDER BY id"))

# %% [markdown]
# ## Labels from states: the adaptive rule (App. C)
#
# An episode records, for every state $t = 0, \dots, T$, the grip point's position
# $p_t$ and orientation $R_t$ (world frame), the measured gripper closure $g_t \in [0, 1]$
# and the seven arm joint angles $q_t$. The label of state $t$ is the motion to the state
# $N_t$ steps later:
#
# $$
# a_t \;=\; \big(\; p_{t+N_t} - p_t,\;\; \operatorname{axis\text{-}angle}\!\big(R_{t+N_t} R_t^{\top}\big),\;\; g_{t+N_t} \;\big),
# $$
#
# world-frame delta XYZ in metres, world-frame rotation vector in radians, and the
# *absolute* gripper target. The horizon is App. C's rule — start at $N = 1$ and increase
# it until the gripper or the arm has moved enough:
#
# $$
# N_t \;=\; \min\Big\{\, N \ge 1 \;:\; \lvert g_{t+N} - g_t \rvert > 0.01 \;\;\text{or}\;\; \lVert q_{t+N} - q_t \rVert_2 > 0.05 \,\Big\},
# $$
#
# and when no later state of the episode qualifies, nothing moves any more and the label is
# discarded ($N_t = 0$ in `bcz_lib.labels`). The ablation replaces $N_t$ by the constant 1.
# `labels.labels_for_episode` computes either for a recorded episode.

# %%
episode_ids = [row["id"] for row in demos.query("SELECT id FROM episodes ORDER BY id").dicts()]
recorded = {i: demos.load(i) for i in episode_ids}
adaptive = {i: labels.labels_for_episode(ep, "adaptive") for i, ep in recorded.items()}
one_step = {i: labels.labels_for_episode(ep, "fixed", n=1) for i, ep in recorded.items()}

first = episode_ids[0]
print("horizons of episode", first, ":", adaptive[first].horizons)
print("its first label [dx, dy, dz, dax, day, daz, gripper]:", adaptive[first].action[0].round(4))

# %% [markdown]
# What must hold, on our data: every kept state has $N \ge 1$ and its target state exists;
# each kept label really did move the arm by more than 0.05 rad or the gripper by more than
# 0.01, and no shorter horizon would have.

# %%
for i, ep in recorded.items():
    h, keep = adaptive[i].horizons, adaptive[i].keep
    t = np.flatnonzero(keep)
    assert np.all(h[t] >= 1) and np.all(t + h[t] <= ep.length)
    q, g = ep.joints.astype(np.float64), ep.gripper[:, 0].astype(np.float64)
    moved = (np.linalg.norm(q[t + h[t]] - q[t], axis=1) > labels.JOINT_THRESHOLD) | \
            (np.abs(g[t + h[t]] - g[t]) > labels.GRIPPER_THRESHOLD)
    assert moved.all()
    shorter = t[h[t] > 1]  # one step less was not enough
    assert np.all(np.linalg.norm(q[shorter + h[shorter] - 1] - q[shorter], axis=1) <= labels.JOINT_THRESHOLD)
print("adaptive horizons hold on", len(recorded), "episodes")

# %% [markdown]
# ## Tiny labels at N = 1
#
# Here are the labels of every state of every episode, N = 1 against adaptive. Left: the
# size of the delta XYZ (log scale); right: how far the arm joints moved over the label,
# the quantity App. C's rule thresholds.

# %%
def joint_motion(ep, targets):
    """||q[t+N] - q[t]|| of every kept label."""
    t = np.flatnonzero(targets.keep)
    return np.linalg.norm(ep.joints[t + targets.horizons[t]] - ep.joints[t], axis=1)


stats = {}
for name, labelled in (("N = 1", one_step), ("adaptive", adaptive)):
    xyz = np.concatenate([np.linalg.norm(lab.xyz[lab.keep], axis=1) for lab in labelled.values()])
    dq = np.concatenate([joint_motion(recorded[i], lab) for i, lab in labelled.items()])
    stats[name] = (xyz, dq)

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.6))
bins = np.logspace(-4, -0.7, 40)
for (name, (xyz, dq)), colour in zip(stats.items(), ("tab:red", "tab:blue")):
    ax1.hist(np.maximum(xyz, 1e-4), bins=bins, alpha=0.55, color=colour, label=f"{name} ({len(xyz)} labels)")
    ax2.hist(dq, bins=np.linspace(0, 0.35, 36), alpha=0.55, color=colour, label=name)
ax1.set_xscale("log")
ax1.set_xlabel("|delta XYZ| of the label (m)")
ax1.set_ylabel("labels")
ax1.legend(fontsize=8)
ax2.axvline(labels.JOINT_THRESHOLD, color="k", ls="--", lw=1)
ax2.text(labels.JOINT_THRESHOLD + 0.005, ax2.get_ylim()[1] * 0.9, "0.05 rad", fontsize=8)
ax2.set_xlabel("||q[t+N] - q[t]|| over the label (rad)")
ax2.legend(fontsize=8)
fig.suptitle(f"labels of {len(recorded)} demonstrations, N = 1 vs adaptive")
plt.tight_layout()
plt.show()

for name, (xyz, dq) in stats.items():
    print(f"{name:>8}: {len(xyz)} labels, median |dXYZ| {1000 * np.median(xyz):.1f} mm, "
          f"{100 * np.mean(xyz < 0.005):.0f}% under 5 mm, "
          f"{100 * np.mean(dq <= labels.JOINT_THRESHOLD):.0f}% with joint motion <= 0.05 rad")
kept_horizons = np.concatenate([lab.horizons[lab.keep] for lab in adaptive.values()])
print(f"adaptive horizons: {100 * np.mean(kept_horizons == 1):.0f}% are N = 1, the longest is N = {kept_horizons.max()}; "
      f"the operators' path noise is up to {1000 * max(op.path_noise for op in operators.OPERATORS):.0f} mm per step")

# %% [markdown]
# Read the right panel first. At N = 1 a share of the labels sit left of the dashed line:
# steps in which the arm barely moved — the operator slowing down before a grasp, hovering
# over the bowl, hesitating. Those are the tiny labels (the tail on the left of the first
# panel), and at a few millimetres the operators' path noise (printed above) is a large
# part of them. The adaptive
# rule stretches exactly those states' horizons until the motion passes 0.05 rad, so the
# adaptive labels pile up to the right of the line. What remains below it are the labels
# cut short by the gripper: while the gripper closes or opens, the arm hardly moves and the
# label is mostly its gripper target. The numbers under the figure are computed from this
# run's demonstrations; with more episodes (default mode) the histograms fill in.
#
# Our scripted operators move at a steady pace in free space, at or above 0.05 rad per
# step, so most adaptive horizons are N = 1 too (the share is printed above) and the two
# histograms agree on their right side. People teleoperating at 10 Hz are slower and less
# even, so on the paper's data the rule changed more labels; what it changes for a policy
# trained in our simulation is the ablation's question, answered at the end of this chapter
# ("The label ablation, trained").

# %% [markdown]
# ## Where N grows and where it shrinks
#
# One pick-and-place demonstration, state by state: the horizon $N_t$, the gripper
# closure, and the arm's motion per step with the 0.05 rad threshold. We take the
# demonstration whose horizons stretch the most.

# %%
pick_place = [i for i in episode_ids if recorded[i].metadata["task"] == TASKS[0]]
shown = max(pick_place, key=lambda i: (int(adaptive[i].horizons.max()), -i))
ep, lab = recorded[shown], adaptive[shown]
time_s = np.arange(ep.length + 1) / 10
step_motion = np.r_[np.linalg.norm(np.diff(ep.joints, axis=0), axis=1), np.nan]

fig, axes = plt.subplots(3, 1, figsize=(10, 6), sharex=True)
axes[0].step(time_s, lab.horizons, where="post", color="tab:blue")
axes[0].set_ylabel("N (steps)")
axes[1].plot(time_s, ep.gripper[:, 0], color="tab:green")
axes[1].set_ylabel("gripper closure")
axes[2].plot(time_s, step_motion, color="tab:gray")
axes[2].axhline(labels.JOINT_THRESHOLD, color="k", ls="--", lw=1)
axes[2].set_ylabel("||q[t+1] - q[t]|| (rad)")
axes[2].set_xlabel("time (s)")
grip_changes = np.flatnonzero(np.abs(np.diff(ep.gripper[:, 0])) > labels.GRIPPER_THRESHOLD)
for ax in axes:
    for k in grip_changes:
        ax.axvspan(time_s[k], time_s[k + 1], color="tab:green", alpha=0.12, lw=0)
axes[0].set_title(f"episode {shown}: '{ep.metadata['task']}' by {ep.metadata['operator']} "
                  f"(green bands: the gripper is moving)")
plt.tight_layout()
plt.show()

# %% [markdown]
# Where the arm moves briskly (the lower panel above the dashed line) $N = 1$: one step is
# already a big enough motion. Where it slows — settling over the bottle, waiting for the
# fingers to close before lifting, hovering above the bowl before letting go, a
# hesitation — $N$ climbs and counts down to the moment the arm picks up speed again or
# the gripper starts to move. Inside the green
# bands it is back to 1: as soon as the gripper changes by more than 0.01 the horizon
# stops there. That is App. C's point: a long horizon cuts corners, and the corner that
# matters most is the grasp; there the labels stay short and precise. (In the paper's
# human data the arm was slow in free space too, so N grew there; ours move fast in free
# space and N grows only where they slow down.)

# %%
next_grip = np.abs(np.diff(ep.gripper[:, 0])) > labels.GRIPPER_THRESHOLD
assert np.all(lab.horizons[:-1][next_grip] == 1), "a gripper change in the next step must give N = 1"
print(f"N ranges over {sorted(set(lab.horizons.tolist()))}; {int(lab.keep.sum())} of {ep.length + 1} states kept")

# %% [markdown]
# ## Labels that retrace the demo: measured or commanded poses?
#
# A label is what a perfect policy would send in that state. So here is a test any
# labelling must pass: rebuild a demonstration's scene from its seed, send the labels
# one after the other through the same controller, and see whether the arm retraces the
# demonstration. `replay.label_actions` turns an episode's labels into that action
# sequence and `replay.replay_episode` runs it.
#
# There is a catch in *which* pose to difference. The controller of chapter 1 keeps a
# target pose and adds each action to it; the position servos then chase that target and
# trail it by up to 2 cm at full speed (about one control step). So the **measured** pose
# of state $t+N$ is not where the operator had sent the arm by then, and a difference of
# measured poses, executed, moves the arm *less* than the operator did, and late. The
# fix is to difference the **commanded** poses — the targets the controller held, which
# `labels.commanded_poses` recovers exactly from the recorded actions (a stiff real arm
# reaches its target within the 0.1 s step, so on the robot the two are the same).
# `labels_for_episode` does that by default (`pose_target="command"`); the horizons
# $N_t$ still come from the measured joints and gripper, as App. C says. The gripper
# label is, likewise, the commanded closure (chapter 4 tells that story).

# %%
from bcz_lib import artifacts, replay

LABELLINGS = {name: replay.LABELLINGS[name] for name in
              ("recorded commands", "measured poses, adaptive N", "commanded poses, adaptive N",
               "commanded poses, N = 1")}
ours = replay.retrace_table([recorded[i] for i in episode_ids], LABELLINGS)
shipped = artifacts.load_result("ch3_label_retrace")
print(f"{'labels replayed':<30}{'this run':>14}{'shipped (' + str(len(shipped['episode_ids'])) + ' demos)':>24}"
      f"{'final error':>14}")
for name in LABELLINGS:
    here, ship = ours[name], shipped["results"][name]
    print(f"{name:<30}{100 * here['success']:>9.0f}% / {here['episodes']:<3}"
          f"{100 * ship['success']:>14.0f}% ± {100 * ship['std']:.0f}{100 * ship['final_error_m']:>11.1f} cm")

# %% [markdown]
# The shipped column comes from `bcz bench labels --out data/results/ch3_label_retrace.json`
# on 42 demonstrations spread over the 21-task family (the file holds their ids and the
# commit). Three things to read in it:
#
# * **Commanded poses at N = 1 retrace every demonstration exactly**: they *are* the
#   commands, recovered from the states (up to float32 rounding).
# * **Measured poses** fail about half the demonstrations, and where they fail the arm
#   ends centimetres away: the lag, integrated.
# * **Commanded poses with the adaptive N** do no better *open loop*. Where the operator
#   hesitates (the scripted operators of chapter 2 stop for a few steps, as people do),
#   nothing moves, so $N$ stretches over the pause to the first step after it, and every
#   paused state's label is that step. Replayed blindly, the arm skips the hesitation and
#   runs ahead. That is App. C's intent — no tiny labels, a policy that does not dither —
#   and a policy acting *closed loop* sees that it is ahead and continues from there; but
#   it is a real bias, the one App. C warns of ("introduces bias in the robot trajectory
#   depending on N"). Which labelling trains the better policy is measured at the end of this
#   chapter ("The label ablation, trained").

# %% [markdown]
# ## Labels closed loop: an oracle that labels any state
#
# The replay above executes state $t$'s label at time $t$, *wherever the arm happens to
# be by then*: once one label overshoots, every later label is applied to a state it was
# not computed for, and the errors add up. So "about half the demonstrations retraced"
# measures open-loop drift, not the labels. A policy acts closed loop: it sees the state
# it is in. The fair test of a labelling is therefore closed loop too: at every step,
# compute the label *of the current state* and execute only that.
#
# That needs a labeller for any state, and `bcz_lib.oracle.Oracle` is one. It copies the
# simulator into a shadow copy, resumes the scripted expert there from the world state
# alone (`PickPlaceExpert.resume` infers "placed", "held", "at the grasp point", ... from
# what the scene shows, so it forgets the recording's hidden phase and timers), rolls it
# forward until App. C's rule says the arm has moved, and returns the commanded-pose
# difference: exactly the label `labels_for_episode` computes on a recording. The same
# state always gets the same label, which is what a learner needs, and chapter 4's
# corrective data (DART and DAgger) is built on it.

# %%
from bcz_lib import oracle
from bcz_lib.sim.env import make_env

env = make_env("place the bottle in the ceramic bowl", distractors=1, seed=11, render_images=False)
env.reset(seed=11)
supervisor = oracle.Oracle(env)
steps = 0
for steps in range(1, env.max_steps + 1):
    label = supervisor.label(env)  # App. C's label of the state the arm is in now
    *_, info = env.step(label)
    if info["success"]:
        break
print(f"one oracle label per step: success {info['success']} after {steps} steps")
assert info["success"]
env.close()

shipped_oracle = artifacts.load_result("ch3_oracle")
for task, cell in shipped_oracle["tasks"].items():
    print(f"shipped: {task!r}: {cell['successes']}/{shipped_oracle['episodes']} "
          f"[{100 * cell['wilson_low']:.0f}%, {100 * cell['wilson_high']:.0f}%] closed loop")
print("regenerate:", artifacts.regenerate_command("results/ch3_oracle.json"))

# %% [markdown]
# Resuming is written per skill. For the pick family it reads "placed", "held", "at the
# grasp point" off the scene; the contact experts of chapter 2 keep the plan they made at the
# reset (which way to push, where the strokes go) and read their phase off the scene in the
# same way (`ContactExpert.resume`). The same closed-loop check on the family's nine
# contact tasks:

# %%
contact_oracle = artifacts.load_result("ch3_oracle_contact")
for task, cell in contact_oracle["tasks"].items():
    print(f"shipped: {task!r}: {cell['successes']}/{contact_oracle['episodes']} "
          f"[{100 * cell['wilson_low']:.0f}%, {100 * cell['wilson_high']:.0f}%] closed loop")
print("regenerate:", artifacts.regenerate_command("results/ch3_oracle_contact.json"))
weak = sorted(t for t, c in contact_oracle["tasks"].items() if c["success"] < 0.9)
assert weak == ["push the ceramic bowl across the table", "stand the bottle upright"]  # the prose below names them

# %% [markdown]
# Seven of the nine are solved every time. Two are not, and they show what a label executed
# one step at a time costs. Pushing the bowl from inside: a label spans the adaptive horizon,
# several of the expert's slow pushing steps, and executed in one step it pushes faster than
# the expert does, so the bowl rocks past the 3 cm the detector allows. Standing the bottle
# up: when the turning wrist reaches its joint limit, the recording expert turns the other way
# once and remembers it; an oracle that remembers nothing cannot, and some episodes run out of
# time turning.

# %% [markdown]
# ## The 10-step open-loop trajectory
#
# Besides the current action the policy predicts the next ten, chained by the same rule
# (§5.3): from $s_0 = t$, step $k$ is the action from $s_k$ to $s_{k+1} = s_k + N_{s_k}$.
# Each step is relative to its own state, and a mask marks the steps past the end of the
# episode. `ActionTargets.trajectory_index` holds the states $s_1, \dots, s_{10}$, so
# `ep.ee_pos[trajectory_index[t]]` are the waypoints. Let us draw them into the head camera,
# for the state whose ten adaptive steps reach furthest ahead, next to the ten steps of
# N = 1 from the same state.
#
# The camera image of an episode file is the policy's small input. For a readable figure
# we rebuild the scene (same task, robot and seed), replay the recorded actions up to
# state $t$ — the replay is exact — and render it larger. `bcz_lib.camera_projection`
# projects world points into that camera (MuJoCo's `cam_xpos`, `cam_xmat`, `cam_fovy`;
# image rows go down).

# %%
reach = np.where(lab.trajectory_mask, lab.trajectory_index, -1).max(axis=1) - np.arange(ep.length + 1)
t_show = int(np.argmax(np.where(lab.keep, reach, -1)))
waypoints = ep.ee_pos[lab.trajectory_index[t_show][lab.trajectory_mask[t_show]]]
short = one_step[shown]
waypoints_n1 = ep.ee_pos[short.trajectory_index[t_show][short.trajectory_mask[t_show]]]
print(f"state {t_show}: the adaptive steps reach state {t_show + reach[t_show]} "
      f"({reach[t_show] / 10:.1f} s ahead), N = 1 reaches {len(waypoints_n1) / 10:.1f} s ahead")

meta = ep.metadata
replay_env = bcz_lib.make_env(meta["task"], distractors=meta["distractors"], robot=meta["robot"], seed=meta["seed"],
                              image_size=meta["image_size"])
obs, _ = replay_env.reset(seed=meta["seed"])
qpos = [replay_env.data.qpos.copy()]
for k, action in enumerate(ep.actions):
    if k == t_show:
        big = replay_env.render_frame(480)  # the head camera at state t_show, larger
    obs, *_ = replay_env.step(action)
    qpos.append(replay_env.data.qpos.copy())
assert np.allclose(np.array(obs["ee_pos"]), ep.ee_pos[-1], atol=1e-4), "the replay must reproduce the episode"

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 5.4))
for ax, image, zoom in zip(axes, (ep.images[t_show], big), (False, True)):
    size = image.shape[0]
    ax.imshow(image)
    path = project_points(replay_env.model, replay_env.data, ep.ee_pos, size)
    ax.plot(path.u, path.v, ":", color="cyan", lw=1.2, label="the whole demonstration")
    drawn = []
    for points, colour, marker, name in ((waypoints, "yellow", 7, "10 adaptive steps"),
                                         (waypoints_n1, "tab:red", 4, "10 steps of N = 1")):
        p = project_points(replay_env.model, replay_env.data, np.vstack([ep.ee_pos[t_show], points]), size)
        ax.plot(p.u, p.v, "-o", color=colour, ms=marker * size / 480 + 2, lw=1.5, label=name)
        drawn.append(p.uv)
    start = drawn[0][0]
    ax.plot(*start, "*", color="white", mec="k", ms=12, label=f"the grip point at state {t_show}")
    if zoom:  # frame the trajectories
        box = np.vstack(drawn)
        centre, half = box.mean(axis=0), max(60.0, 0.5 * np.ptp(box, axis=0).max() + 30)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] + half, centre[1] - half)  # rows go down
    ax.axis("off")
axes[0].set_title(f"the policy's input ({ep.images.shape[1]} px)")
axes[1].set_title(f"state {t_show}, rendered at 480 px (zoomed)")
axes[1].legend(loc="lower left", fontsize=8, framealpha=0.9)
plt.suptitle(f"{meta['task']}: the next ten targets, projected into the head camera")
plt.tight_layout()
plt.show()

# %% [markdown]
# The head camera is fixed in the world, so one projection serves every state of the
# episode (it is the replay's camera, which the robot variant sets). The red N = 1
# trajectory covers one second; the yellow one reaches further in the same ten
# predictions, because where the arm is slow its steps are longer.
#
# The same trajectory in 3-D: meshcat shows the replayed demonstration with the ten
# adaptive waypoints of state $t$ as yellow spheres and the whole grip-point path as a
# line. Drag to orbit; the animation plays the episode.

# %%
import meshcat.geometry as mg
import meshcat.transformations as mt

from bcz_lib.viewer import MeshcatScene

viewer = MeshcatScene(replay_env.model, replay_env.data)
viewer.set_camera([1.6, -0.9, 0.9])
viewer.vis["path"].set_object(mg.Line(mg.PointsGeometry(ep.ee_pos.T.astype(np.float32)),
                                      mg.LineBasicMaterial(color=0xFFFFFF)))
for k, point in enumerate(waypoints):
    viewer.vis["waypoints"][f"w{k}"].set_object(mg.Sphere(0.008), mg.MeshLambertMaterial(color=0xFFD700))
    viewer.vis["waypoints"][f"w{k}"].set_transform(mt.translation_matrix(point))
viewer.record(qpos, fps=10)
viewer.display_inline(height=420)

# %% [markdown]
# In JupyterLab the live viewer is at `viewer.live_url()` too; the chapter's last cell
# shuts its server down.

# %% [markdown]
# ## The training dataset
#
# `dataset.TrainingSet.from_catalog` turns a catalog query (tasks, kind, success label,
# split) into what chapter 4 trains on: every kept state of the selected episodes with
# its image (uint8, in memory), task, sentence, 10-step targets and mask. The labels come
# from exactly the functions above; `labels="fixed", n=1` builds the ablation's dataset.

# %%
train_set = dataset.TrainingSet.from_catalog(demos, labels="adaptive")
ablation_set = dataset.TrainingSet.from_catalog(demos, labels="fixed", n=1)
print(f"adaptive: {len(train_set)} states of {train_set.num_episodes} episodes, images {train_set.image_shape}, "
      f"{train_set.nbytes / 1e6:.1f} MB in memory")
print(f"N = 1:    {len(ablation_set)} states (every state but the last of each episode); the adaptive rule "
      f"dropped {len(ablation_set) - len(train_set)} more where nothing moves any more")
for sentence, count in train_set.states_per_task().items():
    print(f"  {count:4d} states  {sentence}")
state = train_set.sample(0)
print("one sample:", {k: (v.shape if hasattr(v, "shape") else v) for k, v in state.items()})

# %% [markdown]
# The split into training and validation is **by episode** (seeded, per task), so a
# validation state never has its neighbour, one tenth of a second away, in training. A
# `Loader` draws batches — uniformly over states or task-balanced — with the augmentation
# of chapter 4 and the task embedding (here one-hot) looked up per state. (A task with a
# single episode keeps it for training, so in quick mode, one episode per task, the
# validation set is empty.)

# %%
train, val = train_set.split(val_fraction=0.2, seed=0)
assert not set(train.episode.tolist()) & set(val.episode.tolist())
print(f"train {len(train)} states / {train.num_episodes} episodes, validation {len(val)} states / "
      f"{val.num_episodes} episodes")

loader = batches.Loader(train, conditioning.embedding_table(train.sentences, "onehot"), batch_size=16, seed=0,
                        balanced=True, prefetch=0)
batch = loader.batch(0)
print({k: tuple(getattr(batch, k).shape) for k in ("images", "embedding", "targets", "mask", "task_id")})
assert bool(train_set.mask[:, 0].all()), "every state in the dataset has its current action"

# %% [markdown]
# And the rule that protects §6's zero-shot evaluation: the 28 held-out tasks are never
# trained on. Asking for one — or a query that would select one — is refused.

# %%
heldout_sentence = tasks.heldout_tasks()[0].sentence
try:
    dataset.TrainingSet.from_catalog(demos, tasks=[TASKS[0], heldout_sentence])
    refused = False
except dataset.HeldoutTaskError as error:
    refused = True
    print("refused:", error)
assert refused

# %% [markdown]
# ## Corrective labels: what no demonstration shows
#
# A labeller for any state changes what a dataset can hold. The scripted operators of
# chapter 2 never err, so every recorded state lies on the expert's own path, and a policy
# cloned from them (chapter 4) was taught nothing anywhere else. Its first step is off by
# about a centimetre; the next state is one no demonstration visited, its next step is
# off by more, and it drifts. Chapter 4 measures it: on the expert's states the cloned
# policy's step is 0.9 cm off the label, once it drives on its own 4.2 cm, as large as
# the label itself.
#
# A *corrective label* is the expert's label of a state the expert would not have
# visited: what to do after a mistake. Two classic ways to collect them both need the
# oracle (`bcz_lib.corrective`):
#
# * **DART** (Laskey et al. 2017): while demonstrating, add noise to the *executed*
#   action, so the arm wanders off the ideal path, and record every state with the
#   oracle's *clean* label, which points back.
# * **DAgger** (Ross et al. 2011): let the policy drive, label the states *it* visits,
#   add them to the data and retrain; repeat.
#
# Both write ordinary episode files that also keep the oracle's label of every state
# (`oracle_trajectory`, chapter 2's format), which training then uses instead of the
# commanded poses: `bcz collect --expert oracle` records DART demonstrations of any task
# into a catalog, and `bcz dagger --supervisor oracle` lets the oracle watch, take over and
# label (chapter 5).
#
# One episode of the bottle task from the same layout, demonstrated cleanly and with
# 1 cm of noise on every executed step, seen from above, with the DART episode's labels
# (where each label would move the hand from its state); on the right, how far each DART
# state is from the clean path, and how far the hand would be after its label:

# %%
from bcz_lib.corrective import oracle_episode

clean = oracle_episode("place the bottle in the ceramic bowl", seed=11)
dart = oracle_episode("place the bottle in the ceramic bowl", seed=11, noise=0.01, rng=np.random.default_rng(2))
path, wander, moves = (np.array(clean.grip_positions), np.array(dart.grip_positions), dart.labels[:, :3])


def off_path(points):
    """Each point's distance to the nearest state of the clean demonstration, metres."""
    return np.linalg.norm(path[None] - points[:, None], axis=2).min(axis=1)


before, after = off_path(wander), off_path(wander + moves)
away = before > 0.01
fig, (top, gap) = plt.subplots(1, 2, figsize=(13, 4))
top.plot(100 * path[:, 1], 100 * path[:, 0], "-o", ms=3, label="clean demonstration")
top.plot(100 * wander[:, 1], 100 * wander[:, 0], "-o", ms=3, label="DART: 1 cm of noise per executed step")
top.quiver(100 * wander[:, 1], 100 * wander[:, 0], 100 * moves[:, 1], 100 * moves[:, 0], angles="xy",
           scale_units="xy", scale=1, width=0.002, color="C1", alpha=0.5, label="the oracle's label there")
top.set_xlabel("y, cm")
top.set_ylabel("x, cm (stretched)")
top.legend(fontsize=8)
top.set_title("the hand's path, seen from above")
gap.plot(100 * before, "-o", ms=3, color="C1", label="the DART state")
gap.plot(100 * after, "-o", ms=3, color="C2", label="where its label would take the hand")
gap.set_xlabel("recorded state")
gap.set_ylabel("distance to the clean path, cm")
gap.legend(fontsize=8)
gap.set_title("off the path, and back")
plt.show()
print(f"DART states more than 1 cm off the clean path: {away.sum()} of {len(wander)} (at most "
      f"{100 * before.max():.1f} cm); the label would bring {np.mean(after[away] < before[away]):.0%} of them closer")
assert dart.success and np.mean(after[away] < before[away]) > 0.5

# %% [markdown]
# Most labels off the path point back to it (the others point ahead along the task, to
# a part of the path the noise has not reached yet). These are the states, and the labels,
# a cloned policy needs after its own small mistakes. What they buy is measured in
# chapter 4 with `bcz bench learn`, App. B's single-task check, first on a
# *perception-free* policy (an MLP on the hand's and objects' poses, so that only control
# is learned): its success over 50 fresh layouts against the number of demonstrations,
# for plain demonstrations (behaviour cloning), DART demonstrations, and DART plus six
# rounds of DAgger.

# %%
from bcz_lib.reproduce import CURVE_DEMOS, CURVE_METHODS, curve_result

curve = {method: [artifacts.load_result(curve_result("state", method, n))["state"] for n in CURVE_DEMOS]
         for method in CURVE_METHODS}
print(f"{'state policy, 50 layouts':<28}" + "".join(f"{n:>4} demos" for n in CURVE_DEMOS))
for method, cells in curve.items():
    print(f"{method:<28}" + "".join(f"{c['successes']:>6}/{c['episodes']}" for c in cells))
assert curve["bc"][0]["success"] < 0.2 and curve["dagger"][0]["success"] > 0.9  # what the prose below reads
print("regenerate:", artifacts.regenerate_command(f"results/{curve_result('state', 'dart', 10)}.json"))

# %% [markdown]
# With 10 demonstrations, corrective labels make the difference between a policy that
# almost never succeeds and one that almost always does; with 40, plain demonstrations
# come close on this easy input. The labels are the same in every row: only *which states*
# carry them differs. Chapter 4 repeats the curve with pixels.

# %% [markdown]
# ## The label ablation, trained (§6.3)
#
# The paper's sharpest ablation is about these labels: the same multi-task one-hot policy
# trained on N = 1 labels instead of adaptive ones succeeded 3% on "place the bottle in
# the ceramic bowl" against 45%: "the policy fits the noise and moves too slowly,
# resulting in state drift away from good trajectories" (Table `ablation-results`). Here is
# the mechanism in our data first. An N = 1 label is the difference to the very next
# state; wherever the arm is slow or pauses, that difference is below the thresholds of
# the adaptive rule, and the N = 1 policy is taught to barely move there. The share of such
# "still" labels in the demonstrations of this chapter (Exercise 3.4 asks you to write it):

# %%
still = [labels.still_fraction(ep.joints, ep.gripper) for ep in recorded.values()]
print(f"N = 1 labels that say 'barely move': {100 * np.mean(still):.0f}% on average "
      f"({100 * min(still):.0f}-{100 * max(still):.0f}% per demonstration); adaptive N lifts every one of them")

# %% [markdown]
# Does it matter for a trained policy? The same one-hot recipe as chapter 4's first shipped
# policy (21 tasks, 80 demonstrations each, 12,000 steps, seed 0) three times on the same
# labels, which differ only in N: adaptive (`bcz reproduce --stage train-21-onehot-adaptive`),
# N = 1 (`train-21-onehot-n1`) and N = 3 (`train-21-onehot-n3`). Each is evaluated with
# chapter 4's protocol on the family and with 20 episodes (1 distractor) on the paper's
# ablation task. Chapter 4's first shipped one-hot policy is listed too: the same recipe, but its
# labels are differences of *measured* poses, from before the commanded poses became the
# default (the retrace section above). Below them, the single-task arm of chapter 4's
# ablation (200 demonstrations of that task, 3,000 steps) with adaptive labels, N = 1 and N = 3.

# %%
from bcz_lib import evaluate, paper, policy
from bcz_lib.stats import format_rate

ONE_TASK = "place the bottle in the ceramic bowl"


def rate(name, task=ONE_TASK):
    cell = artifacts.load_result(name)["tasks"][task]
    return format_rate(cell["success"], cell["std"])


print(f"{'arm':<50} {'21-task mean':>13} {'bottle task':>12} {'paper, bottle':>14}")
for arm, family, bottle, row in (
        ("21 tasks, one-hot, adaptive N", "ch3_labels_21task_onehot_adaptive",
         "ch3_labels_single_multitask_onehot_adaptive", "multi-task, one-hot"),
        ("21 tasks, one-hot, N = 1", "ch3_labels_21task_onehot_n1", "ch3_labels_single_multitask_onehot_n1",
         "multi-task, one-hot, N = 1"),
        ("21 tasks, one-hot, N = 3", "ch3_labels_21task_onehot_n3", "ch3_labels_single_multitask_onehot_n3", None),
        ("  (chapter 4's policy: adaptive N, measured poses)", "ch4_21task_onehot", "ch4_single_multitask_onehot",
         None)):
    mean = 100 * artifacts.load_result(family)["mean_success"]
    theirs = format_rate(*paper.ABLATION_1TASK[row]) if row else ""
    print(f"{arm:<50} {mean:>12.0f}% {rate(bottle):>12} {theirs:>14}")
for arm, name in (("1 task, 200 demos, adaptive N", "ch4_single_random200"), ("1 task, 200 demos, N = 1", "ch3_labels_single_n1"),
                  ("1 task, 200 demos, N = 3", "ch3_labels_single_n3")):
    print(f"{arm:<50} {'':>13} {rate(name):>12}")

# %% [markdown]
# A rollout pair: the two 21-task one-hot policies on the same episode of the bottle task
# (same scene, same robot), and the gripper's speed along the way.

# %%
policy.set_threads(1)
pair = {}
for name, checkpoint in (("adaptive N", "checkpoints/policy_onehot.safetensors"),
                         ("N = 1", "checkpoints/policy_onehot_n1.safetensors")):
    run = evaluate.evaluate_policy(policy.load_policy(artifacts.data_path(checkpoint)), [ONE_TASK], episodes=1,
                                   distractors=1, seed=0, conditioning="onehot", n_envs=1, record=1,
                                   max_steps=40 if modes.is_quick() else None)
    pair[name] = run.recordings[0]
fig, axes = plt.subplots(3, 1, figsize=(12, 6.5))
for ax, (name, rec) in zip(axes, pair.items()):
    rec.plot_filmstrip(ax, title=name)
for name, rec in pair.items():
    speed = 100 * np.linalg.norm(np.diff(rec.grip_positions(), axis=0), axis=1)
    axes[2].plot(speed, label=f"{name} (mean {speed.mean():.2f} cm/step)")
axes[2].set_xlabel("control step (10 Hz)")
axes[2].set_ylabel("gripper speed, cm/step")
axes[2].legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# **An honest reading.** On the single task the ablation goes the paper's way: with the
# same 200 demonstrations, model and 3,000 steps, adaptive labels succeed 20%, N = 3 5%
# and N = 1 0% (the paper: 45% adaptive, 3% with N = 1). With 20 episodes per arm the gap
# between adaptive and N = 1 (4 of 20 against 0 of 20) is significant at the 5% level
# (two-proportion test, p = 0.035, `stats.two_proportion_p_value`); adaptive against N = 3
# (4 against 1) is not (p = 0.15).
#
# On the 21-task family, where only N varies, the order is the same but the differences are
# lost in the floor: adaptive 16 of 210 episodes (8%), N = 1 13 of 210 (6%, p = 0.56
# against adaptive), N = 3 11 of 210 (5%, p = 0.32). Every success of every arm is on a
# task that needs no grasp (knocking over, pushing, the arm circle), and all three arms
# score 0 of 20 on the bottle task, where the paper's gap was measured: a policy that does
# not yet grasp cannot show what labels do to grasping. Chapter 4's first shipped policy, on the
# older measured-pose labels, did about as well (17 of 210). The rollout pair above uses
# that shipped policy for the adaptive side (the retrained one lives in `runs/`, to keep
# `data/` small).

# %% [markdown]
# ## Paper vs ours
#
# | | paper (§5.2, App. C, `table:ablation-results`) | this book |
# |---|---|---|
# | label | state difference to N steps ahead: delta XYZ, delta axis-angle, gripper | the same, world frame (`bcz_lib.labels`) |
# | rule for N | start at 1, grow until the gripper changes by > 0.01 or the arm joints by > 0.05 (L2); drop labels where nothing moves | the same, strict inequalities, 0 = dropped |
# | trajectory | current action + 10-step open-loop trajectory | the same, chained by the rule, with a mask |
# | demonstrations | people in VR, slow and uneven at 10 Hz | scripted operators, steady in free space, slowing near contact and when hesitating |
# | corrective labels | HG-DAgger: people take over from the policy and their corrections are recorded (§4) | the oracle labels any state, so DART demonstrations and DAgger rounds carry corrective labels (`bcz_lib.corrective`, chapter 4) |
# | N = 1 ablation | 3% success, against 45% with adaptive (multi-task, one-hot, "place the bottle in the ceramic bowl") | trained and evaluated in "The label ablation, trained" above, with N = 3 as well |
#
# Our operators move faster and more evenly than people, so in our data most labels are
# N = 1 either way and the adaptive rule mainly lifts the slow stretches and hesitations
# (the "still" labels measured above).

# %% [markdown]
# ## Summary
#
# * BC-Z's labels are state differences, not commands: delta XYZ and delta axis-angle of
#   the grip point (world frame) and the absolute gripper target.
# * The horizon $N_t$ is the first $N$ at which the gripper moved by more than 0.01 or the
#   arm joints by more than 0.05 rad; labels where nothing moves any more are dropped.
# * $N$ grows where the arm is slow, so arm motions in the labels are not tiny; it is 1
#   while the gripper changes, so grasps and releases keep short, precise labels (the only
#   labels with little arm motion).
# * The policy also predicts the ten next labels chained by the same rule; the waypoints
#   project into the head camera (`bcz_lib.camera_projection`) and show in meshcat.
# * The oracle (`bcz_lib.oracle`) labels any state with App. C's label, so corrective labels, the
#   expert's answer in states the expert never visits, can be collected: DART perturbs the
#   executed demonstration, DAgger labels where the policy drives.
# * `TrainingSet.from_catalog` builds the in-memory dataset from a catalog query, splits by
#   episode, feeds batches through `Loader`, and refuses held-out tasks.

# %% [markdown]
# ## Exercises
#
# **Exercise 3.1 — the adaptive horizon.** Write
# `my_adaptive_horizons(joint_positions, gripper, joint_threshold=0.05, gripper_threshold=0.01)`:
# `joint_positions` is (T, J), `gripper` is (T,); return integers of shape (T,) where entry
# `t` is the smallest `N >= 1` with `abs(gripper[t+N] - gripper[t]) > gripper_threshold` or
# `norm(joint_positions[t+N] - joint_positions[t]) > joint_threshold`, and 0 when no later
# state qualifies.

# %%
def my_adaptive_horizons(joint_positions, gripper, joint_threshold=0.05, gripper_threshold=0.01):
    # Your code here: return a (T,) integer array.
    raise NotImplementedError


exercises.check_adaptive_horizons(my_adaptive_horizons)

# %% [markdown]
# **Exercise 3.2 — the targets of one state.** Write
# `my_state_difference(ee_pos, ee_quat, gripper, t, t_next)` returning the 7-D label from
# state `t` to state `t_next`: `ee_pos[t_next] - ee_pos[t]`, the world-frame rotation
# vector (axis times angle, angle in $[0, \pi]$) of $R_{t_{next}} R_t^\top$, and
# `gripper[t_next]`. Quaternions are `(w, x, y, z)`; `q` and `-q` are the same rotation.
# (`scipy.spatial.transform.Rotation.from_quat(..., scalar_first=True)` may help.)

# %%
def my_state_difference(ee_pos, ee_quat, gripper, t, t_next):
    # Your code here: return a length-7 array.
    raise NotImplementedError


exercises.check_state_difference(my_state_difference)

# %% [markdown]
# **Exercise 3.3 — the open-loop trajectory (optional).** Write
# `my_action_targets(ee_pos, ee_quat, gripper, horizons, trajectory_length)` returning a
# dict with `keep` (T,), `action` (T, 7), `trajectory` (T, L, 7) and `trajectory_mask`
# (T, L): step k of state t is the label from $s_k$ to $s_{k+1} = s_k + N_{s_k}$, with
# $s_0 = t$, masked from the first $s_k$ whose horizon is 0. Your `my_state_difference`
# is a good building block.

# %%
def my_action_targets(ee_pos, ee_quat, gripper, horizons, trajectory_length=10):
    # Your code here: return a dict with keep, action, trajectory, trajectory_mask.
    raise NotImplementedError


exercises.check_action_targets(my_action_targets)

# %% [markdown]
# **Exercise 3.4 — the labels that say "barely move".** Write
# `my_still_fraction(joint_positions, gripper, joint_threshold=0.05, gripper_threshold=0.01)`:
# over the labelled states `t = 0 .. T-2`, the fraction whose *next* state moves neither
# the joints by more than `joint_threshold` (L2 norm) nor the gripper by more than
# `gripper_threshold`. These are the N = 1 labels the adaptive rule stretches or drops.

# %%
def my_still_fraction(joint_positions, gripper, joint_threshold=0.05, gripper_threshold=0.01):
    # Your code here: return a float in [0, 1].
    raise NotImplementedError


exercises.check_still_fraction(my_still_fraction)

# %%
viewer.close()
replay_env.close()
loader.close()
demos.close()
assert viewer.closed
shutil.rmtree(WORK, ignore_errors=True)
