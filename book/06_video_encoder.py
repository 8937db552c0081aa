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
# # Chapter 6 — Telling the robot with a video: human videos and the video encoder
#
# *Paper: §5.1 ("Task Embedding"), App. E (the encoder, its pseudocode, the batch ablation
# `table:video-batch`), App. F (the similarity matrices), App. M (`table:rebuttaltasks`), and
# the video columns of `table:traintasks`, `table:holdouttasks` and `tbl:traintest`.*
#
# **After this chapter you can**
#
# 1. say how a video of a *person* can tell a *robot* what to do, and what the gap between
#    the two embodiments is;
# 2. turn a video into the encoder's input: 20 frames, first and last kept, tiled 4 × 5;
# 3. train the video encoder with BC-Z's two losses and measure it by video accuracy;
# 4. read App. F's similarity matrices and say why the language loss matters;
# 5. condition the policy on videos and compare it with language and one-hot, on training and
#    held-out tasks.

# %% [markdown]
# ## Why a video?
#
# A sentence is the cheapest way to name a task, but not every task is easy to put in words,
# and a person can often *show* a task faster than describe it. BC-Z's second task encoder
# takes a video of a human doing the task and maps it into the same 384-dimensional space as
# the sentence embeddings (§5.1). The policy does not care where its task vector came from: it
# is FiLM-conditioned on a vector, as in chapter 4.
#
# The difficulty is the gap between the person in the video and the robot that must act. In
# the paper the humans filmed themselves with webcams at home and in offices, 5–7× faster than
# the teleoperated robot, with their own hands and their own backgrounds. The simulator's
# counterpart (`bcz_lib.human_videos`): a floating, skin-coloured hand with no arm,
# six "people" with their own skin tones, sleeves and styles, 16 rooms (table, floor, walls,
# light), two webcams per recording at random viewpoints, and a video that keeps one frame in
# five — a person five times faster than the fastest robot operator.

# %%
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering; set before mujoco starts

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, display

from bcz_lib import (artifacts, collect, conditioning, episode_pictures, evaluate, human_videos, language, modes, paper,
                     policy, tasks)
from bcz_lib import video_embeddings, video_training
from bcz_lib import video_encoder as ve
from bcz_lib.exercises import ch6 as exercises
from bcz_lib.stats import format_rate, policies_differ, two_proportion_p_value, wilson_interval

SIZES = modes.sizes()
policy.set_threads(1)
WORK = Path(tempfile.mkdtemp(prefix="bcz_ch06_"))  # nothing is written into book/
print("mode:", modes.mode())

# %% [markdown]
# ## A human video, live
#
# One recording of "place the bottle in the ceramic bowl": person 1 in room 2, filmed by two
# webcams at once. Each view is its own video (the paper: "each viewpoint is treated as a
# different example of the task"). Below each frame is its time at the robot's 10 Hz.

# %%
TASK = "place the bottle in the ceramic bowl"
recording = human_videos.record_human_video(TASK, seed=3, room_id=2, human=1, views=2, image_size=64)
print(f"success {recording.success}; {recording.length + 1} frames per view; the motion took "
      f"{recording.robot_steps} control steps at the robot's pace (5x faster on video); {recording.wall_s:.1f} s")
for view in recording.episodes:
    display(Image(episode_pictures.filmstrip_png(view, frames=8)))

# %% [markdown]
# And the robot doing the same task (a scripted operator of chapter 2),
# from its own head camera: a different body, a different viewpoint, a slower motion.

# %%
collect.collect([TASK], 1, WORK / "robot", workers=1, distractors="1-5", image_size=64, seed=3, progress=False)
from bcz_lib.catalog import Catalog  # noqa: E402
from bcz_lib.episodes import read_episode  # noqa: E402

with Catalog(WORK / "robot" / "catalog.sqlite", create=False) as cat:
    robot_demo = read_episode(cat.abspath(cat.query("SELECT path FROM episodes").dicts()[0]["path"]))
print(f"robot demo: {robot_demo.length + 1} frames, success {robot_demo.success}")
display(Image(episode_pictures.filmstrip_png(robot_demo, frames=8)))

# %% [markdown]
# ## From a video to one image: 20 frames, tiled 4 × 5
#
# The encoder is a 2-D ResNet-18, so the video is made into one image (App. E): 20 frames
# are sub-sampled, always keeping the first and the last (the start and the end state say
# most about the task), and tiled row by row into a 4 × 5 grid. "The 2D convolutions in the
# ResNet [then] perform several layers of temporal convolution." In training the 18 inner
# frames are drawn at random; at test time at a uniform rate. A short video (this one has
# about a dozen frames) repeats some.

# %%
video = recording.episodes[0].images
idx = ve.subsample_indices(len(video), ve.FRAMES)
print("test-time frames:", idx.tolist())
print("a training draw:  ", ve.subsample_indices(len(video), ve.FRAMES, train=True,
                                                 rng=np.random.default_rng(0)).tolist())
tile = ve.tile_frames(video[idx])
fig, ax = plt.subplots(figsize=(5, 4))
ax.imshow(tile)
ax.set_title(f"the encoder's input: {tile.shape[0]} x {tile.shape[1]} px (first frame top left, last bottom right)",
             fontsize=8)
ax.axis("off")
plt.show()

# %% [markdown]
# ## The encoder
#
# `VideoEncoder` (App. E): the tile through a pre-activation ResNet-18 (the policy's blocks,
# without FiLM), mean pool, a 32-unit bottleneck with ReLU ("to restrict the expressivity of
# the embedding"), a linear layer to the language dimension, L2-normalised. Augmentation is
# drawn once per video and applied to every frame: the policy's random crop, left-right and
# up-down reflections, photometric jitter. The paper tiles full-size frames into a full-width
# ResNet-18 on 18 GPUs; the book's default tiles 32 px frames into a width-16 ResNet-18,
# which trains on one CPU core.

# %%
shipped_encoder, encoder_info = ve.load_video_encoder(artifacts.data_path("encoders/video_encoder.safetensors"))
n_params = sum(p.numel() for p in shipped_encoder.parameters())
print(f"width {shipped_encoder.config.width}, {shipped_encoder.config.frame_size} px frames, {n_params:,} parameters; "
      f"a forward pass of one video takes {ve.forward_ms(shipped_encoder.config, iters=5):.1f} ms")
print(f"trained {encoder_info['step']} steps with the {encoder_info['loss']!r} loss (BC + language), commit "
      f"{str(encoder_info['commit'])[:10]}")

# %% [markdown]
# What does the shipped encoder make of the video we just recorded? Its embedding, compared
# with the sentence embeddings of the 100 training tasks:

# %%
sentences = language.SentenceEncoder()
train_sentences = [t.sentence for t in tasks.train_tasks()]
table = sentences.embed(train_sentences)
for i, view in enumerate(recording.episodes):
    z = ve.embed_videos(shipped_encoder, [view.images])[0]
    cos = table @ z / np.linalg.norm(table, axis=1)
    best = np.argsort(-cos)[:3]
    print(f"view {i}: nearest sentences", ", ".join(f"{train_sentences[j]!r} ({cos[j]:.2f})" for j in best))

# %% [markdown]
# ## Training the encoder (App. E)
#
# BC-Z's pseudocode: sample a batch of tasks with replacement; for each, one human video and
# one robot demonstration. The loss has three terms,
#
# $$\mathcal{L} = \mathcal{L}_\text{BC}\big(\pi(a \mid s, z_h)\big) + D_\text{cos}(z_h, z_\ell) + D_\text{cos}(z_r, z_\ell),
# \qquad D_\text{cos}(a, b) = 1 - \frac{a \cdot b}{\lVert a\rVert\,\lVert b\rVert},$$
#
# the behaviour-cloning loss of a policy conditioned on the *human* video's embedding $z_h$
# (the policy is trained alongside), and the cosine distance of the human and of the robot
# video embeddings to the task's sentence embedding $z_\ell$. The language terms pull both
# embodiments' videos to the same point — the sentence — which is what bridges the gap. Then
# BC-Z discards the co-trained policy: each task's vector is the mean embedding of 10 of its
# videos, and a fresh policy is trained on these frozen vectors (plus the usual N(0, 0.1) noise).
#
# A run you can watch, with the language terms only (no BC, so no labelled states needed), on
# a few live-recorded videos of three tasks: the same `VideoTrainer` the real runs use.

# %%
small_tasks = [TASK, "knock the bottle over", "pick up the ceramic cup"]
human_videos.collect_human_videos(small_tasks, 4, WORK / "human", workers=1, image_size=64, seed=0, progress=False)
collect.collect(small_tasks, 2, WORK / "robot_small", workers=1, distractors="1-5", image_size=64, seed=0,
                progress=False)
small = video_training.train_video_encoder({"robot_catalog": str(WORK / "robot_small" / "catalog.sqlite"),
                                            "human_catalog": str(WORK / "human" / "catalog.sqlite"), "loss": "language",
                                            "batch_tasks": 3, "steps": 10 if modes.is_quick() else 200,
                                            "checkpoint_every": 0, "out": str(WORK / "encoder"), "threads": 1,
                                            "progress": False}, language=sentences)
