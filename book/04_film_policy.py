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
# # Chapter 4 — The FiLM ResNet-18 policy
#
# *Paper: §5.2 (policy), §5.3 (network architecture), Appendix D (training details),
# Table `traintasks` (one-hot vs language on the 21-task family).*
#
# **The policies of record.** The 21-task results this chapter stands on are those of the
# book's policies of record, `data/checkpoints/policy21_onehot.safetensors` and
# `policy21_language.safetensors`, measured as a reader would measure them (`bcz eval
# --checkpoint ... --family 21-task --seed S`) on a seed someone else chose: 37% one-hot
# and 37% language, against the paper's 42% and 40% (the table "One-hot vs language"
# below). The language record is this chapter's attempt 8; the one-hot record is attempt 8
# after one HG-DAgger iteration (chapter 5). The attempts before them, and why each fell
# short, are in "What we tried".
#
# **After this chapter you can**
#
# 1. explain how BC-Z tells one network *which* task to do: FiLM in every residual block;
# 2. read the policy's outputs — the current action and a 10-step open-loop trajectory —
#    and the weighted behaviour-cloning loss that trains them;
# 3. train a policy with `bcz train` and resume it after an interruption;
# 4. evaluate a policy in closed loop with `bcz eval`, and read the result next to the paper's.

# %% [markdown]
# ## One network, many tasks
#
# A single-task policy maps an image to an action. BC-Z's policy must do 100 tasks with
# the same weights, so it also takes a task embedding $z$ — a sentence embedding or a video
# embedding (chapter 6), or, as a baseline, a one-hot task id. The question is *where* $z$
# enters. BC-Z uses FiLM (feature-wise linear modulation): in every residual block of a
# ResNet-18, after the block's first convolution and batch norm, each channel $c$ is scaled
# and shifted by amounts computed from $z$:
#
# $$h_c \leftarrow (1 + \gamma_c(z))\, h_c + \beta_c(z),$$
#
# with $\gamma$ and $\beta$ from one linear layer per stage. With $\gamma = \beta = 0$ the
# network is an ordinary ResNet; the task can switch features on and off at every depth, so
# "which object" and "what to do with it" can shape what the network attends to from the
# first stage on.

# %%
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering; set before mujoco starts

import json
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch

import bcz_lib
from bcz_lib import artifacts, collect, evaluate, language, modes, paper, policy, train
from bcz_lib.exercises import ch4 as exercises
from bcz_lib.stats import format_rate

SIZES = modes.sizes()
WORK = Path(tempfile.mkdtemp(prefix="bcz_ch04_"))  # nothing is written into book/
policy.set_threads(1)
print("mode:", modes.mode())

# %% [markdown]
# ## The architecture
#
# The torso is a pre-activation ResNet-18: a 7x7 stem, four stages of two residual blocks
# (64, 128, 256, 512 channels at the paper's full width), FiLM in all eight blocks, mean
# pooling. Three MLP heads (two hidden layers of 256, ReLU) predict the three parts of the
# action — $\Delta$XYZ, $\Delta$axis-angle, gripper — each for the current step *and* the
# next nine, a 10-step open-loop trajectory (only the first is executed; the rest is an
# auxiliary target that makes the features plan ahead).

# %%
full = policy.PolicyConfig(width=64, image_size=96)
book = policy.PolicyConfig()
for name, cfg in (("paper's full width", full), ("book default", book)):
    net = policy.Policy(cfg)
    print(f"{name:>18}: width {cfg.width}, {cfg.image_size} px, {policy.count_parameters(net) / 1e6:.2f} M parameters, "
          f"{cfg.film_outputs} FiLM outputs")
assert full.film_outputs == 2 * (2 * 64 + 2 * 128 + 2 * 256 + 2 * 512) == 3840

fig, ax = plt.subplots(figsize=(11, 2.6))
boxes = [("image\n64x64x3", "#ddd"), ("stem\n7x7 conv", "#cde"), ("stage 1\n2 FiLM blocks", "#9cf"),
         ("stage 2\n2 FiLM blocks", "#9cf"), ("stage 3\n2 FiLM blocks", "#9cf"), ("stage 4\n2 FiLM blocks", "#9cf"),
         ("mean\npool", "#cde"), ("3 MLP heads\nxyz, axis-angle,\ngripper x 10 steps", "#fc9")]
for i, (label, colour) in enumerate(boxes):
    ax.add_patch(plt.Rectangle((i * 1.3, 0.4), 1.1, 0.9, color=colour))
    ax.text(i * 1.3 + 0.55, 0.85, label, ha="center", va="center", fontsize=8)
    if i:
        ax.annotate("", (i * 1.3, 0.85), (i * 1.3 - 0.2, 0.85), arrowprops=dict(arrowstyle="->"))
ax.add_patch(plt.Rectangle((3.3, -0.55), 3.3, 0.5, color="#fdd"))
ax.text(4.95, -0.3, "task embedding z  →  one linear layer per stage  →  (γ, β) per block", ha="center", fontsize=8)
for i in (2, 3, 4, 5):
    ax.annotate("", (i * 1.3 + 0.55, 0.4), (i * 1.3 + 0.55, -0.05), arrowprops=dict(arrowstyle="->", color="#c33"))
ax.set_xlim(-0.1, 10.5)
ax.set_ylim(-0.7, 1.5)
ax.axis("off")
ax.set_title("BC-Z's policy: a FiLM-conditioned ResNet-18 (§5.3)")
plt.show()

# %% [markdown]
# Why the book's default is half width at 64 px: measured on a 2-core laptop CPU (`bcz
# bench train --sweep`; the table in `bcz_lib.policy`'s docstring), a training step of the
# paper's full width at 96 px runs about 81 images/s, half width at 64 px about 442. An hour of training then sees about
# 1.6 M images instead of 0.3 M, and batch-1 inference takes about 5 ms instead of 18 ms
# (`bcz bench infer`), comfortably inside the 100 ms of a 10 Hz control step. On a CPU,
# more gradient steps beat a bigger network.

# %% [markdown]
# ## The loss (App. D)
#
# Targets are the adaptive state differences of chapter 3, for the current step and the
# next nine (masked where the episode runs out). Position and rotation use the Huber loss
# ($\delta = 1$), the gripper a log loss on its closure, weighted
#
# $$\mathcal{L} = 100\,\mathcal{L}_\text{xyz} + 10\,\mathcal{L}_\text{axis-angle} + 0.5\,\mathcal{L}_\text{gripper}.$$
#
# The weights make the small numbers count: a 1 cm position error is 0.01 m, and its
# Huber loss $5\cdot10^{-5}$ would vanish next to a gripper log loss of 0.7 without them.

# %% [markdown]
# ## A training run you can watch
#
# We collect a few demonstrations of two tasks and train a small policy for a few hundred
# steps (in quick mode, a handful) — the same code path as the real run below, only
# smaller. `train` writes a run folder with the config, per-step metrics, the commit and
# checkpoints; interrupted (Ctrl-C), it saves a checkpoint, and `bcz train --resume` continues
# with exactly the losses an uninterrupted run would have had.

# %%
demo_tasks = ["knock the bottle over", "place the pepper in the ceramic bowl"]
collect.collect(demo_tasks, max(2, SIZES.episodes_per_task), WORK / "demos", workers=2, distractors=1,
                image_size=72, seed=0, progress=False)
