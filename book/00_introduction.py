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
# # Chapter 0 — Introduction: the whole system in one run
#
# *Paper: Jang et al., "BC-Z: Zero-Shot Task Generalization with Robotic Imitation
# Learning", CoRL 2021 — §1 (Introduction) and §3 (Problem setup).*
#
# **After this chapter you can**
#
# 1. say in two sentences what BC-Z is and which question it answers;
# 2. name the parts of the system and the chapter (and `bcz_lib` module) that builds each;
# 3. run the book in its three modes and know what each mode costs;
# 4. check that your machine renders the simulator offscreen;
# 5. read a success rate the way the paper writes it, `83% (6.8)`, and know how many
#    episodes stand behind it.

# %% [markdown]
# ## Why BC-Z?
#
# A robot that has been shown how to "place the bottle in the ceramic bowl" and how to
# "pick up the grapes" should, one hopes, also manage "place the grapes in the ceramic
# bowl" — a task nobody ever demonstrated. BC-Z asks whether plain imitation learning,
# scaled up, gives that kind of *zero-shot task generalisation*. Its recipe has three
# ingredients:
#
# * **Lots of diverse demonstrations**: 25,877 robot episodes of 100 tasks, collected by
#   teleoperation and by *shared autonomy* (HG-DAgger): the policy drives, a person
#   takes over when it is about to fail, and the corrections become training data.
# * **A task-conditioned policy**: a ResNet-18 that sees only the head-camera image and
#   is told *which* task to do through a task embedding, injected into every residual
#   block by FiLM. It predicts end-effector motions ("adaptive state differences") and
#   the gripper, at 10 Hz, closed loop.
# * **A task embedding that can describe new tasks**: the embedding of a sentence by a
#   frozen pretrained language model, or of a video of a *human* doing the task.
#
# Trained on 100 tasks, the paper's policy reached on average 32% success (38% with a single
# distractor) on 28 held-out tasks it had never seen, with some above 80%. This book rebuilds every part of that
# system in a simulated world small enough for a laptop CPU, and lets you run it.

# %% [markdown]
# ## The problem, in the paper's notation (§3)
#
# Each task $w$ is given by a command, either a sentence or a video of a person doing
# it, which a task encoder $q(z \mid w)$ turns into an embedding $z$. The policy
# $\mu(a \mid s, z)$ maps the camera image $s$ and the embedding to an action $a$. Both
# are trained by imitation on demonstrations of the training tasks
# $\mathcal{W}_\text{train}$; at test time the policy is asked for tasks
# $w \in \mathcal{W}_\text{test}$, disjoint from the training ones, through a new
# command. *Zero-shot* means no demonstration of $w$ is ever seen.

# %%
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering; set before mujoco starts

import matplotlib.pyplot as plt

import bcz_lib
from bcz_lib import artifacts, info, modes, stats, tasks
from bcz_lib.exercises import ch0 as exercises

print("bcz_lib", bcz_lib.__version__, "| mode:", modes.mode())
print(modes.sizes())

# %% [markdown]
# ## Where the reproduction stands
#
# Before the details, the book's headline results beside the paper's, read from the result
# files this book ships in `data/results/` (each row names the chapter that measures it;
# `bcz info --glance` prints the same table). "Within noise" means ours is below the paper's
# figure but the paper's figure lies inside our 95% interval. Read it as a map of what works
# here and what does not yet: App. B's single-task check, learned with corrective labels
# (chapters 3 and 4), and the 21-task family reach the paper's numbers; behaviour cloning
# alone, HG-DAgger, the video encoder and zero-shot generalisation do not yet.

# %%
from IPython.display import Markdown, display

from bcz_lib import glance

at_a_glance = glance.glance_rows()
display(Markdown(glance.glance_markdown(at_a_glance)))
verdicts = {r["what"]: r["reproduced"] for r in at_a_glance}  # what the prose above says, checked
assert all(v == "yes" for w, v in verdicts.items() if w.startswith("App. B") and "alone" not in w)
assert all(v != "not yet" for w, v in verdicts.items() if w.startswith("21-task family, ") and "video" not in w)
assert all(v == "not yet" for w, v in verdicts.items() if "alone" in w or w.startswith(("HG-DAgger", "video", "zero")))