print(f"{small.step} steps in {small.wall_s:.1f} s; loss {small.losses[0]:.3f} -> {small.losses[-1]:.3f}")
assert np.isfinite(small.losses).all() and small.encoder_path.exists()

# %% [markdown]
# The shipped encoder is the same code at full size (`bcz reproduce --stage train-video-bcz`):
# the human videos of the 100 training tasks (16 per task; 4 more per task are held out for
# accuracy), the 3,972 successful robot demonstrations of chapter 7 (40 per task were
# recorded), the BC term through a width-16 FiLM policy, 16 tasks per batch, learning rate
# 1e-3, 5,000 steps. Its loss curve, term by term (every 50th step), and the cosine term an
# encoder would reach by embedding every video as the average of the 100 sentences:

# %%
runs = {name: artifacts.load_result(f"ch6_encoder_{name}") for name in
        ("bcz", "language_task", "language_50-50", "language_uniform", "tecnet")}
bcz_run = runs["bcz"]
print("made by:", bcz_run["command"])
print(f"{bcz_run['human_videos']} human and {bcz_run['robot_videos']} robot videos, {bcz_run['wall_s'] / 60:.0f} min")
fig, ax = plt.subplots(figsize=(6, 3))
steps = [r["step"] for r in bcz_run["curve"]]
for part in ("bc", "lang_human", "lang_robot"):
    ax.plot(steps, [r[part] for r in bcz_run["curve"]], label=part)
unit = table / np.linalg.norm(table, axis=1, keepdims=True)
average = unit.mean(axis=0) / np.linalg.norm(unit.mean(axis=0))
baseline = float(1 - (unit @ average).mean())  # a cosine term when every video is embedded as the average sentence
ax.axhline(baseline, ls="--", color="gray", label=f"the average sentence ({baseline:.2f})")
ax.set_xlabel("step")
ax.set_ylabel("loss term")
ax.set_yscale("log")
ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# ## Video accuracy and the batch ablation (`table:video-batch`)
#
# Video accuracy: a held-out video of a training task is right when its embedding is closer
# to its own task's sentence than to any other of the 100 (chance: 1%). The paper's ablation
# drops the BC term and changes only how a batch is drawn: tasks first, then one human and
# one robot video each (the baseline); 50% human and 50% robot videos drawn from all tasks;
# or videos drawn uniformly. Each row here is one 5,000-step run, the same seed and data
# (`train-video-language-*`); the accuracy is over the 394 held-out videos whose recording
# succeeded.

# %%
print(f"{'encoder':<44}{'ours':>8}{'paper':>8}")
rows = [("BC + language (BC-Z), tasks then 1 + 1", "bcz", None),
        ("language only, tasks then 1 + 1", "language_task", paper.VIDEO_BATCH["task"]),
        ("language only, 50% human + 50% robot", "language_50-50", paper.VIDEO_BATCH["50-50"]),
        ("language only, uniform over videos", "language_uniform", paper.VIDEO_BATCH["uniform"]),
        ("BC + contrastive (TecNet), no language", "tecnet", None)]
for label, name, ref in rows:
    acc = runs[name]["video_accuracy"]
    print(f"{label:<44}{100 * acc:>7.1f}%{'' if ref is None else f'{100 * ref:.0f}%':>8}")
n_val, p_val = runs["bcz"]["val_videos"], runs["language_task"]["video_accuracy"]
print(f"({n_val} held-out videos: at {100 * p_val:.0f}% one std of an accuracy is "
      f"{100 * np.sqrt(p_val * (1 - p_val) / n_val):.1f} points)")

# %% [markdown]
# ## Why so low? The accuracy taken apart
#
# Before training longer, `bcz train-video diagnose` (stage `diagnose-video`) asks the shipped
# encoder where it fails: on the videos it was trained on as well as on held-out ones, human
# and robot apart, and whether a task fails more when its sentence sits close to another
# (each accuracy with its count and 95% Wilson interval; "centroid" names a held-out video by
# the nearest mean *training-video* embedding of a task instead of the nearest sentence).

# %%
diag = artifacts.load_result("ch6_video_diagnosis")
print("made by:", diag["command"])
print(f"chance {100 * diag['chance']:.0f}% (1 in {diag['candidates']} sentences)")
print(f"{'videos':<13}{'task':>22}{'skill':>8}{'family':>8}{'top 5':>8}{'centroid':>10}")
for name, s in diag["sets"].items():
    c, cen = s["accuracy"], diag["centroid"].get(name)
    centroid = "" if cen is None else f"{100 * cen['accuracy']:.1f}%"
    print(f"{name:<13}{100 * c['accuracy']:>6.1f}% [{100 * c['low']:4.1f}, {100 * c['high']:4.1f}] {c['n']:>4}"
          f"{100 * s['skill']['accuracy']:>7.0f}%{100 * s['family']['accuracy']:>7.0f}%{100 * s['top5']['accuracy']:>7.0f}%"
          f"{centroid:>10}")
for name in ("human_train", "human_val"):
    pp = diag["sets"][name]["pick_place"]
    print(f"{name}, its {pp['videos']} pick-and-place videos: the right object {100 * pp['object']['accuracy']:.0f}% "
          f"(chance {100 * pp['object_chance']:.0f}%), the right target {100 * pp['target']['accuracy']:.0f}% "
          f"(chance {100 * pp['target_chance']:.0f}%)")
pp = diag["sets"]["human_train"]["pick_place"]
assert (pp["object"]["correct"], pp["object"]["n"], pp["target"]["correct"]) == (113, 1110, 311)
assert pp["object"]["low"] < pp["object_chance"] < pp["object"]["high"] and pp["target"]["low"] > 2 * pp["target_chance"]
sp = diag["spread"]
print(f"cosine distance between two of the 100 sentences: mean {sp['sentences']['mean_distance']:.2f}, "
      f"min {sp['sentences']['min_distance']:.3f}; between two tasks' mean training-video embeddings (human): mean "
      f"{sp['task_means']['human_train']['mean_distance']:.3f}, min {sp['task_means']['human_train']['min_distance']:.1e}")
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
rows_t = [r for r in diag["per_task"] if r["train_n"]]
axes[0].scatter([r["nearest_cos"] for r in rows_t], [r["train_correct"] / r["train_n"] for r in rows_t], s=12)
r = diag["correlation"]["train"]
axes[0].set(xlabel="cosine of the task's sentence to its nearest other sentence", ylabel="accuracy, training videos",
            title=f"per task: Pearson {r['pearson']:.2f}, Spearman {r['spearman']:.2f} ({r['n']} tasks)")
for name, curve in diag["averaged"].items():
    ks = sorted(curve, key=int)
    axes[1].errorbar([int(k) for k in ks], [100 * curve[k]["accuracy"] for k in ks],
                     yerr=[[100 * (curve[k]["accuracy"] - curve[k]["low"]) for k in ks],
                           [100 * (curve[k]["high"] - curve[k]["accuracy"]) for k in ks]], marker="o", capsize=3, label=name)
axes[1].axhline(100 * diag["chance"], ls="--", color="gray", label="chance")
axes[1].set(xscale="log", xlabel="videos averaged into one embedding", ylabel="accuracy (%)")
axes[1].legend(fontsize=7)
plt.show()

# %% [markdown]
# The encoder is not over-fitting and not stuck at the human-to-robot gap: it is as wrong on
# the videos it was trained on as on held-out ones, and as wrong on robot videos as on human
# ones. Nor is regression onto close sentences what limits it: tasks whose sentence has a near
# neighbour are not the ones that fail (the correlation is weak and of the other sign), and
# naming a video by the nearest mean *training-video* embedding does no better than naming it
# by the nearest sentence. The features themselves do not separate the tasks: a task's mean
# embedding is about a tenth as far from the others as the sentences are from each other, and
# the nearest sentence has the right skill three times in four and the right family nine in
# ten, but rarely the right object. Most of the 100 tasks (70) are pick-and-place, which differ
# only by the object picked and where it goes: of those training videos the nearest sentence
# names the right target 28% of the time (chance 11%), and the right object 10%, which is
# chance (a pick-and-place sentence drawn at random names it 10% of the time). The encoder
# sees where things go, and not at all which thing is moved. Four tasks (the towel in the purple bowl or the plastic cup,
# wiping the purple bowl with the towel, the ceramic cup in the ceramic bowl) take most of the
# right answers, and 93 of the 100 tasks get none of their training videos right; averaging
# more videos does not fix an error that is not noise.

# %% [markdown]
# ## Would more videos per task help? A probe
#
# The paper had about 190 human videos per task; we have 16. A probe asks whether that is
# what holds the encoder back, at a size that trains in minutes: ten training tasks (drawn
# at random, among them pairs that differ only by the object, such as the apple in the red
# bowl or in the plastic cup), recorded 100 times each in another seed's rooms, 20 of them
# held out (`bcz reproduce --stage human-videos-probe`). The paper's encoder (language and
# BC losses, task batches) trains 2,000 steps on the same robot demonstrations with either
# the first 16 or all (about 80) human training videos of each task (stages
# `train-video-probe-16`, `train-video-probe-80`), and names each held-out video by its
# nearest sentence among the 100, every 250 steps. One change between the arms: how many
# human videos each task has.