run = train.train({"catalog": str(WORK / "demos"), "tasks": demo_tasks, "conditioning": "language", "width": 16,
                   "steps": SIZES.train_steps, "val_every": max(1, SIZES.train_steps // 5), "batch_size": 16,
                   "checkpoint_every": 0, "out": str(WORK / "run"), "threads": 1, "progress": False})
print(f"{run.steps} steps, {run.samples_per_s:.0f} samples/s, validation loss {run.val_loss:.3f}")
fig, ax = plt.subplots(figsize=(6, 3))
ax.plot(run.losses)
ax.set_xlabel("step")
ax.set_ylabel("training loss")
ax.set_yscale("log")
plt.show()
assert np.isfinite(run.losses).all() and run.policy_path.exists()

# %% [markdown]
# ## The shipped policies
#
# Training for real takes longer than a chapter should, so the book ships its best policies
# for the 21-task family, one conditioned on language, one on one-hot task ids. They are
# attempt 8 of "what we tried" below: 32,000 steps of batch 32 on 200 scripted
# demonstrations per task (chapter 2's operators, 1–5 distractors), then 24,000 more at
# half the peak learning rate on 400 per task, each leg with a cosine decay — about three
# hours per policy on one CPU core. Beside them ship the chapter's first policies (attempt
# 3: 80 demonstrations per task, 12,000 steps, 29 minutes each), which chapters 3, 5 and 7
# start from or compare with. Each checkpoint records its training command, config, seed
# and commit, printed below; `bcz reproduce` reruns them.

# %%
SHIPPED = {"best (attempt 8)": "policy_{}_400demos", "first (attempt 3)": "policy_{}"}
shipped = {}
for which, stem in SHIPPED.items():
    for conditioning in ("language", "onehot"):
        loaded = policy.load_policy(artifacts.data_path(f"checkpoints/{stem.format(conditioning)}.safetensors"))
        shipped[which, conditioning] = loaded
        extra = loaded.extra
        print(f"{which}, {conditioning}: width {loaded.config.width}, {loaded.config.image_size} px, trained "
              f"{extra.get('step', '?')} steps on {extra.get('dataset', {}).get('train_states', '?')} states of "
              f"{extra.get('dataset', {}).get('train_episodes', '?')} demonstrations"
              + (f" starting from {extra['init_from']}" if extra.get("init_from") else "")
              + f"; commit {str(extra.get('commit', '?'))[:10]}")
        print(f"    made by: {extra.get('command', 'see data/README.md')}")

# %% [markdown]
# ## Open-loop predictions
#
# At every step the policy predicts ten future end-effector displacements. Chained from the
# current grip position they form a planned path; below, for a few states of a demonstration
# the policy never trained on, the planned path (coloured) against where the demonstrator
# actually went (black), seen from above.

# %%
from bcz_lib.catalog import Catalog

demo_catalog = Catalog(WORK / "demos" / "catalog.sqlite")
encoder = language.SentenceEncoder()
lang = shipped["best (attempt 8)", "language"]
fig, axes = plt.subplots(1, 2, figsize=(10, 4))
for ax, (episode_id, sentence) in zip(axes, demo_catalog.query(
        "SELECT MIN(id), task FROM episodes WHERE success = 1 GROUP BY task ORDER BY task")):
    episode = demo_catalog.load(episode_id)
    z = encoder.embed([sentence])
    ax.plot(episode.ee_pos[:, 0], episode.ee_pos[:, 1], "k-", lw=2, label="demonstration")
    for t in range(0, episode.length, max(1, episode.length // 6)):
        plan = lang.policy.predict(episode.images[t][None], z)[0]  # (10, 7), metres and radians
        path = episode.ee_pos[t] + np.cumsum(plan[:, :3], axis=0)
        ax.plot(*np.r_[episode.ee_pos[t][None], path][:, :2].T, "-o", ms=2, alpha=0.8)
    ax.set_title(sentence, fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
axes[0].set_ylabel("y (m)")
axes[0].legend(fontsize=7)
plt.suptitle("10-step plans of the best language policy (coloured, from six states) vs the demonstration (black)")
plt.show()

# %% [markdown]
# ## Closed loop, live
#
# In closed loop the policy sees a new image every 100 ms and executes only the first of its
# ten predicted actions. `evaluate_policy` steps several environments in lockstep and batches
# their images into one forward pass. Here are a few episodes of the shipped language policy;
# one is recorded and replayed in meshcat below.

# %%
live_tasks = ["knock the bottle over", "pick up the ceramic cup", "place the pepper in the ceramic bowl"]
live = evaluate.evaluate_policy(lang, live_tasks[: 2 if modes.is_quick() else 3], episodes=SIZES.episodes_per_task,
                                distractors=1, seed=1, conditioning="language", n_envs=2, record=1,
                                max_steps=40 if modes.is_quick() else None)
print(live.table())
recording = live.recordings[0]
recording.plot_filmstrip()
plt.show()

# %%
recording.meshcat_iframe()

# %% [markdown]
# ## One-hot vs language on the 21-task family
#
# The shipped result table: each training task evaluated in closed loop with the shipped
# checkpoints (`bcz eval --family 21-task`), next to the paper's Table `traintasks`. Every
# cell is a success rate with one standard deviation of the mean in parentheses. Attempt
# 8's policies are executed two ways on the same episodes (seed 0): step 0 of each
# predicted trajectory, the paper's rule, and the mean of what the last ten predicted
# trajectories say about the current step (`bcz eval --ensemble 10`, temporal ensembling;
# the section "Ten opinions about one step" below tells why it helps). The column
# "record" is the policies of record, through their temporal ensemble, on the seed a
# helper chose (stages `check-21-onehot`, `check-21-language`): the figures to quote.

# %%
RULES = {"step 0": "ch4_21task_400demos_{}", "ensemble": "ch4_21task_400demos_{}_ensemble",
         "record": "ch4_21task_record_{}_check"}  # the policies of record, on the helper's seed
results = {(rule, c): artifacts.load_result(stem.format(c)) for rule, stem in RULES.items()
           for c in ("language", "onehot")}
n_episodes = results["step 0", "language"]["tasks"][live_tasks[0]]["episodes"]
columns = [(rule, c) for c in ("onehot", "language") for rule in RULES]
print(f"{'task':<44}" + "".join(f"{c + ', ' + rule:>19}" for rule, c in columns)
      + f"{'paper one-hot':>14} {'paper language':>15}")
for sentence, cells in paper.TRAIN_21.items():
    ours = [results[key]["tasks"][sentence] for key in columns]
    print(f"{sentence:<44}" + "".join(f"{format_rate(r['success'], r['std']):>19}" for r in ours)
          + " " + " ".join(f"{format_rate(*cells[c]):>14}" for c in ("onehot", "language")))
means = {key: np.mean([r["success"] for r in results[key]["tasks"].values()]) for key in columns}
print(f"{'overall':<44}" + "".join(f"{100 * means[key]:>18.0f}%" for key in columns)
      + f"{100 * paper.TRAIN_21_OVERALL['onehot']:>13.0f}% {100 * paper.TRAIN_21_OVERALL['language']:>14.0f}%")
print(f"\n{n_episodes} episodes per task, conditioning and rule; config, seed and commit in "
      "data/results/ch4_21task_400demos_*.json and ch4_21task_record_*_check.json")
record_right = {c: sum(t["successes"] for t in results["record", c]["tasks"].values()) for c in ("onehot", "language")}
assert record_right == {"onehot": 77, "language": 78} and results["record", "onehot"]["seed"] != 0
assert [round(100 * means["record", c]) for c in ("onehot", "language")] == [37, 37]  # the first paragraph's figures

# %% [markdown]
# ## What we tried
#
# The paper reports one recipe; on two CPU cores the book had to find its own, and the
# first ones fell short. Like the paper's negative-results appendix, here is every attempt,
# each evaluated with the same protocol (10 episodes per task, 1–5 distractors, seed 0;
# the last row, the policies of record, on the helper's seed; the validation loss is the
# language policy's):
# every file unchanged since its attempt was measured, in `data/results/ch4_attempts/`
# except the chapter's first shipped policy (attempt 3, `ch4_21task_*`) and its best, which
# is shipped now (attempt 8, `ch4_21task_400demos_*`). Each file names the training command
# and commit of its policy.

# %%
from bcz_lib import zeroshot

attempts = {
    "1: 40 demos/task, 4k steps, constant lr": "ch4_attempts/1_40demos_4k_constant_measured",
    "2: 80 demos/task, 18k steps, cosine lr": "ch4_attempts/2_80demos_18k_cosine_measured",
    "3: as 2, 12k steps, commanded gripper (first shipped)": "ch4_21task",
    "4: policies of 3, gripper executed 0/1 (--gripper binary)": "ch4_attempts/4_binary_gripper",
    "5: as 3, labels from commanded poses, adaptive N": "ch4_attempts/5_commanded_pose_adaptive",
    "6: as 3, labels from commanded poses, N = 1": "ch4_attempts/6_commanded_pose_n1",
    "7: as 5, 200 demos/task, 32k steps": "ch4_attempts/7_200demos_32k",
    "8: 7 trained on, 400 demos/task, 24k steps (shipped)": "ch4_21task_400demos",
    "9: policies of 8, temporal ensemble of 10 (--ensemble 10)": "ch4_21task_400demos_{}_ensemble",
    "record: 9 (one-hot: + 1 HG-DAgger iteration), helper's seed": "ch4_21task_record_{}_check",
}


def attempt_file(stem, conditioning):
    """An attempt's evaluation, or None where that attempt trained one conditioning only."""
    name = stem.format(conditioning) if "{}" in stem else f"{stem}_{conditioning}"
    path = artifacts.data_dir() / f"results/{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


print(f"{'attempt':<56} {'val loss':>9} {'language':>9} {'one-hot':>8}")
for label, stem in attempts.items():
    docs = {c: attempt_file(stem, c) for c in ("language", "onehot")}
    val = docs["language"]["config"]["checkpoint_extra"].get("val_loss")
    print(f"{label:<56} {val:>9.2f} " + " ".join(
        f"{100 * docs[c]['mean_success']:>8.0f}%" if docs[c] else f"{'-':>9}" for c in ("language", "onehot")))

for label, stem in (("first shipped (attempt 3)", "ch4_21task"), ("best (attempt 8)", "ch4_21task_400demos")):
    print(f"\nwhy the {label} language policy failed, per skill (from the recorded episodes):")
    for skill, counts in zeroshot.failure_table(attempt_file(stem, "language")["episodes"]).items():
        print(f"  {skill:<14}", ", ".join(f"{k} {v}" for k, v in counts.items() if v))

# %% [markdown]
# What each attempt taught (attempt 1 is the starting recipe every later one changes):
#
# * **Attempt 2: more steps and a decaying learning rate** (from attempt 1): the validation
#    loss fell from 2.25 to 1.60 and flattened after about 11,000 steps, and closed-loop success
#    roughly doubled, but only on tasks that need no grasp: pushing, knocking over, the arm
#    circle.
# * **Attempt 3: the gripper label** (from attempt 2). The recorded episodes showed a bug
#    that looked like the reason nothing was grasped: the gripper target was the *measured* closure of the next state, and a hand
#    closed on the bottle measures 0.23 (the bottle stops the fingers) while the operator
#    commanded 1.0: a policy imitating the measured value is taught a loose grip.
#    Labelling the commanded closure (`bcz_lib.labels.commanded_closure`) cut the
#    gripper's validation loss by a third (0.40 to 0.26) — but closed-loop success stayed
#    where it was.
#    The first failure table above says why: in most grasp and pick-place episodes the policy
#    reaches the object and shoves it without securing it ("moved, not finished", the
#    largest class), stops a few centimetres short ("last-centimetre miss", "never
#    reached"), or disturbs a neighbour ("wrong object"). At 64 px a cup is five pixels
#    wide; an error of two pixels is a miss.
#
# * **Attempt 4: executing the gripper as 0/1** (the same policies as attempt 3, `bcz eval
#    --gripper binary`). The labels are now the operator's 0/1 commands, so the predicted
#    closure is a probability; thresholding it at 0.5 instead of executing it as a closure target gave
#    three more successes (language; two of them placing the bottle in the bowl) and two more
#    (one-hot) on the same seeds: about a point on the mean, within the noise of 10 episodes
#    per task. The shipped results use the default.
#
# * **Attempts 5 and 6: labels that retrace the demo** (language only). Chapter 3's retrace
#    check found a second label bug: the position and rotation labels were differences of
#    *measured* poses, which trail the controller's target by up to 2 cm, so they do not
#    say what the operator commanded. Labels from the *commanded* poses retrace every
#    demonstration at N = 1. The validation loss went *up* (2.89 adaptive, 2.30 at N = 1,
#    against 1.52: the commands carry the operators' path noise and hesitations, which the
#    lagging servos had smoothed away) and closed-loop success did not move: 9% and 8%,
#    against 10%, on the same seeds. The labels are now right, and they were not what held
#    the policy back. The recorded episodes show what does: over the cup the arm stops, its
#    gripper half closed (a predicted closure near 0.7), unable to tell from 64 pixels
#    whether its fingers are around the rim yet.
#
# * **Attempt 7: more demonstrations, and the steps to match** (attempt 5's recipe on
#    200 demonstrations per task instead of 80, for 32,000 steps instead of 12,000, both
#    conditionings; `bcz reproduce --stage demos-21x200`, `train-21-*-x200`,
#    `eval-21-*-x200`). Nothing else changed (a test checks the commands). The validation
#    loss (each on its own held-out episodes) fell from 2.89 to 2.28 (language) and from
#    2.94 to 2.31 (one-hot; its 80-demo counterpart is chapter 3's adaptive arm, 16 of
#    210). Success rose from 18 to 27 of 210 (language, p = 0.16) and from 16 to 36 of 210
#    (one-hot, 17%, p = 0.003), and for the first time the policies pick and place: the
#    pepper into the bowl (4 of 10 one-hot, 3 language), the eraser onto the sponge, the
#    pepper into the cup. Dragging the bowl in a circle, the wipe, standing the bottle up,
#    picking up the bowl and every placement of the cup or the bottle are still at zero,
#    and the language policy's arm circle fell (9 of 10 to 2).
#    Each policy took 105 minutes here, the two side by side on the two cores; this is the
#    lever that moved, and it is priced in CPU hours.
#
# * **Attempt 8: twice the demonstrations again, training on** (shipped: attempt 7's
#    policies trained on with `bcz train --init-from`, 24,000 more steps at half the peak
#    rate, on a new collection of 400 demonstrations per task; `bcz reproduce --stage
#    demos-21x400`, `train-21-*-x400`, `eval-21-*-x400`). Training on instead of starting
#    over keeps the 32,000 steps attempt 7 paid for; a test checks that the command differs
#    from attempt 7's only in the data, the steps, the rate and the starting weights. The
#    validation loss (on the new collection's held-out episodes) fell to 2.08 (one-hot) and
#    2.12 (language). Success rose to 47 of 210 (one-hot, 22%) and 37 of 210 (language,
#    18%): p = 0.18 for each against attempt 7, and against the first shipped policies
#    (17 and 21 of 210) p < 0.001 (one-hot) and p = 0.02 (language). Most
#    pick-and-place tasks gained a little — the pepper into the cup 5 and 4 of 10, the pepper
#    onto the sponge, the first cup into the bowl and the first bottle into the bowl — and
#    the bowl pushed across the table reached 8 of 10. The wipe, standing the bottle up,
#    picking up the bowl and the cup over the eraser are still at zero. Each policy took 93
#    minutes here for this leg (the two side by side), so about 3.3 hours in all.
#
# * **Attempt 9: the same policies, executed differently** (attempt 8's checkpoints, `bcz eval
#    --ensemble 10`; `bcz reproduce --stage eval-21-*-x400-ensemble`). Nothing was trained:
#    each step executes the mean of what the last ten predicted trajectories say about it
#    (temporal ensembling, found on the single-task check below) instead of step 0 alone.
#    On the same 210 episodes success rose from 47 to 86 (one-hot, 41% [35, 48]) and from 37
#    to 88 (language, 42% [35, 49]); p < 0.001 for each. The grasps gained most: the bottle
#    into the bowl from 0 and 2 of 10 to 7 and 8, picking up the cup from 1 and 0 to 7 and 3,
#    the arm circle to 10 of 10 with both. Picking up the bowl, dragging it in a circle and
#    the wipe are still at zero, and a few placements lost one episode.
#
# So much of the gap to the paper was how the policy's plans were executed, not what they
# were: a single predicted step is a few millimetres off, differently on every frame, and
# near an object those errors add up; the mean of ten is steadier. Before that was found, the
# levers were: more
# pixels on the workspace (a larger image or a tighter camera), still more demonstrations
# per task and the steps to match them (attempts 7 and 8 show the slope: each doubling of
# the demonstrations, with the steps to match, added about five points),
# and — the paper's own answer to compounding closed-loop errors — HG-DAgger corrections.
# Chapter 5 measures four iterations of those on the 8-task subset: they did not lift this
# policy (0–1% alone). The ablation section below measures the second lever on one task:
# the same pipeline that scores 0% there as part of the 21-task policy reaches 45% on one
# fixed scene and 20% on random scenes with 200 demonstrations of that task alone.

# %% [markdown]
# ## Ablations: one task or many, a sentence or an id (§6.3, App. B)
#
# The paper asks whether pooling 100 tasks helps a single one. On "place the bottle in the
# ceramic bowl", the task with the most demonstrations, the multi-task policy succeeded 52%
# (language) and 45% (one-hot), a policy trained on that task's 1000 demonstrations alone 5%
# (Table `ablation-results`, left). App. B then separates two explanations for the 5% in its
# own simulation: with one fixed scene, 37 demonstrations were enough for 97%; with the
# objects placed at random, 40 demonstrations gave 56%. So it is the variety of the scenes,
# not the algorithm, that makes a single task hard.
#
# The same experiment here. Every single-task arm is the chapter's recipe (one-hot, which for
# one task is just a constant, 3,000 steps) on the first 40, 200 or 1000 demonstrations of a
# collection of that task alone — with 1 distractor, as evaluated; the first 40 are a subset
# of the first 200 (`--episodes-per-task`, and Exercise 4.3). The "fixed" arm's demos all
# start from one object layout (`bcz collect --scene-seed 7`); the robots (camera pose,
# colours, lighting) still vary, as they do in every other collection. Every arm is
# evaluated on 20 episodes with random layouts, and the fixed arm also on its own scene.
# The multi-task arms are the shipped policies of this chapter (21 tasks) and of chapter 7
# (100 tasks), evaluated the same way.

# %%
def ablation_cell(name):
    """(rate, std) of the one task in a shipped result file."""
    cell = artifacts.load_result(f"{name}")["tasks"][
        "place the bottle in the ceramic bowl"]
    assert cell["episodes"] == 20
    return cell["success"], cell["std"]


ablation = [  # (arm, result file, paper row)
    ("multi-task, 21 tasks x 80 demos, language", "ch4_single_multitask_language", "multi-task, language"),
    ("multi-task, 21 tasks x 80 demos, one-hot", "ch4_single_multitask_onehot", "multi-task, one-hot"),
    ("multi-task, 21 tasks x 400 demos, language", "ch4_single_multitask_400demos_language", None),
    ("multi-task, 21 tasks x 400 demos, one-hot", "ch4_single_multitask_400demos_onehot", None),
    ("multi-task, 100 tasks x 40 demos, language", "ch4_single_multitask100_language", None),
    ("multi-task, 100 tasks x 40 demos, one-hot", "ch4_single_multitask100_onehot", None),
    ("single task, 1000 demos", "ch4_single_random1000", "single-task, 1000 demos"),
    ("single task, 200 demos", "ch4_single_random200", None),
    ("single task, 40 demos", "ch4_single_random40", "sim: randomised scenes, 40 demos"),
    ("single task, 40 demos of one fixed scene", "ch4_single_fixed40", None),
    ("  the same, evaluated in its fixed scene", "ch4_single_fixed40_fixedscene", "sim: fixed scene, 37 demos"),
    ("single task, 200 demos of one fixed scene", "ch4_single_fixed200", None),
    ("  the same, evaluated in its fixed scene", "ch4_single_fixed200_fixedscene", None),
]
papers = {**paper.ABLATION_1TASK, **{f"sim: {k}": v for k, v in paper.SIM_SINGLE_TASK.items()}}
print(f"{'arm':<46} {'ours':>12} {'paper':>12}")
for arm, name, row in ablation:
    print(f"{arm:<46} {format_rate(*ablation_cell(name)):>12} {format_rate(*papers[row]) if row else '':>12}  "
          f"{row or ''}")
print("\n20 episodes per arm, 1 distractor, seed 0; paper rows marked 'sim:' are App. B's simulation, the others real robots")

# %% [markdown]
# **An honest reading.** In this simulation the ablation falls the other way from the
# paper's robots. A policy of the one task alone beats the multi-task policies on it (20%
# with 200 demonstrations, against 0% for both first 21-task policies, and 15% language and
# 5% one-hot for the best ones, trained on 400 demonstrations of each task), and every arm
# is far below the paper's. Three things are measured here:
#
# * **The scene's variety is what costs, as App. B found.** With one fixed layout, 36
#   training demonstrations (40 minus the validation episodes) give 45% in that layout
#   and 0% anywhere else. Even in its own layout the robot decides: each variant (camera
#   pose, colours, lighting) either succeeds every time or fails every time — robots 1, 4,
#   8, 10 and 11 of the nine drawn succeed, 2, 6, 7 and 9 fail. With 200 demonstrations of
#   that layout it is 65% there (now robots 1, 4 and 6 fail every time) and still 0%
#   elsewhere. App. B's fixed scene had no robot variation and reached 97% with 37.
#   With random layouts, 40 demonstrations give 5% (App. B: 56%).
# * **More demonstrations help, up to the step budget.** From 40 to 200 demonstrations
#   success rises from 5% to 20% and the validation loss falls from 2.95 to 1.84. At 1000
#   it is 15%, within the noise of 20 episodes: 3,000 steps of 32 states show each of the
#   49,710 training states less than twice. On this CPU the budget, not the data, binds.
# * **The multi-task policies see too little of the task.** The first 21-task policies
#   spend about 1/21 of their 12,000 steps on it, some 570 steps' worth, against 3,000
#   for each single-task arm. The paper's multi-task policy trained for days on 25,877
#   episodes. On one CPU core the sharing across tasks does not pay for that dilution
#   yet; the 100-task policies of chapter 7 dilute further (rows 3 and 4). (One
#   difference besides the data: the shipped 21-task policies were trained on labels from
#   measured poses, the single-task arms on the commanded-pose labels that are now the
#   default; on the whole family the two labellings scored within two points of each
#   other, attempts 3 and 5 above.)
#
# One-hot and language are within a few points of each other on this task, as in the
# paper (52% vs 45%), but here at 0% (the first policies) and 5% and 15% (the best ones).

# %% [markdown]
# ### The same ablation with the book's single-task recipe
#
# The arms above are behaviour cloning from scripted demonstrations, the recipe of this
# chapter's first policies, and their fixed scene still varied the robot. The recipe that
# meets App. B's check (the sections below: oracle labels, DART demonstrations, six DAgger
# rounds, the temporal ensemble) on the same protocol as that check: robot variant 0 for
# every episode, as in App. B's one simulated robot, 1 distractor, 50 test layouts (the fixed
# arm: its one layout, from a jittered start), and the same training steps whatever the
# number of demonstrations (4,000 on the demonstrations, 1,500 after each DAgger round), so
# larger arms see each demonstration fewer times.

# %%
from bcz_lib.reproduce import CHECK_SEED
from bcz_lib.stats import two_proportion_p_value

recipe_arms = [(arm, n, "ch4_bench_learn_check" if n == 40 else f"ch4_bench_learn_ablation_{arm}_{n}")
               for arm, n in (("fixed", 40), ("fixed", 200), ("fixed", 1000), ("random", 40), ("random", 200),
                              ("random", 1000))]
print(f"{'arm':>6} {'demos':>6} {'success':>20} {'demo states':>12} {'epochs on them':>15} {'corrective':>11}")
for arm, n, name in recipe_arms:
    r = artifacts.load_result(name)[arm]
    assert r["seed"] == CHECK_SEED and r["demos_attempted"] == n
    epochs = r["recipe"]["pixel_steps"] * 32 / r["demo_states"]
    print(f"{arm:>6} {n:>6} {r['successes']:>8}/{r['episodes']} [{r['wilson_low']:.0%}, {r['wilson_high']:.0%}] "
          f"{r['demo_states']:>12} {epochs:>15.0f} {r['corrective_states']:>11}")
for name in ("ch4_bench_learn_ablation_fixed_200", "ch4_bench_learn_ablation_fixed_1000",
             "ch4_bench_learn_ablation_random_200", "ch4_bench_learn_ablation_random_1000"):
    print("regenerate:", artifacts.regenerate_command(f"results/{name}.json"))
by_arm = {(arm, n): artifacts.load_result(name)[arm] for arm, n, name in recipe_arms}
assert by_arm["random", 200]["successes"] > by_arm["random", 40]["successes"]  # what the prose below reads
assert by_arm["random", 200]["wilson_low"] >= 0.75
assert (by_arm["random", 1000]["successes"], round(by_arm["random", 1000]["wilson_low"], 2)) == (47, 0.84)
assert round(4000 * 32 / by_arm["random", 1000]["demo_states"]) == 3
assert two_proportion_p_value(by_arm["fixed", 40]["successes"], 50, by_arm["fixed", 200]["successes"], 50) > 0.05
assert (by_arm["fixed", 1000]["successes"], by_arm["fixed", 1000]["demos"]) == (49, 998)
assert round(4000 * 32 / by_arm["fixed", 1000]["demo_states"]) == 3
assert [round(by_arm[arm, 1000]["train_s"] / 60) for arm in ("fixed", "random")] == [109, 87]

# %% [markdown]
# With the recipe, the ablation reads as App. B's: the variety of the scenes is what costs,
# and data pays for it. In the fixed scene 40 demonstrations are already enough (50 of 50;
# 47 of 50 with 200 and 49 of 50 with 1000, within the noise). Over random layouts 200 demonstrations lift the
# pixel policy from 36 to 45 of 50 [79%, 96%], past the 80% this book aims at beyond the
# paper, and 1000 to 47 of 50 [84%, 98%], at the same training steps (15 epochs on the
# demonstrations instead of 77, and 3 with 1000: more scenes seen fewer times each still
# pay). The 1000-demonstration arms took 109 (fixed) and 87 minutes (random) here, beside
# other jobs, most of it collecting the demonstrations (`bcz reproduce --stage
# bench-learn-ablation-fixed-1000`, `...-random-1000`). Beside App. B's one robot, the
# book's 12 variants (camera pose, colours, lighting): the random arm with its
# demonstrations, DAgger rollouts and test episodes on the 12 robots in turn, 40
# demonstrations, for both arms:

# %%
varied = {}
for arm in ("fixed", "random"):
    varied[arm] = v = artifacts.load_result(f"ch4_bench_learn_check_{arm}_all_robots")[f"{arm}-all-robots"]
    print(f"{arm}, all 12 robots: {v['successes']}/{v['episodes']} [{v['wilson_low']:.0%}, {v['wilson_high']:.0%}]  "
          f"against robot 0: {by_arm[arm, 40]['successes']}/50; failures {v['failures']}")
    print("regenerate:", artifacts.regenerate_command(f"results/ch4_bench_learn_check_{arm}_all_robots.json"))
assert (varied["random"]["successes"], by_arm["random", 40]["successes"]) == (25, 36)
assert (varied["fixed"]["successes"], by_arm["fixed", 40]["successes"]) == (48, 50)

# %% [markdown]
# The robots cost the random arm a third of its successes at 40 demonstrations (25 against
# 36 of 50): the camera moves by a few centimetres and degrees between variants, and the
# colours change, so the same layout looks different to it; the paper's 25,877
# demonstrations came from 12 robots. The fixed arm barely notices (48 against 50 of 50):
# with one layout to learn, 40 demonstrations spread over 12 robots still show it each
# robot's view of that layout three times or so.

# %% [markdown]
# ## Why cloning the experts failed, and a supervisor that labels any state (App. B, DART, DAgger)
#
# The scripted experts succeed on every task, yet every policy above fails most episodes.
# Before buying more demonstrations, we measured *what the policy does on its own states
# against what the expert would do there*. On the expert's states the policy's first step
# is off by 0.9 cm; once it drives, by 4.2 cm: it drifts to states no demonstration
# visits. The usual cure is a supervisor that labels those states too, and the project
# had none: the recording expert is a state machine (approach, descend, close, lift, ...)
# whose next action depends on its *hidden* phase, timers and memories, not only on what
# the scene shows. Asked about a state the policy reached, it answered from the phase it
# happened to be in, so the same state got different labels, and near the grasp its
# rules switched sharply ("off by 1.2 cm: rise and start over").
#
# `bcz_lib.oracle.Oracle` fixes both. It copies the simulator into a shadow copy,
# *resumes* the expert there from the world state alone
# (`PickPlaceExpert.resume`: placed, held, at the grasp point, ...), rolls it forward
# until the arm moves (App. C's adaptive rule) and returns the commanded-pose difference,
# the same label chapter 3 computes on a recording. The resumed expert grasps and places
# through *funnels*: the height the hand may go down to grows smoothly with its
# horizontal error, so a hand that is off by a centimetre hovers and centres instead of
# switching plans. One state, one label. Executed step by step it solves the task, also
# with noise on every step:

# %%
from bcz_lib.corrective import oracle_episode

demo = oracle_episode("place the bottle in the ceramic bowl", seed=11, noise=0.008)
print(f"oracle, 8 mm of noise per step: success {demo.success} in {demo.steps} steps, "
      f"{len(demo.features)} labelled states")
assert demo.success

# %% [markdown]
# With it, the two classic recipes for corrective data become possible
# (`bcz_lib.corrective`): **DART** demonstrations, where the executed action is perturbed
# and every state keeps the oracle's clean label, and **DAgger**, where the policy drives,
# the oracle labels what it visits (the oracle drives half the steps, β = 0.5, in the rows
# that follow; the section "Whose mistakes does DAgger label?" halves it every round), and
# the policy is retrained on the aggregate. States after the bottle has tipped over are not
# recorded.
#
# To see the control problem without the perception problem, `bcz_lib.state_policy`
# trains a *perception-free* policy: an MLP on the gripper's and objects' poses, with the
# same labels, trained in about a minute. `bcz bench learn` runs App. B's protocol on it
# from nothing: 40 oracle-labelled DART demonstrations, 6 DAgger rounds of 20 episodes,
# then 50 fresh layouts (robot 0, 1 distractor), and prints the result below.
#
# On the way there, each change measured on the same layouts, five things mattered:
#
# 1. **The resumed expert's funnels** (above): a hand off by a centimetre hovers and
#    centres instead of switching plans.
# 2. **DART noise** in the demonstrations, so that they contain corrections.
# 3. **How DAgger aggregates.** DAgger on *every* visited state made the policy worse:
#    most of what a failing policy visits is a tipped bottle, and fitting those states
#    crowded out the ones that matter. Letting the oracle drive half the steps and dropping
#    the states after the bottle tipped turned DAgger from a loss into the largest gain.
# 4. **Two wrong labels in the oracle**, found by tracing the policy's failed episodes
#    against the oracle step by step. Open fingers resting on the bottle's top read as a
#    grasp (a bounding box is wider than a round bottle along a diagonal), so the oracle
#    said "lift" to a hand holding nothing; and near the bowl the place funnel asked to
#    rise where the release rule already said "let go", so the label flipped between the
#    two from one step to the next. A policy fitted to both sides of such a flip averages
#    them and hovers.
# 5. **What the policy is allowed to see.** The trained network fitted its 5,000 training
#    states to a tenth of a millimetre, and still hovered over some bottles: the states it
#    stalled in were far from every training state, *in the directions of features the
#    task does not depend on*: where on the table the scene is, and which way the round
#    bottle and bowl happen to be turned. With 40 demonstrations a network that sees such
#    nuisances memorises them. `state_features` now reads only what a teleoperator uses:
#    heights, positions relative to the hand, an object's tilt, and its yaw only where its
#    footprint is not round.
#
# A bigger network (512 x 3 against 256 x 2) or twice the training steps fitted every
# state more exactly and were no better closed loop: what was left was never capacity.

# %%
learn = artifacts.load_result("ch4_bench_learn_state")["state"]
print(f"bcz bench learn, state arm (seed {learn['seed']}): {learn['successes']}/{learn['episodes']} "
      f"= {learn['success']:.0%} [{learn['wilson_low']:.0%}, {learn['wilson_high']:.0%}] with "
      f"{learn['demos']} demonstrations and {learn['corrective_states']} corrective states "
      f"({learn['train_s'] / 60:.0f} min to collect and train, {learn['eval_s'] / 60:.0f} min to evaluate)")
for row in learn["dagger"]:
    print(f"  DAgger round {row['iteration']}: {row['states']} states, "
          f"{row['rollout_success']}/{row['rollouts']} rollouts succeeded")
print("regenerate:", artifacts.regenerate_command("results/ch4_bench_learn_state.json"))

# %% [markdown]
# App. B's bar for this protocol is 97% in a fixed scene and 56% over random layouts with
# about 40 demonstrations; the bar for the perception-free arm is 90%:

# %%
for name, bar in (("the paper's random layouts", 0.56), ("the perception-free bar", 0.90)):
    verdict = "meets" if learn["wilson_low"] >= bar else ("reaches" if learn["success"] >= bar else "falls short of")
    print(f"{learn['success']:.0%} {verdict} {name} ({bar:.0%})")

# %% [markdown]
# The same protocol with pixels: the chapter's FiLM ResNet (width 16) on the 72 px head
# camera, learning the oracle's 10-step trajectories, fine-tuned after each DAgger round;
# `fixed` puts every demonstration, DAgger round and test episode on one layout (App. B's
# fixed scene; the episodes differ by a jittered start of the arm), `random` uses fresh
# layouts as the state arm does. The first pixel runs (`bench_learn_pixels`, archived with
# the commit that made them) started every *training* episode of the fixed arm at the exact
# home pose, and only the test episodes jittered; the row of record starts them all alike.

# %%
pixels = artifacts.load_result("ch4_bench_learn_pixels")  # archived: fixed-arm training from the home pose
decay = artifacts.load_result("ch4_bench_learn_fixed_beta_decay")  # archived, as above, beta halved per round
fixed = artifacts.load_result("ch4_bench_learn_fixed")["fixed"]
fixed2 = artifacts.load_result("ch4_bench_learn_fixed_seed2")["fixed"]
learn2 = artifacts.load_result("ch4_bench_learn_state_seed2")["state"]
alone = artifacts.load_result("ch4_bench_learn_random_demos_only")["random"]
random6 = artifacts.load_result("ch4_bench_learn_random")["random"]
random40 = artifacts.load_result("ch4_bench_learn_random_dagger40")["random"]
rows = [("state", learn, "90%"), ("state, seed 2", learn2, "90%"),
        ("fixed, home-start training, 4 rounds", pixels["fixed"], "97% (paper), 90% (bar)"),
        ("the same, beta halved per round", decay["fixed"], ""),
        (f"fixed, jittered training, {len(fixed['dagger'])} rounds", fixed, "97% (paper), 90% (bar)"),
        ("the same, seed 2", fixed2, "97% (paper), 90% (bar)"),
        ("random, the demonstrations alone", alone, "56% (paper, BC)"),
        ("random, 4 rounds", pixels["random"], "56% (paper)"),
        (f"random, {len(random6['dagger'])} rounds", random6, "56% (paper)"),
        (f"random, {len(random40['dagger'])} rounds of {random40['recipe']['dagger_episodes']} episodes", random40,
         "56% (paper)")]
for arm, r, bar in rows:
    print(f"{arm:>38}: {r['successes']:2d}/{r['episodes']} = {r['success']:4.0%} [{r['wilson_low']:.0%}, "
          f"{r['wilson_high']:.0%}]  failures {r['failures']}  {r['corrective_states']:5d} corrective states  "
          f"{(r['train_s'] + r['eval_s']) / 60:3.0f} min  {bar}")
for name in ("ch4_bench_learn_fixed", "ch4_bench_learn_random", "ch4_bench_learn_pixels"):
    print("regenerate:", artifacts.regenerate_command(f"results/{name}.json"))

# %% [markdown]
# Read the rows together. Control is no longer the problem: without perception the same
# labels, DART and DAgger reach the bar on both seeds (94% and 90%). With pixels the first
# fixed-scene runs failed more than half their episodes, most of them a tipped bottle, and
# yet every DAgger rollout succeeded, even with the oracle driving only a sixteenth of the
# steps (the `dagger` rows of the archived files). The rollouts and the test episodes
# differed in one thing: the rollouts started at the home pose, the tests after a few
# random moves of the arm. So DAgger never visited, and never labelled, the states the
# policy drives into from the starts it is tested on, and its errors there compounded.
# Starting every training episode, demonstrations and DAgger rollouts alike, as the test
# episodes start turned the fixed arm's knocked-over bottles into the rare failure (the
# `tipped` counts of the third and the fifth row), and with the default 6 DAgger rounds
# the fixed arm reaches the 90% bar on both seeds (92% and 96%), though the intervals still
# reach below it and the paper's 97% is not yet met on both.
#
# Over random layouts the pixel policy stays far from the paper's 56%, and the
# demonstrations alone, which is what the paper trained on, do worst of all. Is that a
# network that cannot fit its data, or one that fits it and does not carry it to new
# layouts? Each arm's result holds the answer offline: its step-0 error against the
# oracle's label, on its own training states and on 20 demonstrations on layouts it
# never saw (`step0_error`; a step's label is about 4 cm long).

# %%
for arm, r in (("random, the demonstrations alone", alone), (f"random, {len(random6['dagger'])} rounds", random6)):
    e = r["step0_error"]
    print(f"{arm:>34}: step-0 error {e['train']['xyz_cm']:.2f} cm on its {e['train']['states']} training states, "
          f"{e['heldout']['xyz_cm']:.2f} cm on {e['heldout']['states']} held-out states; "
          f"gripper right {e['train']['gripper']:.0%} / {e['heldout']['gripper']:.0%}")

# %% [markdown]
# Both errors are large, a third of the 4 cm label: the network neither fits its 40
# demonstrations closely nor carries what it fits to new layouts, and the policy trained
# on them alone wins 3 of 50 episodes. DAgger's states are layouts and situations the
# demonstrations never showed: with the default 6 rounds the held-out error falls from
# 1.55 to 1.26 cm and success rises to 36%, twice the 4-round run and well above the
# demonstrations alone, but still short of the paper's 56% (the interval reaches 50%).
# Twice as many DAgger episodes per round, fine-tuned for the same number of steps, did
# no better (26%) and took nearly an hour, beyond the benchmark's budget.
#
# ## Ten opinions about one step: temporal ensembling
#
# Where does a centimetre hurt? Most failed random-layout episodes are a `tipped` bottle:
# near the bottle, a step that is a centimetre off, and off the other way on the next
# frame, walks the fingers into it. The network predicts ten steps, and the paper executes
# only the first (§5.3; the other nine are an auxiliary target). But the trajectory
# predicted one frame ago also said what to do now (its step 1), the one before that its
# step 2, and so on: ten opinions about the same step, made from ten different frames.
# *Temporal ensembling* (Zhao et al. 2023, ACT) executes their mean,
# `bcz_lib.temporal_ensemble.TemporalEnsemble`. The same trained checkpoint, the same 50
# layouts, two ways to execute it:

# %%
rule_step0 = artifacts.load_result("ch4_bench_learn_random_saved_step0")["random"]
rule_mean = artifacts.load_result("ch4_bench_learn_random_saved_ensembled")["random"]
for rule, r in (("step 0 alone (the paper's)", rule_step0), ("mean of the last 10 trajectories", rule_mean)):
    print(f"{rule:>34}: {r['successes']:2d}/{r['episodes']} = {r['success']:4.0%} "
          f"[{r['wilson_low']:.0%}, {r['wilson_high']:.0%}]  failures {r['failures']}")
print("regenerate:", artifacts.regenerate_command("results/ch4_bench_learn_random_saved_ensembled.json"))

# %% [markdown]
# The network is the same; only the execution changed, and most knocked-over bottles are
# gone. That makes temporal ensembling part of the book's default single-task recipe
# (`Recipe.ensemble = 10`, in the DAgger rollouts as in the test episodes; `--ensemble 1`
# restores the paper's rule). The state policy predicts one step and is left as it was.
# The whole protocol with that recipe, every arm side by side, on a seed the recipe was
# never tuned on (271828, picked by someone else):

# %%
bars = {"state": 0.90, "fixed": 0.90, "random": 0.56}


def print_check(result):
    """Each arm of a `bench learn` result against its bar (issue 20's check)."""
    for arm in (a for a in result if a in bars):
        r = result[arm]
        verdict = "meets" if r["success"] >= bars[arm] else "falls short of"
        print(f"{arm:>6} (seed {r['seed']}): {r['successes']:2d}/{r['episodes']} = {r['success']:4.0%} "
              f"[{r['wilson_low']:.0%}, {r['wilson_high']:.0%}], {verdict} the bar of {bars[arm]:.0%}; "
              f"{r['demos']} demos, {r['corrective_states']} corrective states, failures {r['failures']}, "
              f"{(r['train_s'] + r['eval_s']) / 60:.0f} min")


check = artifacts.load_result("ch4_bench_learn_all")
print_check(check)
print("regenerate:", artifacts.regenerate_command("results/ch4_bench_learn_all.json"))

# %% [markdown]
# Over random layouts the pixel policy now passes the paper's 56% (its interval starts at
# 67%), from 40 demonstrations and about 5,000 corrective states, and the knocked-over
# bottle is a rare failure. The step-0 errors are where they were (about 1.2 cm held
# out): the network did not get more precise, its errors stopped adding up. The fixed
# scene falls short of the 90% bar on this seed. Does averaging cost a policy that is
# already precise (the mean lags when the plan switches from descending to closing), or
# is this one layout harder? Two controlled runs answer it:

# %%
fixed_step0 = artifacts.load_result("ch4_bench_learn_all_fixed_step0")["fixed"]
fixed_mean = artifacts.load_result("ch4_bench_learn_fixed_ensemble")["fixed"]
for name, r in (("seed 271828, step 0 alone", fixed_step0), ("seed 271828, ensemble", check["fixed"]),
                ("seed 1, step 0 alone", fixed), ("seed 1, ensemble", fixed_mean)):
    print(f"fixed, {name:>26}: {r['successes']:2d}/{r['episodes']} = {r['success']:4.0%} "
          f"[{r['wilson_low']:.0%}, {r['wilson_high']:.0%}]  failures {r['failures']}")

# %% [markdown]
# The ensemble helps the fixed scene too, on both layouts; seed 271828's layout is simply
# harder (with step 0 alone most of its episodes never grasp the bottle). With seed 1's
# layout the fixed arm now reaches the paper's 97%. The three arms of the check took 49
# minutes side by side, beside another training job for most of it; the protocol's
# budget is 45.

# %% [markdown]
# ## Whose mistakes does DAgger label?
#
# Look at the fixed arm's DAgger rounds on seed 271828 (the `dagger` rows below). With
# β = 0.5 in every round the oracle drives a random half of the steps, and 19 or 20 of the
# 20 rollouts succeed in every round, while the policy alone fails 9 of 50 test episodes.
# An oracle step one moment later corrects each slip before it grows into a failure, so the
# aggregate holds few states of the failures the policy makes on its own: fingers closed
# beside the bottle, and what to do from there (open, rise, centre again). DAgger's own
# schedule lets the policy drive more in every round (Ross et al. 2011 mix with
# β_i = p^(i-1)). Halving β every round (0.5, 0.25, ..., 0.016), with the same number of
# rollouts and training steps, on the same seed:

# %%
halved = {arm: artifacts.load_result(f"ch4_bench_learn_all_{arm}_beta_decay")[arm] for arm in ("fixed", "random")}
for arm in ("fixed", "random"):
    for schedule, r in (("beta 0.5 every round", check[arm]), ("beta halved every round", halved[arm])):
        rounds = " ".join(f"{d['rollout_success']:2d}" for d in r["dagger"])
        print(f"{arm:>6}, {schedule:<24}: {r['successes']:2d}/{r['episodes']} = {r['success']:4.0%} "
              f"[{r['wilson_low']:.0%}, {r['wilson_high']:.0%}]  failures {r['failures']}  "
              f"{r['corrective_states']} corrective states, rollouts won per round {rounds}, "
              f"held-out step-0 error {r['step0_error']['heldout']['xyz_cm']:.2f} cm")
for arm in ("fixed", "random"):
    print("regenerate:", artifacts.regenerate_command(f"results/ch4_bench_learn_all_{arm}_beta_decay.json"))

# %% [markdown]
# With β halved, the rollouts fail more often in the late rounds (the policy drives nearly
# alone) and the aggregate gains about a fifth more states. The fixed arm went from 41 to 45
# of 50, which reaches the 90% bar; the random arm went the other way, from 40 to 34. Neither
# difference is outside the noise of 50 episodes (the intervals overlap widely), so this is
# not evidence that the schedule matters either way over random layouts. The book's recipe
# halves β, as DAgger prescribes and as the fixed scene's failure suggests, and its check
# runs on a seed picked by someone else *after* that choice was made:

# %%
final = artifacts.load_result("ch4_bench_learn_check")
print_check(final)
slowest = max(final[arm]["train_s"] + final[arm]["eval_s"] for arm in ("state", "fixed", "random"))
print(f"all three arms side by side: {slowest / 60:.0f} min (the slowest arm; the budget is 45)")
for arm in ("fixed", "random"):  # where the hand first closed, from each test episode's record
    for outcome in (True, False):
        eps = [e for e in final[arm]["per_episode"] if e["success"] is outcome and e["close_offset_cm"]]
        if eps:
            xy = np.median([np.hypot(*e["close_offset_cm"][:2]) for e in eps])
            z = np.median([e["close_offset_cm"][2] for e in eps])
            print(f"{arm:>6}, {'won' if outcome else 'lost':>4}: {len(eps):2d} episodes closed the hand, median "
                  f"{xy:.1f} cm beside and {z:.1f} cm above the bottle's centre at step "
                  f"{np.median([e['close_step'] for e in eps]):.0f}")
print("regenerate:", artifacts.regenerate_command("results/ch4_bench_learn_check.json"))

# %% [markdown]
# On the seed picked after the recipe was fixed, every arm meets its bar: the state and the
# fixed arm won all 50 episodes (the fixed arm at the paper's 97%; the intervals reach down to
# 93%), and the random arm 36, above the paper's 56% though short of the 80% the book aims at
# beyond the paper. The three arms took 30 minutes side by side, within the 45-minute budget.
# The test episodes' records say what is left over random layouts: the lost episodes closed
# the hand about twice as far from the bottle's centre, and higher, than the won ones, and
# most of them lifted the bottle and then lost it (`dropped`): a grasp a centimetre or two
# off holds the bottle by its edge.

# %% [markdown]
# ## Success against demonstrations: BC, DART, DAgger
#
# Which part of the recipe buys what? The same check (its seed, its 50 test layouts)
# with 10, 20 and 40 demonstrations, made three ways: plain demonstrations (behaviour
# cloning, what App. B trained on), DART demonstrations, and DART plus the six DAgger
# rounds of the recipe; without perception (the state arm) and with pixels over random
# layouts. Each point is one `bcz bench learn` run; the bars are Wilson 95% intervals.

# %%
from bcz_lib.reproduce import CURVE_DEMOS, CURVE_METHODS, curve_result
from bcz_lib.stats import wilson_interval

METHOD_NAMES = {"bc": "behaviour cloning", "dart": "DART", "dagger": "DART + 6 DAgger rounds"}
curves = {arm: {method: [artifacts.load_result(curve_result(arm, method, n))[arm] for n in CURVE_DEMOS]
                for method in CURVE_METHODS} for arm in ("state", "random")}
fig, axes = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
for ax, (arm, title) in zip(axes, (("state", "without perception (state arm)"),
                                   ("random", "pixels, random layouts (random arm)"))):
    for k, (method, points) in enumerate(curves[arm].items()):
        rate = np.array([p["success"] for p in points])
        low, high = np.array([wilson_interval(p["successes"], p["episodes"]) for p in points]).T
        ax.errorbar(np.array(CURVE_DEMOS) * (1 + 0.03 * (k - 1)), 100 * rate,
                    yerr=[100 * (rate - low), 100 * (high - rate)], marker="o", capsize=3, label=METHOD_NAMES[method])
    ax.set_xscale("log")
    ax.minorticks_off()
    ax.set_xticks(CURVE_DEMOS, [str(n) for n in CURVE_DEMOS])
    ax.set_xlabel("demonstrations")
    ax.set_title(title)
axes[1].plot([40], [100 * paper.SIM_SINGLE_TASK["randomised scenes, 40 demos"][0]], "k*", ms=12,
             label="App. B, behaviour cloning")
axes[0].set_ylabel("success over 50 layouts, %")
axes[1].legend(fontsize=8)
plt.tight_layout()
plt.show()
for arm, methods in curves.items():
    for method, points in methods.items():
        print(f"{arm:>6} {method:<7}" + "".join(f"{p['successes']:>4}/{p['episodes']} "
                                                f"({p['demo_states'] + p['corrective_states']:>5} states)"
                                                for p in points))
print("regenerate:", artifacts.regenerate_command(f"results/{curve_result('random', 'bc', 10)}.json"))
random_bc40, random_dagger10 = curves["random"]["bc"][2], curves["random"]["dagger"][0]
assert random_dagger10["successes"] > random_bc40["successes"]  # what the prose below reads
assert random_bc40["wilson_high"] < paper.SIM_SINGLE_TASK["randomised scenes, 40 demos"][0]

# %% [markdown]
# Three readings.
#
# * **DAgger buys the result.** With 10 demonstrations and six rounds of 20 rollouts whose
#   states the oracle labels, the pixel policy wins 26 of 50 random layouts, more than
#   behaviour cloning from 40 demonstrations (18 of 50); without perception 10
#   demonstrations and DAgger already win 49 of 50. The DAgger arms are not equal-data
#   arms: their rollouts add some 6,000 labelled states, collected where the policy goes.
# * **DART noise alone buys little.** A clear gain only for the state policy with 10
#   demonstrations (14 against 3 of 50); everywhere else the two curves are within each
#   other's intervals.
# * **Behaviour cloning from 40 demonstrations, App. B's own protocol, falls short**: 36%
#   [24%, 50%] over random layouts, and App. B's 56% lies above the interval. At equal data
#   our pixel learner is weaker than the paper's (64 px images against about 200, a network a
#   quarter as wide, one CPU core); the corrective labels more than make up for it.

# %% [markdown]
# ## What each change bought
#
# Every row is one controlled change: the same arm, seed, demonstrations budget and test
# layouts, with and without the change (the other rows of this chapter, gathered). The
# p-value is a two-sided two-proportion test; with 50 episodes per arm a difference of less
# than about 10 episodes is within the noise.

# %%
from bcz_lib.stats import two_proportion_p_value

changes = [  # (change, arm, (result without, arm key), (result with, arm key))
    ("DART noise in the 40 demonstrations", "state", curve_result("state", "bc", 40), curve_result("state", "dart", 40)),
    ("six DAgger rounds after them", "state", curve_result("state", "dart", 40), curve_result("state", "dagger", 40)),
    ("DART noise in the 40 demonstrations", "random", curve_result("random", "bc", 40),
     curve_result("random", "dart", 40)),
    ("six DAgger rounds after them (step 0)", "random", "ch4_bench_learn_random_demos_only", "ch4_bench_learn_random"),
    ("six DAgger rounds after them", "random", curve_result("random", "dart", 40), curve_result("random", "dagger", 40)),
    ("40 DAgger episodes per round, not 20 (step 0)", "random", "ch4_bench_learn_random",
     "ch4_bench_learn_random_dagger40"),
    ("temporal ensemble of 10, the same checkpoint", "random", "ch4_bench_learn_random_saved_step0",
     "ch4_bench_learn_random_saved_ensembled"),
    ("temporal ensemble of 10", "fixed", "ch4_bench_learn_all_fixed_step0", "ch4_bench_learn_all"),
    ("beta halved every DAgger round", "fixed", "ch4_bench_learn_all", "ch4_bench_learn_all_fixed_beta_decay"),
    ("beta halved every DAgger round", "random", "ch4_bench_learn_all", "ch4_bench_learn_all_random_beta_decay"),
    ("head camera narrowed from 50 to 40 degrees", "random", "ch4_bench_learn_all_random_beta_decay",
     "ch4_bench_learn_ab_random_fovy40"),
    ("loss weights 100 / 400 / 15, not 100 / 10 / 0.5", "random", "ch4_bench_learn_all_random_beta_decay",
     "ch4_bench_learn_ab_random_loss_balanced"),
    ("twice the training steps (8,000; 3,000 a round)", "random", "ch4_bench_learn_all_random_beta_decay",
     "ch4_bench_learn_ab_random_steps2x"),
]
print(f"{'change':<48} {'arm':>6} {'seed':>10} {'without':>17} {'with':>17} {'p':>6}")
outside_noise = set()
for change, arm, without, with_ in changes:
    a, b = artifacts.load_result(without)[arm], artifacts.load_result(with_)[arm]
    assert a["seed"] == b["seed"] and a["episodes"] == b["episodes"]
    cells = [f"{r['successes']:2d}/{r['episodes']} [{r['wilson_low']:.0%}-{r['wilson_high']:.0%}]" for r in (a, b)]
    p = two_proportion_p_value(a["successes"], a["episodes"], b["successes"], b["episodes"])
    print(f"{change:<48} {arm:>6} {a['seed']:>10} {cells[0]:>17} {cells[1]:>17} {p:6.3f}")
    if p < 0.05:
        outside_noise.add(change)
assert {c.split(" (")[0].split(",")[0] for c in outside_noise} == {
    "six DAgger rounds after them", "temporal ensemble of 10", "loss weights 100 / 400 / 15"}
shares = {name: artifacts.load_result(f"ch4_bench_learn_ab_random_{name}")["random"]["loss_shares"]
          for name in ("fovy40", "loss_balanced")}
for name, share in shares.items():
    print(f"loss shares at the end of training, {name}: " + ", ".join(f"{k} {v:.0%}" for k, v in share.items()))
longer, base = (artifacts.load_result(n)["random"] for n in ("ch4_bench_learn_ab_random_steps2x",
                                                            "ch4_bench_learn_all_random_beta_decay"))
passes = [r["recipe"]["pixel_steps"] * 32 / r["demo_states"] for r in (base, longer)]
print(f"passes over the demonstrations' states: {passes[0]:.0f} (recipe), {passes[1]:.0f} (twice the steps); "
      f"training time {base['train_s'] / 60:.0f} and {longer['train_s'] / 60:.0f} min")
assert round(passes[0]) == 74 and round(passes[1]) == 143 and round(longer["train_s"] / base["train_s"], 1) == 1.5
assert (longer["successes"], base["successes"]) == (36, 34)

# %% [markdown]
# Three changes are outside the noise (p < 0.05): DAgger rounds, for every arm and seed they
# were measured on; the temporal ensemble, for the same checkpoint and for a retrained one;
# and, the wrong way, loss weights that give the three parts comparable shares. With App.
# D's weights xyz carries over 90% of the loss (the first line of shares above: the framing
# run, App. D's weights); weighted so that each part carries a third or so, the rotation, which
# this task barely needs, takes the largest share and success falls from 34 to 22 of 50. App.
# D's weights stay. DART noise, twice the DAgger episodes per round, the β schedule, a
# tighter camera framing (1.6 times the pixels on the table: 38 against 34 of 50) and twice
# the training steps (36 against 34 of 50, in 1.5 times the training time) are not
# distinguishable from no change at 50 episodes; they stay in the recipe (DART and the β
# schedule, as their papers prescribe) or out of it (40 episodes per round and twice the
# steps, each slower; the framing, until a second seed says more) on that footing, not on
# a measured gain. The recipe's 4,000 steps are about 74 passes over the 40 demonstrations'
# states (143 with twice the steps): the arm is not starved of epochs.

# %% [markdown]
# ## Paper vs ours
#
# | | paper (App. D) | this book |
# |---|---|---|
# | torso | ResNet-18, FiLM in every block | the same, pre-activation, from scratch |
# | width / image | 64–512 channels, about 200x200 px crops | 32–256 channels, 64 px (measured choice, above) |
# | heads | xyz, axis-angle, gripper; 10-step trajectory | the same |
# | execution | step 0 of the predicted trajectory | both measured: step 0, and the mean of what the last 10 predictions say about the current step (temporal ensembling, the single-task recipe's default and `bcz eval --ensemble 10`) |
# | loss | Huber / log loss, 100 / 10 / 0.5 | the same |
# | data | 25,877 human demos and interventions, 100 tasks | 400 scripted demos per task, 21 tasks (first policies: 80) |
# | training | days on accelerators | about 3.3 hours per policy on one CPU core, in two legs (first policies: 29 minutes) |
# | 21-task average | one-hot 42%, language 40% | in the table above |
# | App. B single-task check | 97.2% fixed scene (37 demos), 56% random layouts (40 demos), behaviour cloning | 40 demos plus DART and DAgger corrective labels (the oracle): 100% fixed, 72% random, 100% without perception (the check above) |
#
# **An honest reading of the table.** Executed as the paper executes them (step 0), the
# shipped policies reach 22% (one-hot) and 18% (language) averaged over the 21 tasks, about
# half the paper's 42% and 40%. Executed through a temporal ensemble of their last ten
# predictions, the same checkpoints reach 41% and 42% on the same episodes: the paper's
# averages, though the paper's are real-robot numbers on human demonstrations and ours are
# simulated ones on scripted demonstrations, and the execution rule is ours, not the
# paper's. Where no grasp is needed the policies mostly work; they now place the pepper and
# the bottle in the bowl most of the time. Picking up the bowl, dragging it in a circle, the
# wipe and standing the bottle up (at most 1 of 10) still fail. One-hot and language are
# within a point of each other, as in the paper, where the two were 2 points apart. The
# "what we tried" list shows what moved the number: demonstrations and the steps to learn
# from them, priced in CPU hours, and then the execution rule, priced in nothing.

# %% [markdown]
# ## Summary
#
# * FiLM lets one ResNet-18 do many tasks: each block's channels are scaled and shifted by
#   the task embedding.
# * The policy predicts the current action and nine more; the paper executes only the
#   first. Executing the mean of what the last ten predictions say about the current step
#   (temporal ensembling) keeps the same network's hand steady near the bottle, and took the
#   shipped 21-task policies from 22% and 18% to 41% and 42% without training anything.
# * App. B's single-task check, from nothing, with corrective labels (DART demonstrations,
#   DAgger whose oracle share halves every round) and the temporal ensemble: 100% in a fixed
#   scene, 72% over random layouts, 100% for the perception-free arm, on a seed picked by
#   someone else, in 30 minutes (the paper: 97% and 56%).
# * What bought it is DAgger: with 10 demonstrations and six DAgger rounds the pixel policy
#   beats behaviour cloning from 40 (52% against 36% over random layouts); DART noise alone,
#   and behaviour cloning alone, stay below App. B's 56%.
# * The loss weights position, rotation and gripper 100 / 10 / 0.5.
# * `bcz train` writes reproducible, resumable runs; `bcz eval` measures closed-loop success
#   with its standard deviation.

# %% [markdown]
# ## Exercises
#
# **Exercise 4.1 — a FiLM layer.** Write `my_film(h, gamma_beta)`: `h` is a feature map of
# shape `(B, C, H, W)`, `gamma_beta` of shape `(B, 2C)` holds $\gamma$ (first $C$) and
# $\beta$ (last $C$). Return $(1 + \gamma)\,h + \beta$, per channel.

# %%
def my_film(h, gamma_beta):
    # Your code here.
    raise NotImplementedError


exercises.check_film(my_film)

# %% [markdown]
# **Exercise 4.2 — the weighted BC loss.** Write `my_loss(outputs, targets, mask)`.
# `outputs` has `"xyz"` and `"axis_angle"` of shape `(B, 10, 3)` and `"gripper"` logits of
# shape `(B, 10, 1)`; `targets` is `(B, L, 7)` with `L <= 10` (xyz, axis-angle, closure);
# `mask` is `(B, L)` booleans. Score the first `L` predicted steps: Huber ($\delta = 1$)
# averaged over the three xyz components, the same for axis-angle, binary cross-entropy on
# the gripper logit, each averaged over the unmasked (sample, step) pairs; return the scalar
# $100\,\mathcal{L}_\text{xyz} + 10\,\mathcal{L}_\text{aa} + 0.5\,\mathcal{L}_\text{g}$.

# %%
def my_loss(outputs, targets, mask):
    # Your code here: use torch.nn.functional.huber_loss and binary_cross_entropy_with_logits.
    raise NotImplementedError


exercises.check_bc_loss(my_loss)

# %% [markdown]
# **Exercise 4.3 — nested demo counts.** The ablation above trains on "the first 40, 200 or
# 1000 demonstrations": nested subsets, so the arms differ only in how much data they
# see, never in which scenes. Write `my_first_per_task(pairs, n)`: `pairs` is a list of
# `(episode id, task)` in id order; return the ids of the first `n` episodes of every task,
# in id order. (The library's version, `dataset.first_per_task`, is what
# `bcz train --episodes-per-task` uses.)

# %%
def my_first_per_task(pairs, n):
    # Your code here: return a list of ids.
    raise NotImplementedError


exercises.check_first_per_task(my_first_per_task)