# %% [markdown]
# ## The map of the book
#
# | ch | chapter | paper | `bcz_lib` |
# |---|---|---|---|
# | 0 | Introduction: the whole system in one run | §1, §3 | `modes`, `artifacts`, `stats`, `exercises` |
# | 1 | The simulator: tabletop, arm, objects, tasks, success | §4, App. B | `sim`, `tasks`, `success`, `viewer` |
# | 2 | Teleoperated demonstrations and the episode catalog | §4, App. A, B, G | `teleop`, catalog |
# | 3 | Adaptive state differences as actions | §5.2, App. C | `labels` |
# | 4 | The FiLM ResNet-18 policy | §5.2–5.3, App. D | `policy`, `train` |
# | 5 | Shared autonomy and HG-DAgger | §4, §6.3, App. K | `dagger` |
# | 6 | Telling the robot with a video: human videos and the video encoder | §5.1, App. E, F, M | `human_videos`, `video_encoder` |
# | 7 | Zero-shot evaluation on held-out tasks | §6.2 | `evaluate`, `zeroshot` |
#
# Every algorithm lives once in `bcz_lib`, with a docstring naming its chapter and paper
# section; a chapter imports it and shows it working. The command line `bcz` exposes the
# same functions (`bcz --help` lists what exists).

# %% [markdown]
# ## The tasks
#
# The paper's 100 training tasks come in two families: 21 tasks over a first object set
# (eraser, bottle, ceramic cup and bowl, pepper, white sponge) with many different skills,
# and 79 tasks over a second, larger set, mostly pick-and-place and wiping. The 28
# held-out tasks recombine skills and objects: four stay inside the second set, 24 mix
# objects of both sets. Chapter 1 builds all of them in simulation.

# %%
train, heldout = tasks.train_tasks(), tasks.heldout_tasks()
print(f"{len(train)} training tasks, {len(heldout)} held-out tasks")
for family in ("21-task", "79-task"):
    examples = [t.sentence for t in tasks.train_tasks(family)][:3]
    print(f"  {family} family, e.g.: {examples}")
print("  held out, e.g.:", [t.sentence for t in heldout[:3]])
assert len(train) == 100 and len(heldout) == 28
assert not {t.sentence for t in train} & {t.sentence for t in heldout}

# %% [markdown]
# ## Three modes, one code path
#
# The book runs everywhere on a CPU because every chapter reads its sizes from
# `bcz_lib.modes`, never from literals:
#
# * **quick** (`BCZ_QUICK=1`, what the tests use): real code on tiny sizes, shipped
#   artifacts for the heavy parts; each chapter under 2 minutes.
# * **default** (you, in JupyterLab): real sizes for whatever fits in a few minutes,
#   shipped checkpoints and result tables for the rest, with the command that
#   regenerates them shown beside them; each chapter under 10 minutes.
# * **full** (`bcz reproduce`): regenerates `data/` from nothing, stage by stage.
#
# A shipped file that is missing is never downloaded: `bcz_lib.artifacts.data_path`
# stops with an error that names the command that rebuilds it.

# %%
for name in modes.MODES:
    print(f"{name:>8}: {modes.sizes(name)}")

try:
    artifacts.data_path("results/does_not_exist.json")
except artifacts.MissingArtifactError as error:
    print("\nA missing artifact says how to regenerate it:\n ", error)

# %% [markdown]
# ## A first look: can this machine render the robot?
#
# Everything the policy sees is an image rendered offscreen by MuJoCo. On a machine
# without a screen that needs `MUJOCO_GL=egl` (set above), and, for speed, no shadows,
# reflections or skybox: that is the difference between about 6 and about 100 frames
# per second on a laptop CPU. The check below renders a test scene and times it.

# %%
check, frame = info.check_offscreen_rendering(image_size=64)
print(check)
assert check.nonblank, "offscreen rendering gave a blank frame: see environment.md, Troubleshooting"

# %% [markdown]
# And here is the world of the book, as the policy's head camera sees it: the Franka
# Panda arm at a table, with the objects of a task and a distractor. Chapter 1 takes it
# apart piece by piece.