# %%
probe = {n: artifacts.load_result(f"ch6_probe_{n}") for n in (16, 80)}


def plot_probe_curves(arms: dict, title: str, step: int | None = None) -> dict:
    """Each probe run's held-out video accuracy against its steps; prints (and returns) the videos it names
    right at ``step`` (default: its last), with the Wilson interval."""
    fig, ax = plt.subplots(figsize=(6, 3.2))
    right_at = {}
    for label, doc in arms.items():
        curve = {r["step"]: r["video_accuracy"] for r in doc["accuracy_curve"]}
        ax.plot(list(curve), [100 * a for a in curve.values()], marker="o", label=label)
        at = doc["step"] if step is None else step
        right_at[label] = right = round(curve[at] * doc["val_videos"])
        low, high = wilson_interval(right, doc["val_videos"])
        print(f"{label:<52} step {at:,}: {right}/{doc['val_videos']} = {100 * right / doc['val_videos']:.0f}% "
              f"[{100 * low:.0f}, {100 * high:.0f}]  ({doc['wall_s'] / 60:.0f} min for {doc['step']:,} steps)")
    ax.axhline(10, ls="--", color="gray", label="chance among the ten trained tasks")
    ax.set(xlabel="training step", ylabel="held-out video accuracy (%)", title=title)
    ax.legend(fontsize=7)
    plt.show()
    return right_at


plot_probe_curves({f"{n} human videos per task": probe[n] for n in (16, 80)}, "the probe's ten tasks")
print("regenerate:", artifacts.regenerate_command("results/ch6_probe_80.json"))
assert [round(probe[n]["video_accuracy"] * probe[n]["val_videos"]) for n in (16, 80)] == [30, 68]
assert probe[16]["val_videos"] == probe[80]["val_videos"] == 196 and probe[80]["human_videos"] == 790
assert probe[16]["step"] == probe[80]["step"] == 2000
curves = [{r["step"]: r["video_accuracy"] for r in probe[n]["accuracy_curve"]} for n in (16, 80)]
assert curves[0].keys() == curves[1].keys() and all(curves[1][k] > curves[0][k] for k in curves[0])

# %% [markdown]
# Five times the human videos per task more than doubles the held-out accuracy at the same
# number of steps: 68 of 196 held-out videos (35%) against 30 (15%), and the 80-video arm was
# ahead at every evaluation from the first. The encoder is trained towards ten sentences, so
# a guess among those ten would be right one time in ten: sixteen videos per task (eight
# recordings, two webcams each, in some of the 16 rooms) barely beat it. This is consistent
# with too few videos to learn what the task is rather than where it was filmed (the paper
# had about 190 per task), though with 40 recordings per task the larger arm has also seen
# most tasks in most rooms, which the probe does not tell apart. The next step is to record
# about 190 for all 100 training tasks and retrain the reference encoder; this probe is ten
# tasks, not the 100-task measure.

# %% [markdown]
# ## Is it the tile, or the BC term? Two more probes
#
# Two other suspects. The tile gives each frame 32 px, and the network's first layers halve
# it twice before the first residual block, so a small object is a pixel or two there. And
# the BC term pulls on the encoder too, back through the co-trained policy. Two runs on the
# probe's ten tasks and all its 80 human videos per task take the BC term away (the language
# loss alone, three times faster a step) and differ from each other in one thing only: the
# side of each tiled frame, 32 or 64 px (stages `train-video-probe-res-32` and `-64`; the same
# seed, batches, learning rate and 1,500 steps). The 80-video arm above, with both losses, is
# the third curve: the same data and settings with the BC term, so at step 1,500 it differs
# from the 32 px run by that term alone.

# %%
res = {f: artifacts.load_result(f"ch6_probe_res_{f}") for f in (32, 64)}
arms = {"language loss, 32 px frames": res[32], "language loss, 64 px frames": res[64],
        "language + BC loss, 32 px (the 80-video arm above)": probe[80]}
k32, k64, kbc = plot_probe_curves(arms, "the probe's ten tasks, 80 videos each", step=1500).values()
p_size, p_bc = two_proportion_p_value(k32, 196, k64, 196), two_proportion_p_value(k32, 196, kbc, 196)
print(f"32 vs 64 px: p = {p_size:.2f}; language alone vs language + BC: p = {p_bc:.1e}")
dead = diag["bottleneck"]
print(f"the shipped encoder's bottleneck: {dead['dead']} of its {dead['units']} units never active on its "
      f"{diag['videos'][dead['set']]} human training videos")
assert (k32, k64, kbc) == (97, 85, 58) and res[32]["val_videos"] == res[64]["val_videos"] == 196
assert round(p_size, 2) == 0.22 and p_bc < 1e-4 and res[64]["wall_s"] > 4 * res[32]["wall_s"]
assert (dead["dead"], dead["units"]) == (14, 32)

# %% [markdown]
# Neither the tile nor its size is what holds the encoder back. With frames twice as large,
# four times the pixels, the language loss names 85 of the 196 held-out videos after 1,500
# steps (43%), against 97 (49%) at 32 px (p = 0.22), in four times the wall time: for these
# ten tasks, which differ mostly by skill, 32 px frames show enough (whether they show which
# object is moved is the object probe's question, below). The BC term is another matter.
# The same data, seed and settings with the paper's two losses name 58 (30%) at that step,
# against 97 with the language loss alone (p < 0.001). The paper found that the end-to-end
# term alone learns poor embeddings (§5.1); here, beside the language term, it also slows
# the encoder's learning of *which* task it sees. Each encoder run now records how hard each
# loss term pulls on the encoder (`encoder_gradients` in its result: the norm of the term's
# gradient on the encoder's weights). One more observation from the shipped encoder: 14 of
# its 32 bottleneck units never fire on any of its training videos, so its embedding lives
# in 18 dimensions. The paper's 32-unit layer "restricts the expressivity" on purpose; whether
# the learning rate of 1e-3 is what killed the other units is not measured here.
#
# So the 100-task encoder was held back by too few videos per task (16), a number of steps
# that showed each task to it only about 800 times (5,000 steps of 16 tasks), and, for the
# paper's encoder, the BC term beside the language term. The probe reached 49% with 80 videos
# per task and each task seen about 2,400 times. The next two sections follow what the
# diagnosis points at: which object the hand moves, and the paper's volume of videos on all
# 100 tasks.

# %% [markdown]
# ## Which object? A probe where only the objects differ
#
# The diagnosis above found the shipped encoder at chance on the object of a pick-and-place
# video. The first probe's ten tasks differ mostly by skill, so it could not show that. A
# second probe takes ten pick-and-place tasks (drawn at random among the 70; stages
# `train-video-probe-object-*`), where only the object picked and the place it goes tell the
# tasks apart, with 80 of the new human videos per task (next section), the language loss
# alone and 1,500 steps, and changes one thing per arm. One arm doubles the side of each tiled
# frame, from 32 to 64 px, the size the videos were recorded at. The other, beyond the paper,
# changes the loss. The cosine regression of App. E asks each video to land *on* its sentence,
# so an encoder unsure which of several close sentences it sees is best off landing between
# them, where the nearest sentence can be any of them. The extra arm (`--loss
# sentence-softmax`) asks instead that the own sentence be the *nearest* of the 100 training
# sentences: a cross-entropy over their cosines divided by 0.05. Each arm names the 100
# held-out videos of its ten tasks by the nearest of the 100 sentences.

# %%
obj = {a: artifacts.load_result(f"ch6_probe_object_{a}") for a in ("32", "64", "softmax")}
k_obj = plot_probe_curves({"language loss, 32 px frames": obj["32"], "language loss, 64 px frames": obj["64"],
                           "sentence softmax (beyond the paper), 32 px": obj["softmax"]},
                          "ten pick-and-place tasks, 80 videos each")
k32o, k64o, kso = k_obj.values()
n_obj = obj["32"]["val_videos"]
p_obj_size, p_obj_loss = (two_proportion_p_value(k32o, n_obj, k, n_obj) for k in (k64o, kso))
print(f"32 vs 64 px: p = {p_obj_size:.2f}; cosine regression vs sentence softmax: p = {p_obj_loss:.3f}")
print("regenerate:", artifacts.regenerate_command("results/ch6_probe_object_softmax.json"))
assert (k32o, k64o, kso) == (28, 25, 46) and n_obj == obj["64"]["val_videos"] == obj["softmax"]["val_videos"] == 100
assert p_obj_size > 0.5 and p_obj_loss < 0.01 and obj["64"]["wall_s"] > 3 * obj["32"]["wall_s"]
assert set(obj["32"]["tasks"]) == set(obj["softmax"]["tasks"]) == set(obj["64"]["tasks"])

# %% [markdown]
# On tasks that differ by object, the regression names 28 of the 100 held-out videos after
# 1,500 steps, well above a guess among the ten (10%) but far below the first probe's 49%.
# Four times the pixels do not help: 25 of 100, in almost four times the wall time (the
# 64 px run shared the cores with other runs). The loss does: with the same network, data,
# batches and steps, the sentence softmax names 46 (p < 0.01), and it was still rising at
# the last evaluation. So the regression target is part of what holds the encoder back
# where tasks differ by one word. These are ten tasks and one seed each; the softmax is our
# change, not the paper's, and the next section's 100-task run of it is the test that counts.

# %% [markdown]
# ### Is it the steps? The softmax arm three times as long
#
# Stage `train-video-probe-object-softmax-long` runs the softmax arm again, everything the
# same, for 4,500 steps instead of 1,500. With the same seed and a constant learning rate it
# is the same run up to step 1,500; after that, does the accuracy keep rising? For scale: an
# encoder that knew where each video's object goes but guessed which of the ten tasks with
# that target it is would name this many of the held-out videos:

# %%
obj["softmax-long"] = artifacts.load_result("ch6_probe_object_softmax-long")
targets = [tasks.get_task(s).target for s in obj["softmax"]["tasks"]]
target_only = np.mean([1 / targets.count(t) for t in targets])
print(f"knowing the target, guessing the object among the ten tasks: {100 * target_only:.0f}%")
plot_probe_curves({"sentence softmax, 1,500 steps": obj["softmax"], "the same run, 4,500 steps": obj["softmax-long"]},
                  "ten pick-and-place tasks: the softmax arm, run longer")
long_curve = {r["step"]: round(r["video_accuracy"] * n_obj) for r in obj["softmax-long"]["accuracy_curve"]}
assert all(long_curve[r["step"]] == round(r["video_accuracy"] * n_obj) for r in obj["softmax"]["accuracy_curve"])
late = [k for step, k in long_curve.items() if step >= 2000]
print(f"from step 2,000 on: {min(late)} to {max(late)} of {n_obj}, mean {np.mean(late):.0f}; "
      f"1,500 vs 4,500 steps: p = {two_proportion_p_value(kso, n_obj, long_curve[4500], n_obj):.2f}")
assert long_curve[1500] == kso == 46 and long_curve[4500] == 47 and (min(late), max(late)) == (36, 49)
assert round(100 * target_only) == 70 and obj["softmax-long"]["config"]["steps"] == 3 * obj["softmax"]["config"]["steps"]

# %% [markdown]
# It levels off (the two curves coincide up to step 1,500). From step 2,000 to 4,500 the
# softmax arm names between 36 and 49 of the 100 held-out videos, 47 at the end against 46 at
# step 1,500: three times the steps buy nothing here. It stays below what knowing the target
# alone would give (70). On ten tasks, with 80 videos each and 30 to 90 passes over them, more
# steps are not what the encoder lacks; what it lacks is, we think, the object: on all 100
# tasks the diagnosis below finds the regression encoder learning the target and missing the
# object.

# %% [markdown]
# ### Or is it memorising? Its training videos against new ones
#
# While the held-out accuracy levels off, the training loss goes on falling. Stage
# `diagnose-video-probe-object-softmax-long` takes the 4,500-step encoder apart as the
# diagnosis above took the shipped one, on its ten tasks only: the 800 human videos it
# trained on, the 100 held out, and robot demonstrations of the same tasks (the first 4 of
# the robot demos per task it trained on, and 2 held out per task). Each is still named
# among all 100 sentences.

# %%
dlong = artifacts.load_result("ch6_video_diagnosis_probe_object_softmax-long")
print("made by:", dlong["command"][:120], "...")
curve = obj["softmax-long"]["curve"]  # the training loss every 50 steps, one batch each
loss_steps, loss_human = np.array([r["step"] for r in curve]), np.array([r["softmax_human"] for r in curve])
window = lambda lo, hi: loss_human[(loss_steps > lo) & (loss_steps <= hi)].mean()  # noqa: E731
fig, ax = plt.subplots(figsize=(6, 3.2))
ax.plot(loss_steps, loss_human, color="C0", alpha=0.35)
ax.plot(loss_steps[4:], np.convolve(loss_human, np.ones(5) / 5, "valid"), color="C0", label="mean of 5")
ax.set(xlabel="step", ylabel="training loss, human videos (nats)")
ax2 = ax.twinx()
ax2.plot(list(long_curve), [100 * k / n_obj for k in long_curve.values()], "o-", color="C1", ms=3,
         label="held-out videos (every 250 steps)")
train_rate = dlong["sets"]["human_train"]["accuracy"]["accuracy"]
ax2.plot([curve[-1]["step"]], [100 * train_rate], "*", color="C3", ms=10, label="its training videos, at the end")
ax2.set(ylim=(0, 100))
ax2.set_ylabel("human videos named right (%)", color="C1")
ax2.legend(fontsize=7, loc="lower right")
plt.title("the object probe's softmax arm: the loss falls on, the held-out accuracy levels off", fontsize=9)
plt.show()
for name in ("human_train", "human_val", "robot_train", "robot_val"):
    c, pp = dlong["sets"][name]["accuracy"], dlong["sets"][name]["pick_place"]
    print(f"{name:<12} {format_rate(c['correct'], c['n'])}   right object {pp['object']['correct']}/{pp['videos']}, "
          f"right target {pp['target']['correct']}/{pp['videos']}")
tr_l, va_l = (dlong["sets"][k]["accuracy"] for k in ("human_train", "human_val"))
p_memo = two_proportion_p_value(tr_l["correct"], tr_l["n"], va_l["correct"], va_l["n"])
cfg_long = obj["softmax-long"]["config"]
passes_probe = cfg_long["steps"] * cfg_long["batch_tasks"] / obj["softmax-long"]["human_videos"]
print(f"training vs held-out human videos: p = {p_memo:.1e}; training loss, steps 1,501-2,000: "
      f"{window(1500, 2000):.2f}, steps 4,001-4,500: {window(4000, 4500):.2f}; "
      f"{passes_probe:.0f} passes over each training video")
assert set(dlong["only_tasks"]) == set(obj["softmax-long"]["tasks"]) and dlong["human_per_task"] == 80
assert (tr_l["correct"], tr_l["n"], va_l["correct"], va_l["n"]) == (641, 800, 47, 100) and p_memo < 1e-6
assert va_l["correct"] == long_curve[4500]  # the diagnosis names the held-out videos as the run's own evaluation did
assert dlong["sets"]["human_val"]["pick_place"]["target"]["correct"] == 62
rv = dlong["sets"]["robot_val"]["accuracy"]
assert (rv["correct"], rv["n"]) == (16, 20) and window(4000, 4500) < 0.75 * window(1500, 2000)
assert round(passes_probe) == 90 and dlong["encoder_step"] == 4500 and dlong["encoder_commit"] == obj["softmax-long"]["commit"]

# %% [markdown]
# It over-fits: after about 90 passes over each training video it has learnt those videos
# far better than the task. It names 80% of the human videos it trained on and 47% of new
# ones of the same ten tasks. Even the place things go, which the 100-task encoders below
# learn first, is right on only 62 of the 100 new videos. New *robot* demonstrations of the
# same tasks are named 16 times in 20 (only 20 videos). A difference we think matters: the
# robot's demonstrations are all filmed by its one head camera, while every human recording
# happens in one of 16 rooms and is filmed by two webcams at random viewpoints, 0.75 to
# 1.2 m from the table, and 80 videos per task may not cover that variety. Two arms below
# test two guesses: more pixels per frame, and all 180 videos per task.

# %% [markdown]
# ### More pixels: the softmax arm at 64 px frames
#
# The regression at 64 px did no better than at 32 px after 1,500 steps (25 against 28,
# above), but the softmax arm was still rising at 1,500 steps and levels off only later.
# Given as long, does it gain from four times the pixels? Stages
# `train-video-probe-object-softmax-64-1`, `-64-2` and `-64` run the 4,500-step softmax arm
# again with 64 px frames, the size the videos were recorded at, in three parts of 1,500
# steps (a 64 px step costs two to four 32 px ones here), and
# `diagnose-video-probe-object-softmax-64` takes the result apart as above.

# %%
def against_softmax_long(arm: str, labels: tuple[str, str], title: str) -> tuple[dict, dict]:
    """Load an object-probe arm and its diagnosis, plot it beside softmax-long; return the diagnosis and its
    curve (held-out videos named right, by step)."""
    obj[arm] = artifacts.load_result(f"ch6_probe_object_{arm}")
    plot_probe_curves({labels[0]: obj["softmax-long"], labels[1]: obj[arm]}, title)
    return (artifacts.load_result(f"ch6_video_diagnosis_probe_object_{arm}"),
            {r["step"]: round(r["video_accuracy"] * n_obj) for r in obj[arm]["accuracy_curve"]})


d64, curve64 = against_softmax_long("softmax-64", ("sentence softmax, 32 px frames", "sentence softmax, 64 px frames"),
                                    "ten pick-and-place tasks: the softmax arm at two frame sizes")
behind = [step for step in curve64 if curve64[step] < long_curve[step]]
late_steps = [step for step in curve64 if step >= 3250]
late32, late64 = ([c[step] for step in late_steps] for c in (long_curve, curve64))
p_px = two_proportion_p_value(long_curve[4500], n_obj, curve64[4500], n_obj)
print(f"at step 1,500: 32 px {long_curve[1500]}, 64 px {curve64[1500]}; from step 3,250 on: 32 px {min(late32)}-"
      f"{max(late32)} (mean {np.mean(late32):.1f}), 64 px {min(late64)}-{max(late64)} (mean {np.mean(late64):.1f})")