# %%
env = bcz_lib.make_env("place the bottle in the ceramic bowl", distractors=1, seed=0, image_size=128)
observation, _ = env.reset(seed=0)
fig, axes = plt.subplots(1, 2, figsize=(8, 4))
axes[0].imshow(frame)
axes[0].set_title("rendering check")
axes[1].imshow(observation["image"])
axes[1].set_title("head camera: " + env.unwrapped.task.sentence, fontsize=8)
for ax in axes:
    ax.axis("off")
plt.show()
assert observation["image"].dtype.name == "uint8" and observation["image"].std() > 5
env.close()

# %% [markdown]
# ## Paper vs ours
#
# | | paper (real robots) | this book (simulation) |
# |---|---|---|
# | robots | 12 Everyday Robots arms, one head camera | a simulated Franka Panda; 12 "robot" variants (camera jitter, colours, lighting, table) |
# | demonstrations | 25,877 episodes, 7 human operators, VR teleoperation + HG-DAgger | scripted operators with 7 styles driving the same teleop interface, plus your own demos |
# | tasks | 100 training, 28 held-out | the same 128 sentences, each with a success detector |
# | policy | FiLM ResNet-18, 100k+ steps on GPUs | the same architecture at the widths and image sizes a CPU trains in minutes |
# | headline | 32% average zero-shot success over 28 held-out tasks | measured in chapter 7, with the paper's numbers beside ours |
#
# Where simulation makes things easier (perfect success detectors, no sensor noise) or
# harder (tiny images, far fewer gradient steps), the chapters say so next to the numbers.

# %% [markdown]
# ## Reading a success rate
#
# Every number in the paper looks like `83% (6.8)`: the success rate over $N$ evaluation
# episodes and, in parentheses, one standard deviation of that *mean*. For $N$ Bernoulli
# trials with success probability $p$ the estimate $\hat p$ has
#
# $$\operatorname{std}(\hat p) = \sqrt{\frac{\hat p\,(1-\hat p)}{N}}.$$
#
# So `83% (6.8)` means about 30 episodes, and the paper's 10-episode cells carry a
# standard deviation near 15 points: two tasks whose rates differ by 20 points on 10
# episodes each are barely distinguishable. Keep that in mind whenever this book compares
# its numbers with the paper's.

# %%
print("25 of 30 episodes:", stats.format_rate(*stats.success_rate([True] * 25 + [False] * 5)))
print(" 5 of 10 episodes:", stats.format_rate(*stats.success_rate([True] * 5 + [False] * 5)))

# %% [markdown]
# ## Summary
#
# * BC-Z is multi-task imitation learning at scale, conditioned on a task embedding from
#   language or human video, and it generalises zero-shot to some unseen tasks.
# * The book rebuilds it in simulation: `bcz_lib` holds each algorithm once, chapters run
#   it, `bcz` drives it from the shell, and `data/` ships what is too slow to rerun.
# * Three modes (quick, default, full) choose the sizes; nothing is ever downloaded.
# * A success rate always comes with the standard deviation of its mean.

# %% [markdown]
# ## Exercises
#
# **Exercise 0.1 — success rate with its error bar.** Write `my_success_rate(outcomes)`
# that takes a list of booleans (one per episode) and returns the pair
# `(mean, std_of_mean)`, both as fractions in [0, 1]. The check compares it with the
# library's reference on several cases.

# %%
def my_success_rate(outcomes):
    # Your code here: return (mean, std_of_mean).
    raise NotImplementedError


exercises.check_success_rate(my_success_rate)

# %% [markdown]
# **Exercise 0.2 — how many episodes?** The paper reports `45% (5.3)` for one-hot
# conditioning on "place the bottle in the ceramic bowl". Write `my_episodes_behind(mean,
# std)` returning the (integer) number of episodes such a result implies, and run it on
# that cell. Is it the same evaluation budget as the `50% (15.8)` held-out cells?

# %%
def my_episodes_behind(mean, std):
    # Your code here: solve std = sqrt(p (1 - p) / N) for N.
    raise NotImplementedError


exercises.check_episodes_behind(my_episodes_behind)