print(f"at step 4,500: {long_curve[4500]} vs {curve64[4500]} of {n_obj}, p = {p_px:.2f}")
print(f"64 px behind 32 px at steps {behind}; 64 px's run took {obj['softmax-64']['wall_s'] / 60:.0f} min, "
      f"32 px's {obj['softmax-long']['wall_s'] / 60:.0f}")
for name, d in (("32 px", dlong), ("64 px", d64)):
    tr, va = (d["sets"][k]["accuracy"] for k in ("human_train", "human_val"))
    pp = d["sets"]["human_val"]["pick_place"]
    print(f"{name}: training videos {format_rate(tr['correct'], tr['n'])}, held out {format_rate(va['correct'], va['n'])}"
          f"; held out, right target {pp['target']['correct']}, right object {pp['object']['correct']}")
    assert all(d["sets"][k]["pick_place"]["object"]["correct"] == d["sets"][k]["accuracy"]["correct"]
               for k in ("human_train", "human_val"))  # the right object only ever came with the right target
assert (long_curve[1500], curve64[1500], long_curve[4500], curve64[4500]) == (46, 28, 47, 55) and 0.2 < p_px < 0.3
assert (min(late64), max(late64), min(late32), max(late32)) == (52, 61, 46, 49) and min(late64) > max(late32)
assert max(behind) == 2250 and len([step for step in curve64 if step <= 2250 and step not in behind]) == 1
assert set(d64["only_tasks"]) == set(obj["softmax-64"]["tasks"]) and d64["human_per_task"] == 80
assert d64["encoder_step"] == 4500 and d64["encoder_commit"] == obj["softmax-64"]["commit"]
tr64, va64 = (d64["sets"][k]["accuracy"] for k in ("human_train", "human_val"))
assert (tr64["correct"], tr64["n"], va64["correct"]) == (677, 800, 55) and va64["correct"] == curve64[4500]
assert d64["sets"]["human_val"]["pick_place"]["target"]["correct"] == 69 and obj["softmax-64"]["config"]["frame_size"] == 64
assert (round(obj["softmax-64"]["wall_s"] / 60), round(obj["softmax-long"]["wall_s"] / 60)) == (100, 42)

# %% [markdown]
# The larger frames start slower: behind at every evaluation but one up to step 2,250 (28
# against 46 at step 1,500), ahead at every one from step 2,500. From step 3,250 to the end
# the 64 px arm names 52 to 61 of the 100 held-out videos at each evaluation, the 32 px one
# 46 to 49. At the last step alone it is 55 against 47, p = 0.26: one seed, and the six late
# evaluations score the same 100 videos, so this is a lead, not a proven difference.
# Wherever either arm is wrong, the object is wrong (every video named with the right
# object is named right outright); the place is right more often, for 69 of the 100 new
# videos at 64 px and 62 at 32 px. The gap between the videos it trained on and new ones
# stays: 85% against 55%. So the pixels appear to be part of what the encoder lacks, and
# they come slowly and dear: the 64 px run took 100 minutes against 42 (other runs shared
# the cores).

# %% [markdown]
# ### More videos: the softmax arm on all 180 videos per task
#
# The other guess: 80 videos per task are too few to cover 16 rooms and random webcams.
# Stage `train-video-probe-object-softmax-180` runs the 32 px, 4,500-step softmax arm again
# on all of the (about) 180 training videos per task, everything else the same, and
# `diagnose-video-probe-object-softmax-180` takes it apart.

# %%
d180, curve180 = against_softmax_long("softmax-180", ("sentence softmax, 80 videos per task",
                                                     "sentence softmax, 180 videos per task"),
                                      "ten pick-and-place tasks: the softmax arm on more videos")
late180 = [curve180[step] for step in late_steps]
print(f"from step 3,250 on: 80 per task {min(late32)}-{max(late32)}, 180 per task {min(late180)}-{max(late180)}")
rows = {"80 per task, 32 px": dlong, "80 per task, 64 px": d64, "180 per task, 32 px": d180}
print(f"{'':<22}{'training videos':>22}{'held out':>18}{'gap (points)':>14}")
gaps = {}
for name, d in rows.items():
    tr, va = (d["sets"][k]["accuracy"] for k in ("human_train", "human_val"))
    gaps[name] = 100 * (tr["accuracy"] - va["accuracy"])
    print(f"{name:<22}{tr['correct']:>9}/{tr['n']:<5} {100 * tr['accuracy']:4.1f}%{va['correct']:>8}/{va['n']:<4} "
          f"{100 * va['accuracy']:3.0f}%{gaps[name]:>12.0f}")
tr180, va180 = (d180["sets"][k]["accuracy"] for k in ("human_train", "human_val"))
p_more = two_proportion_p_value(long_curve[4500], n_obj, curve180[4500], n_obj)
print(f"held out at step 4,500, 80 vs 180 per task: {long_curve[4500]} vs {curve180[4500]}, p = {p_more:.2f}")
assert obj["softmax-180"]["human_videos"] == tr180["n"] == 1796 and d180["human_per_task"] == 180
assert d180["encoder_step"] == 4500 and d180["encoder_commit"] == obj["softmax-180"]["commit"]
assert (tr180["correct"], va180["correct"]) == (1172, 51) and va180["correct"] == curve180[4500]
assert round(p_more, 2) == 0.57
assert (min(late180), max(late180)) == (43, 51) and round(gaps["180 per task, 32 px"]) == 14
assert round(obj["softmax-180"]["config"]["steps"] * obj["softmax-180"]["config"]["batch_tasks"] / tr180["n"]) == 40
assert round(gaps["80 per task, 32 px"]) == 33 and d180["sets"]["human_val"]["pick_place"]["target"]["correct"] == 68
assert {k: v for k, v in obj["softmax-180"]["config"].items() if k not in ("human_per_task", "out")} == \
    {k: v for k, v in obj["softmax-long"]["config"].items() if k not in ("human_per_task", "out")}

# %% [markdown]
# More videos narrow the gap and do not raise the level, at these steps. On 180 videos per
# task (1,796 in all) the encoder names 65% of its training videos, against 80% on 80 per
# task: the gap to new videos falls from 33 points to 14. But at equal steps it also sees
# each video less than half as often (about 40 passes against 90), which alone would narrow
# the gap. The new videos gain little: 51 against 47 at the end (p = 0.57), 43 to 51 from
# step 3,250 on against 46 to 49. So on the probe neither more videos nor more pixels alone
# raises the held-out level much in 4,500 steps. What a larger gain would take is, we think,
# both and more training; the 100-task runs below have the videos but neither the pixels nor
# the passes (about 13).

# %% [markdown]
# ## The paper's volume of videos, on all 100 tasks
#
# The first probe said more videos per task help. Stage `human-videos-190` recorded the
# paper's volume: 190 videos of each of the 100 training tasks (95 recordings, two webcams
# each), 180 to train on and the last 10 held out. Two encoders train on them with the
# shipped settings for three times the shipped steps, in parts of 5,000 steps (each part a
# stage of at most 90 minutes that ships its curve so far): the paper's encoder (language and
# BC losses) and the language loss alone. Each names the 992 held-out videos (of 1,000
# recorded, the ones whose recording succeeded) by the nearest of the 100 sentences every
# 1,000 steps. What the book ships so far:

# %%
full = {"language loss only": artifacts.load_result("ch6_encoder_language190"),
        "the paper's encoder (language + BC)": artifacts.load_result("ch6_encoder_bcz190"),
        "sentence softmax (beyond the paper)": artifacts.load_result("ch6_encoder_sentence-softmax190")}
n_full = full["language loss only"]["val_videos"]  # the held-out videos of the 100 training tasks
right_full = {label: {r["step"]: round(r["video_accuracy"] * n_full) for r in doc["accuracy_curve"]}
              for label, doc in full.items()}
fig, ax = plt.subplots(figsize=(6, 3.2))
for label, curve in right_full.items():
    ax.plot(list(curve), [100 * k / n_full for k in curve.values()], marker="o", label=label)
ax.axhline(1, ls="--", color="gray", label="chance (1 in 100)")
ax.set(xlabel="training step", ylabel="held-out video accuracy (%)", title="100 tasks, 180 human videos each")
ax.legend(fontsize=7)
plt.show()
print(f"held-out videos named right, of {n_full} (95% Wilson interval), at equal steps:")
print(f"{'':<38}" + "".join(f"{f'step {k:,}':>22}" for k in (5000, 10000, 15000)))
for label, curve in right_full.items():
    cells = [f"{curve[k]:>4} [{100 * wilson_interval(curve[k], n_full)[0]:4.1f}, "
             f"{100 * wilson_interval(curve[k], n_full)[1]:4.1f}]%" if k in curve else "" for k in (5000, 10000, 15000)]
    print(f"{label:<38}" + "".join(f"{c:>22}" for c in cells))
lang, bcz190, soft = right_full.values()
p_full = {k: two_proportion_p_value(lang[k], n_full, soft[k], n_full) for k in (5000, 10000, 15000)}
print("language regression vs sentence softmax: " + ", ".join(f"p = {p:.0e} at step {k:,}" for k, p in p_full.items()))
assert n_full == 992 and [lang[k] for k in (5000, 10000, 15000)] == [63, 101, 141]
assert [bcz190[k] for k in (5000, 10000, 15000)] == [19, 25, 42]
assert [soft[k] for k in (5000, 10000, 15000)] == [108, 177, 209] and soft[11000] == 191
assert max(p_full.values()) < 1e-3 and soft[10000] > lang[15000] and all(d["val_videos"] == n_full for d in full.values())
pull = full["the paper's encoder (language + BC)"]["encoder_gradients"]
print("how hard each term of the paper's loss pulls on its encoder at the end (gradient norm): "
      + ", ".join(f"{k} {v:.2f}" for k, v in pull.items()))
assert pull["bc"] > 5 * max(pull["lang_human"], pull["lang_robot"])
print(f"the language-only run: {full['language loss only']['wall_s'] / 3600:.1f} h over its three parts, "
      f"{full['language loss only']['human_videos']:,} human and {full['language loss only']['robot_videos']:,} "
      f"robot training videos")
assert all(d["config"]["human_catalog"] == "runs/human190/catalog.sqlite" for d in full.values())
hours_full = [d["wall_s"] / 3600 for d in full.values()]
passes_full = {label: d["config"]["steps"] * d["config"]["batch_tasks"] / d["human_videos"] for label, d in full.items()}
print(f"each run: {min(hours_full):.1f} to {max(hours_full):.1f} h; passes over each human training video: "
      + ", ".join(f"{p:.1f}" for p in passes_full.values()))
assert (round(min(hours_full), 1), round(max(hours_full), 1)) == (2.2, 2.4)
assert all(round(p) == 13 for p in passes_full.values())

# %% [markdown]
# With the paper's volume of videos the language-only encoder climbs, slowly and steadily:
# 63 of the 992 held-out videos (6.4%) at 5,000 steps, 101 (10.2%) at 10,000 and 141 (14.2%)
# at 15,000, more than three times the shipped 16-video encoder, and still far from the
# paper's 84%. The paper's encoder, with the BC term beside the language terms, hardly moves:
# 19 (1.9%), 25 and 42 (4.2%), a third of the language-only arm at the end, in 2.2 hours. At
# its last step the BC term's gradient on the encoder is about ten times each language
# term's: the co-trained policy's loss, not the sentences, steers the encoder, as the first
# probe suggested. The object probe's change carries to the 100 tasks: with the sentence
# softmax in place of the regression (beyond the paper; everything else the language-only
# arm's), the encoder names 108, 177 and 209 (21.1%), against 63, 101 and 141 for the
# regression (p < 0.001 at each step), more at 10,000 steps than the regression at 15,000.
# It too flattens in its last 5,000 steps (191 to 209). None of the three is near 50%, and the
# shipped encoder, and every number below, is still the 16-video one: a new one would be
# worth its downstream stages (task vectors, the video policy and its evaluations) once it
# names most tasks.

# %% [markdown]
# ### Under-fitting, even with 180 videos per task
#
# Is 14% held out the encoder over-fitting its 180 videos per task, or failing to fit them?
# Stage `diagnose-video-language190` takes the language-only run's last encoder apart as the
# shipped one was: the first 20 training videos of each task (2,000; all 18,000 do not fit in
# memory beside the training runs) and all held-out ones, with what the nearest sentence gets
# right beside each guess's chance.

# %%
d190 = {loss: artifacts.load_result(f"ch6_video_diagnosis_{loss}190") for loss in ("bcz", "language", "sentence-softmax")}
print("made by:", d190["language"]["command"])
arms = {"16 per task, language + BC (shipped)": diag, "180 per task, language + BC (the paper's)": d190["bcz"],
        "180 per task, language only": d190["language"], "180 per task, sentence softmax": d190["sentence-softmax"]}
parts = {"the task": lambda s: (s["accuracy"]["correct"], s["accuracy"]["n"]),
         "its skill": lambda s: (s["skill"]["correct"], s["skill"]["n"]),
         "the target\n(pick-and-place)": lambda s: (s["pick_place"]["target"]["correct"], s["pick_place"]["videos"]),
         "the object\n(pick-and-place)": lambda s: (s["pick_place"]["object"]["correct"], s["pick_place"]["videos"])}
pp190 = d190["language"]["sets"]["human_train"]["pick_place"]
chance = [d190["language"]["chance"], None, pp190["target_chance"], pp190["object_chance"]]
fig, ax = plt.subplots(figsize=(8, 3.4))
counts = {}
for i, (label, doc) in enumerate(arms.items()):
    counts[label] = [part(doc["sets"]["human_train"]) for part in parts.values()]
    rates = [100 * k / n for k, n in counts[label]]
    err = np.array([[100 * (k / n - wilson_interval(k, n)[0]), 100 * (wilson_interval(k, n)[1] - k / n)]
                    for k, n in counts[label]]).T
    ax.bar(np.arange(4) + (i - 1.5) * 0.2, rates, 0.2, yerr=err, capsize=2, label=label)
for j, c in enumerate(chance):
    if c is not None:
        ax.hlines(100 * c, j - 0.42, j + 0.42, colors="k", linestyles="--", lw=1)
ax.set_xticks(range(4), list(parts), fontsize=8)
ax.set(ylabel="of its training videos (%)", title="what the nearest sentence gets right (dashes: a guess)")
ax.legend(fontsize=7)
plt.show()
print(f"{'human videos':<44}{'training':>16}{'held out':>16}{'p':>8}    training: task, skill, target, object")
for label, doc in arms.items():
    tr, va = (doc["sets"][k]["accuracy"] for k in ("human_train", "human_val"))
    p = two_proportion_p_value(tr["correct"], tr["n"], va["correct"], va["n"])
    print(f"{label:<44}{tr['correct']:>7}/{tr['n']:<5} {100 * tr['accuracy']:3.0f}%{va['correct']:>6}/{va['n']:<4} "
          f"{100 * va['accuracy']:3.0f}%{p:>8.2f}    " + "  ".join(f"{k}/{n}" for k, n in counts[label]))
c190 = {loss: counts[label] for loss, label in zip(("bcz", "language", "sentence-softmax"), list(arms)[1:])}
val190 = {loss: d["sets"]["human_val"]["accuracy"]["correct"] for loss, d in d190.items()}
assert c190["language"] == [(294, 2000), (1776, 2000), (759, 1400), (185, 1400)] and val190["language"] == 141
assert c190["bcz"] == [(95, 2000), (1639, 2000), (302, 1400), (154, 1400)] and val190["bcz"] == 42
assert c190["sentence-softmax"] == [(507, 2000), (1726, 2000), (889, 1400), (322, 1400)]
assert val190["sentence-softmax"] == 209 and all(d["human_per_task"] == 20 for d in d190.values())
assert two_proportion_p_value(294, 2000, 141, 992) > 0.5  # the regression: as right on its training videos as on new
object_low, target_low = wilson_interval(*c190["language"][3])[0], wilson_interval(*c190["language"][2])[0]
assert object_low < 1.4 * pp190["object_chance"] and target_low > 4 * pp190["target_chance"]
assert wilson_interval(*c190["sentence-softmax"][3])[0] > 2 * pp190["object_chance"]

# %% [markdown]
# The encoders do not over-fit: the language-only one names 14.7% of the videos it trained
# on and 14.2% of new ones, the paper's 4.8% and 4.2%; only the softmax arm opens a small gap
# (25% against 21%). They fail to fit, and the failure has a shape. The language-only encoder
# gets the skill nine times in ten (89%), the place things go half the time (54%, against
# 11% for a guess), and the thing that is moved barely above a guess (13% against 10%), even
# on its own training videos: after 15,000 steps the target is half learned and the object
# hardly at all. The paper's encoder, pulled by its BC term, has the skill but not the target
# (22%) nor the object (11%). The sentence softmax, which asks for the right sentence among
# close ones, gets further on both (64% and 23%). The stored videos are 64 px a side and the
# tile takes 32 px frames, where a cup or an apple is one or two pixels, often under the hand
# (an apple beside the red bowl is a red pixel beside a red blob):

# %%
seen = ve.augment_videos(ve.clips_of([video]), ve.VideoEncoderConfig(), train=False)[0].permute(1, 2, 0).numpy()
fig, axes = plt.subplots(1, 2, figsize=(10, 3.2), gridspec_kw={"width_ratios": [1, 5 / 4]})
axes[0].imshow(video[-1], interpolation="nearest")
axes[0].set_title(f"the last frame as stored, {video.shape[1]} px", fontsize=8)
axes[1].imshow(seen, interpolation="nearest")
axes[1].set_title(f"what the encoder sees: {seen.shape[0]} x {seen.shape[1]} px, "
                  f"{ve.VideoEncoderConfig().frame_size} px a frame", fontsize=8)
for a in axes:
    a.axis("off")
plt.show()

# %% [markdown]
# ## What the embeddings group together (App. F)
#
# For each training task, the mean embedding of its held-out videos; entry $(i, j)$ is the
# cosine similarity of tasks $i$ and $j$. The 21-task family comes first (the white lines),
# the 79 others follow alphabetically, so tasks sharing a verb and object sit together. The
# paper's finding: the contrastive encoder groups videos by *which objects are on the table*
# (the two families use different object sets), while the language loss makes it group by
# *what is done*.

# %%
mats, vals = {}, {}
for name, file in (("BC + contrastive (TecNet)", "tecnet_val"), ("BC + language (BC-Z)", "val")):
    vals[name] = conditioning.TaskVectors.load(artifacts.data_path(f"encoders/task_vectors_{file}.npz"))
    mats[name], order = video_embeddings.similarity_matrix(vals[name])
family = np.array([tasks.get_task(s).family == "21-task" for s in order])
fig, axes = plt.subplots(1, 2, figsize=(12, 5))
for ax, (name, m) in zip(axes, mats.items()):
    im = ax.imshow(m, cmap="viridis", vmin=float(np.percentile(m, 2)), vmax=1)  # each on its own scale
    ax.axhline(family.sum() - 0.5, color="w", lw=1)
    ax.axvline(family.sum() - 0.5, color="w", lw=1)
    ax.set_title(f"{name}: cosine {m.min():.2f} to 1", fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.046)
plt.show()
off = ~np.eye(len(order), dtype=bool)
same = off & (family[:, None] == family[None, :])
for name, m in mats.items():
    near = video_embeddings.nearest_agreement(vals[name])
    print(f"{name:<28} mean cosine within a family {m[same].mean():+.2f}, across {m[~same & off].mean():+.2f}; "
          f"a task's nearest other task shares its skill {100 * near['skill']:.0f}%, its family "
          f"{100 * near['family']:.0f}% of the time")
near = video_embeddings.nearest_agreement(vals["BC + language (BC-Z)"], sentences)
print(f"BC-Z's mean embedding of a task's held-out videos is nearest to its own sentence for {100 * near['task']:.0f}% "
      f"of the {near['tasks']} tasks, to a sentence of its skill {100 * near['skill']:.0f}%, of its family "
      f"{100 * near['family']:.0f}%")

# %% [markdown]
# ## The video-conditioned policy
#
# BC-Z's second stage (App. D pseudocode): the task vector of each training task is the mean
# embedding of 10 of its training videos, L2-normalised (`bcz reproduce --stage vectors-video`);
# a fresh policy is trained on these frozen vectors with chapter 4's 21-task recipe
# (`train-21-video`: the same demonstrations, labels, architecture, steps and seed as the
# language and one-hot policies it is compared with below — only the task vector differs).
# At test time a held-out task is named by the mean embedding of 10 of *its* human videos,
# which the encoder never saw.

# %%
video_policy = policy.load_policy(artifacts.data_path("checkpoints/policy_video.safetensors"))
train_vectors = conditioning.TaskVectors.load(artifacts.data_path("encoders/task_vectors_train.npz"))
heldout_vectors = conditioning.TaskVectors.load(artifacts.data_path("encoders/task_vectors_heldout.npz"))
print("made by:", video_policy.extra.get("command"))
print(f"trained in {video_policy.extra['wall_s'] / 60:.0f} min; validation loss {video_policy.extra['val_loss']:.2f}; "
      f"{len(train_vectors)} training and {len(heldout_vectors)} held-out task vectors")
family21 = [t.sentence for t in tasks.train_tasks("21-task")]
for name, z in (("video task vectors", np.stack([train_vectors[s] for s in family21])),
                ("sentence embeddings", sentences.embed(family21))):
    z = z / np.linalg.norm(z, axis=1, keepdims=True)
    dist = np.linalg.norm(z[:, None] - z[None], axis=-1)[~np.eye(len(z), dtype=bool)]
    print(f"{name:<20} of the 21 tasks: distance between two tasks {dist.mean():.2f} on average, "
          f"{dist.min():.3f} at the closest (training noise: 0.1 along any direction)")
live = ["knock the bottle over", "push the ceramic bowl across the table"]
result = evaluate.evaluate_policy(video_policy, live, episodes=SIZES.episodes_per_task, distractors=1, seed=7,
                                  conditioning="video", embeddings=train_vectors, n_envs=2, record=1,
                                  max_steps=40 if modes.is_quick() else None)
print(result.table())
result.recordings[0].plot_filmstrip()
plt.show()

# %%
result.recordings[0].meshcat_iframe()

# %% [markdown]
# ## The video columns of the paper's tables
#
# The 21 training tasks (chapter 4's protocol: 10 episodes each, 1–5 distractors) with video
# task vectors, beside a language and a one-hot policy trained with exactly the same recipe
# and labels (adaptive N on commanded poses: chapter 4's attempt 5 and chapter 3's
# `train-21-onehot-adaptive`) and the paper's real-robot numbers (`table:traintasks`):

# %%
ours_video = artifacts.load_result("ch6_21task_video")
ch4 = {"language": artifacts.load_result("ch4_attempts/5_commanded_pose_adaptive_language"),
       "onehot": artifacts.load_result("ch3_labels_21task_onehot_adaptive")}
print(f"{'task':<44}{'video':>12}{'paper':>12}{'language':>10}{'one-hot':>10}")
for sentence, cells in paper.TRAIN_21.items():
    r = ours_video["tasks"][sentence]
    print(f"{sentence:<44}{format_rate(r['success'], r['std']):>12}{format_rate(*cells['video']):>12}"
          f"{100 * ch4['language']['tasks'][sentence]['success']:>9.0f}%"
          f"{100 * ch4['onehot']['tasks'][sentence]['success']:>9.0f}%")
k = {c: sum(e["success"] for e in doc["episodes"]) for c, doc in (("video", ours_video), *ch4.items())}
n = {c: len(doc["episodes"]) for c, doc in (("video", ours_video), *ch4.items())}
print(f"{'overall':<44}{100 * k['video'] / n['video']:>11.1f}%{100 * paper.TRAIN_21_OVERALL['video']:>11.0f}%"
      f"{100 * k['language'] / n['language']:>9.1f}%{100 * k['onehot'] / n['onehot']:>9.1f}%")
print("video and language differ significantly:", policies_differ(k["video"], n["video"], k["language"], n["language"]))

# %% [markdown]
# The held-out tasks (`table:holdouttasks`' video column, 4–5 distractors, 10 episodes each),
# conditioned on held-out tasks' human videos; beside them chapter 7's language rows and,
# for the 7 tasks of `table:rebuttaltasks`, the paper's TecNet-embedding policy:

# %%
ours_heldout = artifacts.load_result("ch6_heldout_4-5_video")
lang_heldout = artifacts.load_result("ch7_heldout_4-5")
print(f"{'held-out task':<36}{'video':>12}{'paper':>12}{'TecNet':>12}{'language':>10}")
for sentence, cells in paper.HELDOUT.items():
    r = ours_heldout["tasks"][sentence]
    tec = paper.REBUTTAL.get(sentence, {}).get("tecnet")
    print(f"{sentence:<36}{format_rate(r['success'], r['std']):>12}{format_rate(*cells['video_4_5']):>12}"
          f"{format_rate(*tec) if tec else '':>12}{100 * lang_heldout['tasks'][sentence]['success']:>9.0f}%")
rates = [r["success"] for r in ours_heldout["tasks"].values()]
print(f"overall: video {100 * np.mean(rates):.1f}% (non-zero on {sum(r > 0 for r in rates)} of 28), paper "
      f"{100 * paper.HELDOUT_OVERALL['video_4_5']:.0f}%; language (chapter 7) "
      f"{100 * lang_heldout['mean_success']:.1f}%")

# %% [markdown]
# `tbl:traintest`, all in one place: train vs held-out, by conditioning.

# %%
print(f"{'setting':<10}{'conditioning':<28}{'ours':>8}{'paper':>8}")
for setting, cond, ours, ref in (
        ("train", "one-hot (21-task policy)", k["onehot"] / n["onehot"], paper.TRAIN_21_OVERALL["onehot"]),
        ("train", "language (21-task policy)", k["language"] / n["language"], paper.TRAIN_21_OVERALL["language"]),
        ("train", "video (21-task policy)", k["video"] / n["video"], paper.TRAIN_21_OVERALL["video"]),
        ("held-out", "language (100-task policy)", lang_heldout["mean_success"], paper.HELDOUT_OVERALL["language_4_5"]),
        ("held-out", "video (21-task policy)", ours_heldout["mean_success"], paper.HELDOUT_OVERALL["video_4_5"])):
    print(f"{setting:<10}{cond:<28}{100 * ours:>7.1f}%{100 * ref:>7.0f}%")

# %% [markdown]
# ## Paper vs ours, and what we tried
#
# | | paper | this book |
# |---|---|---|
# | human videos | 18,726 webcam videos of the 100 training tasks (about 190 per task), homes and offices, 5–7× faster than the robot | 2,560 simulated videos: 20 per task of all 128 (16 train + 4 held-out per training task; 20 per held-out task), a floating hand, 16 rooms, 2 random webcams per recording, 5× faster |
# | robot videos | the 25,877 robot episodes | chapter 7's 3,972 successful scripted demonstrations (about 40 per task) |
# | encoder | full-width ResNet-18 on full-size frames | width 16, 32 px frames (one 128 × 160 tile) |
# | training | 18 GPUs, batches of 28 tasks | one CPU core a run (of two), 16 tasks per batch, 5,000 steps (about 20 minutes); on 180 videos per task, 15,000 steps (2.2–2.4 hours) |
# | video accuracy (language loss only, task batches) | 84% | in the table above |
# | video-conditioned success, train / held-out | 24% / 4% | in the tables above |
#
# Every encoder here is far from the paper's accuracy. The probes and the 100-task runs on
# the paper's volume of videos are in the sections above; below are the two attempts at the
# shipped recipe.
# Attempt 1 was the library's default recipe (8 tasks per batch, learning rate 3e-4, 4,000
# steps): its video accuracy stayed at chance (1.5%), and the mean embeddings of two tasks'
# held-out videos had a cosine of 0.99 on average. Its cosine terms ended at 0.34, about what
# the average sentence embedding of each *family* gives (0.33 for the 21-task family, 0.38
# for the other): the encoder had learned the family, not the task.
# Attempt 2 (the shipped stages) doubled the batch, raised the learning rate to 1e-3 and ran 5,000
# steps. No video policy was trained on attempt 1's vectors.

# %%
first = artifacts.load_result("ch6_attempts/encoder_bcz_attempt1")
print(f"{'attempt':<58}{'BC-Z accuracy':>14}{'language only':>14}")
print(f"{'1: 8 tasks per batch, lr 3e-4, 4,000 steps':<58}{100 * first['video_accuracy']:>13.1f}%{'-':>14}")
print(f"{'2: 16 tasks per batch, lr 1e-3, 5,000 steps (shipped)':<58}{100 * runs['bcz']['video_accuracy']:>13.1f}%"
      f"{100 * runs['language_task']['video_accuracy']:>13.1f}%")
print(f"chance: 1 in 100 tasks; the paper: {100 * paper.VIDEO_BATCH['task']:.0f}% (language only)")

# %% [markdown]
# **An honest reading.** The chain runs end to end, and each link is the paper's: human
# videos through the catalog, the tile, the encoder with its two losses, task vectors, a
# policy on frozen vectors, closed-loop evaluation. But the encoder is far from the paper's.
# Only 4.1% of the held-out videos of training tasks land nearest their own sentence among
# the 100, four times chance and a twentieth of the paper's 84%. What it did learn shows in
# App. F's matrix: the 21-task family is a block of its own, a task's nearest other task is
# of its family 91% of the time, and a task's mean held-out embedding is nearest a sentence
# of the right family for 91% of the tasks and of the right skill for 78%, but of the right
# task for 5%. The encoder reads which table it sees and roughly what the hand does, not
# which objects it moves: the live video above, the bottle placed in the ceramic bowl, lands
# nearest "place the ceramic cup in the ceramic bowl", the right verb and container, the
# wrong object. At 32 px, filmed by a random webcam, the object in the hand is a few pixels.
#
# The contrastive (TecNet) encoder collapsed: every pair of tasks sits at cosine 0.99, and
# its accuracy is chance (1.0%, as it must be for an encoder never shown a sentence). The
# paper, too, saw one of its two TecNet runs collapse. So App. F's contrast holds here in
# its weakest form: with the language loss the tasks separate by family and skill, without
# it they do not separate at all.
#
# The batch ablation cannot rank its arms: task batches 5.3%, 50-50 6.1%, uniform 6.6%,
# each over 394 videos. The order is the reverse of the paper's 84 / 80 / 74, but the whole
# spread, 1.3 points, is about one standard deviation (1.1 points at 5%), so at this
# accuracy the ablation neither confirms nor refutes the paper's ordering.
#
# The video policy cannot tell the 21 tasks apart. Their video task vectors are 0.12 apart
# on average (0.011 for the closest pair), about the size of the N(0, 0.1) noise the policy
# sees on them in training, where the sentence embeddings are 1.05 apart. It succeeded in 1
# of 210 episodes on its own training tasks (0.5%, knocking the bottle over), against 18 and
# 16 of 210 for the language and one-hot policies of the same recipe and labels (p < 0.001
# for both), and its validation loss ended at 4.0 against their 2.9. On the held-out tasks,
# with 4–5 distractors, it succeeded in 1 of 280 episodes (0.4%, picking up the apple once;
# the paper: 4%), where chapter 7's language policy succeeded in none.
#
# **What is missing, plainly**: the paper's video results. Its video accuracy is 84%; ours
# is 4%. Its video-conditioned success is 24% on training tasks and 4% on held-out ones;
# ours is 0.5% and 0.4%. The measurements above place the gap in the encoder, not in
# the policy: the same policy recipe reaches about 8% on these tasks when it is given vectors
# that differ (sentences, one-hot ids). The encoder does learn, slowly: from attempt 1 to
# attempt 2 its accuracy went from 1.5% to 4.1%, and its cosine terms were still falling
# when attempt 2 stopped. At about 4 steps per second, the 5,000 steps took 21 minutes.
# With the paper's volume of videos and three times the steps, the language-only encoder
# reaches 14.2% (above), and the paper's encoder 4.2%. What limits them, from
# the measurements above: the language-only encoder under-fits (as wrong on its own training
# videos as on new ones), and what it fails to learn is the object. It learns the skill and
# the target; the object a pick-and-place video shows stays near a guess, and it is one or two
# pixels of the 32 px frames. On ten tasks that differ by object, more steps stop helping by
# 2,000 steps, and a loss that asks for the nearest sentence (beyond the paper) raises the
# level (46% where the regression names 28%) without removing the ceiling. There, with ten
# tasks, the encoder over-fits: 80% of its training videos, 47% of new ones. Frames of 64 px
# appear to lift that ceiling a little (52 to 61 from step 3,250 on, against 46 to 49; one
# seed), after starting slower, at more than twice the wall time, and the over-fitting stays
# (85% against 55%). All of the about 180 videos per task narrow the gap (65% of its
# training videos against 51% of new ones, from 80% against 47%) but barely raise the
# held-out level (51 against 47). On all 100 tasks the same network does not yet fit its training videos
# after 15,000 steps (2.2 to 2.4 hours each): about 13 passes over each video against the
# probe's 90, and each task drawn as often as in the probe's first 1,500 steps. If 64 px
# frames scale as on the probe, where they pulled ahead from step 2,500 (4,000 draws of each
# of its ten tasks), a 64 px encoder on all 100 tasks might need 25,000 steps (4,000 draws of
# each of 100 tasks at 16 a step) before it gained, each dearer than a 32 px step; and the
# probe itself, on ten tasks, stops well short of the paper's 84%. That is more compute than
# two CPU cores give a book.

# %% [markdown]
# ## Summary
#
# * A video names a task once the encoder maps it next to the task's sentence: BC-Z's
#   language loss is what makes a person's video and a robot's video of one task land together.
# * The encoder's input is one image: 20 frames, first and last kept, tiled 4 × 5.
# * Video accuracy (nearest sentence among the 100) measures the encoder without a robot;
#   closed-loop success measures the whole chain.
# * The policy on video vectors is trained like the language policy, on frozen vectors:
#   where the vectors of two tasks coincide, the policy cannot tell the tasks apart.
# * Diagnose before scaling: accuracy on the training videos beside held-out ones tells
#   under-fitting from over-fitting, and scoring the parts of the nearest sentence (skill,
#   target, object) shows what the encoder has not learned; here, the object. At the
#   steps run here the same network under-fits 100 tasks (about 13 passes over each video)
#   and over-fits ten (90 passes).

# %% [markdown]
# ## Exercises
#
# **Exercise 6.1 — the cosine language loss.** Write `my_cosine_loss(video_emb, lang_emb)`:
# two `(B, D)` tensors; return the mean over the batch of $1 - \cos(v_i, \ell_i)$ (a scalar
# tensor). It is 0 when every video embedding points where its sentence does, and 2 when it
# points the opposite way. Do not assume the inputs are unit vectors.

# %%
def my_cosine_loss(video_emb, lang_emb):
    # Your code here.
    raise NotImplementedError


exercises.check_cosine_loss(my_cosine_loss)

# %% [markdown]
# **Exercise 6.2 — which frames.** Write `my_subsample(n, k, train, rng)`: `k` sorted frame
# indices of an `n`-frame video that always include the first (0) and the last (`n - 1`). At
# test time (`train=False`) a uniform frame rate, `round(linspace(0, n - 1, k))`; in training,
# the `k - 2` inner frames drawn at random with `rng` (without repeats when the video has
# enough inner frames).

# %%
def my_subsample(n, k=20, train=False, rng=None):
    # Your code here.
    raise NotImplementedError


exercises.check_subsample(my_subsample)

# %% [markdown]
# **Exercise 6.3 — the tile.** Write `my_tile(frames)`: 20 frames of shape `(20, H, W, 3)` into
# one `(4H, 5W, 3)` image, row by row — frame `i` in grid row `i // 5`, column `i % 5`, so the
# first frame is top left and the last bottom right.

# %%
def my_tile(frames):
    # Your code here.
    raise NotImplementedError


exercises.check_tile(my_tile)
