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
# # Chapter 7 — Zero-shot: 28 tasks the policy never saw
#
# *Paper: §6.2 ("Zero-Shot Generalization"), Table `holdouttasks` (28 held-out tasks, 1 and
# 4–5 distractors), Table `tbl:traintest` (train vs held-out, by conditioning), §7.*
#
# **After this chapter you can**
#
# 1. state the zero-shot protocol: which tasks are held out, what the policy sees of them
#    (one sentence, nothing else), and how success is counted;
# 2. evaluate the shipped 100-task policy on held-out tasks and read the result next to the
#    paper's, with its uncertainty;
# 3. look at the task-embedding geometry that makes transfer possible (or not);
# 4. test the policy with commands of your own wording, and decide whether two policies
#    really differ.

# %% [markdown]
# ## The protocol
#
# BC-Z trains one policy on 100 tasks — the 21-task family of chapters 4–6 and a 79-task
# family of pick-place, wipe, stack and push tasks — and then gives it 28 commands it has
# never seen a demonstration of, such as "place grapes in red bowl". Each held-out task
# recombines a verb and objects that do occur in training, but never in that combination.
# The policy sees only the sentence's embedding; the frozen sentence encoder (MiniLM,
# chapter 4) places the new sentence near the training sentences it shares words with, and
# the FiLM layers do the rest — or do not.
#
# In this book the split is enforced in code: `bcz_lib.tasks` marks the 28 as held out,
# `bcz collect` files their episodes under the `heldout-eval` split, and the dataset code
# refuses them (chapter 3). Evaluation is the same closed loop as chapter 4: 10 seeded
# episodes per task, success decided by the task's detector.

# %%
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering; set before mujoco starts

import matplotlib.pyplot as plt
import numpy as np

from bcz_lib import artifacts, evaluate, language, modes, paper, policy, tasks, zeroshot
from bcz_lib.exercises import ch7 as exercises
from bcz_lib.stats import format_rate, policies_differ

SIZES = modes.sizes()
policy.set_threads(1)
print("mode:", modes.mode())
heldout = tasks.heldout_tasks()
print(len(heldout), "held-out tasks, e.g.:", ", ".join(t.sentence for t in heldout[:4]))

# %% [markdown]
# ## The shipped 100-task policy
#
# Trained on the demonstrations of all 100 training tasks (`bcz reproduce --stage demos-100`,
# then `train-100-language`): 40 scripted demonstrations per task, 1–5 distractors, the
# chapter 4 architecture and recipe at its default sizes (width 32, 64 px), 20,000 steps —
# about an hour on one CPU core. The checkpoint records its data, config, seed and commit.
# The one-hot twin (`train-100-onehot`) is the same run with task ids instead of sentences.

# %%
loaded = policy.load_policy(artifacts.data_path("checkpoints/policy100_language.safetensors"))
extra = loaded.extra
print(f"width {loaded.config.width}, {loaded.config.image_size} px, {extra.get('step')} steps on "
      f"{extra.get('dataset', {}).get('train_states', '?')} states of "
      f"{extra.get('dataset', {}).get('train_episodes', '?')} demonstrations; commit {str(extra.get('commit'))[:10]}")
print(f"trained in {extra['wall_s'] / 60:.0f} min; validation loss {extra['val_loss']:.2f}")
print("made by:", extra.get("command"))

# %% [markdown]
# ## Held-out tasks, live
#
# A few held-out tasks in closed loop (all 28 in default mode), one episode recorded.

# %%
live = [t.sentence for t in heldout][: 2 if modes.is_quick() else len(heldout)]
result = evaluate.evaluate_policy(loaded, live, episodes=1 if modes.is_quick() else SIZES.episodes_per_task,
                                  distractors=1, seed=7, conditioning="language", n_envs=2, record=1,
                                  max_steps=40 if modes.is_quick() else None)
print(result.table())
recording = result.recordings[0]
recording.plot_filmstrip()
plt.show()

# %%
recording.meshcat_iframe()

# %% [markdown]
# ## Table `holdouttasks`, paper vs ours
#
# The shipped results: each held-out task, 10 episodes, with 1 and with 4–5 distractors
# (`bcz reproduce --stage eval-100-heldout-1` and `-4-5`). Cells are success (std of the
# mean); the paper's real-robot numbers in the next columns.

# %%
ours = {"1": artifacts.load_result("ch7_heldout_1"), "4-5": artifacts.load_result("ch7_heldout_4-5")}
print(f"{'held-out task':<36} {'ours 1':>12} {'paper 1':>12} {'ours 4-5':>12} {'paper 4-5':>12}")
for sentence, cells in paper.HELDOUT.items():
    row = [ours["1"]["tasks"][sentence], ours["4-5"]["tasks"][sentence]]
    paper_cells = [cells["language_1"], cells["language_4_5"]]
    print(f"{sentence:<36} " + " ".join(
        f"{format_rate(r['success'], r['std']):>12} {format_rate(*p):>12}"
        for r, p in zip(row, paper_cells)))
for d, key in (("1", "language_1"), ("4-5", "language_4_5")):
    rates = [r["success"] for r in ours[d]["tasks"].values()]
    print(f"{d:>3} distractor(s): ours {100 * np.mean(rates):.0f}% (non-zero on {sum(r > 0 for r in rates)} of 28), "
          f"paper {100 * paper.HELDOUT_OVERALL[key]:.0f}%")

# %% [markdown]
# ## Per skill, and why episodes failed
#
# The same episodes grouped by skill, and each failure classified from its recorded final
# state (`zeroshot.classify_failure`): did the gripper reach the right object, stop a few
# centimetres short, disturb another object, or move it without finishing?

# %%
by_skill = {}
for sentence, r in ours["4-5"]["tasks"].items():
    by_skill.setdefault(tasks.get_task(sentence).skill, []).append(r["success"])
for skill, rates in sorted(by_skill.items()):
    print(f"{skill:<14} {len(rates):>2} tasks  mean success {100 * np.mean(rates):5.1f}%")
print()
for skill, counts in zeroshot.failure_table(ours["4-5"]["episodes"]).items():
    print(f"{skill:<14}", ", ".join(f"{k} {v}" for k, v in counts.items() if v))

# %% [markdown]
# ## Table `tbl:traintest`: is it the embedding or the policy?
#
# The paper's diagnostic: if language-conditioned success on *training* tasks matches
# one-hot, the sentence embedding carries the task as well as an id does, and what limits
# held-out success is the control layer. Both 100-task policies on the 21 family-1 training
# tasks (1–5 distractors, chapter 4's protocol):

# %%
train = {c: artifacts.load_result(f"ch7_train21_{c}") for c in ("onehot", "language")}
k = {c: sum(e["success"] for e in train[c]["episodes"]) for c in train}
n = {c: len(train[c]["episodes"]) for c in train}
print(f"{'setting':<10}{'conditioning':<14}{'ours':>12}{'paper':>8}")
for c in ("onehot", "language"):
    print(f"{'train':<10}{c:<14}{100 * k[c] / n[c]:>11.0f}%{100 * paper.TRAIN_21_OVERALL[c]:>7.0f}%")
print(f"{'held-out':<10}{'language':<14}{100 * ours['4-5']['mean_success']:>11.0f}%"
      f"{100 * paper.HELDOUT_OVERALL['language_4_5']:>7.0f}%")
print("one-hot and language differ significantly:", policies_differ(k["onehot"], n["onehot"], k["language"],
                                                                    n["language"]))

# %% [markdown]
# ## Paraphrases: what the sentence encoder buys
#
# The policy reads only the embedding, so any wording the encoder maps near the original
# should work as well — and a wording it maps elsewhere should not. `bcz eval --paraphrase`
# runs each held-out task's scene and detector while the policy reads a rewording from
# `zeroshot.PARAPHRASES`: a close one ("put the grapes into the red bowl") and a far one
# ("move the bunch of grapes to the crimson dish").

# %%
encoder = language.SentenceEncoder()
para = {"original": ours["1"], "close": artifacts.load_result("ch7_paraphrase_close"), "far": artifacts.load_result("ch7_paraphrase_far")}
originals = [t.sentence for t in heldout]
sims = {w: np.array([zeroshot.cosine_similarity(encoder.embed([s, zeroshot.PARAPHRASES[s][i]]))[0, 1]
                     for s in originals]) for i, w in enumerate(("close", "far"))}
for w, doc in para.items():
    cos = "" if w == "original" else f", cosine to the original {sims[w].mean():.2f} on average"
    print(f"{w:>8}: mean success {100 * doc['mean_success']:.0f}%{cos}")

# %% [markdown]
# ## The geometry of the 128 task embeddings
#
# The cosine similarity of every pair of task sentences, ordered by family, then verb. Held-out
# sentences (bottom rows) sit close to the training sentences that share their verb and
# objects; that nearness is all the policy has to go on.

# %%
order = zeroshot.similarity_order()
vectors = encoder.embed([t.sentence for t in order])
matrix = zeroshot.cosine_similarity(vectors)
fig, ax = plt.subplots(figsize=(7, 6))
im = ax.imshow(matrix, cmap="viridis", vmin=0, vmax=1)
bounds = [i for i in range(1, len(order)) if order[i].family != order[i - 1].family]
for b in bounds:
    ax.axhline(b - 0.5, color="w", lw=1)
    ax.axvline(b - 0.5, color="w", lw=1)
ax.set_title("cosine similarity of the 128 task embeddings (21-task | 79-task | held-out)", fontsize=9)
fig.colorbar(im, ax=ax, fraction=0.046)
plt.show()
for t in heldout[:3]:
    near = zeroshot.nearest_training_tasks(dict(zip([o.sentence for o in order], vectors)), t.sentence)
    print(f"{t.sentence!r} is nearest to", ", ".join(f"{s!r} ({c:.2f})" for s, c in near))

# %% [markdown]
# ## Paper vs ours, and what we tried
#
# | | paper | this book |
# |---|---|---|
# | training data | 25,877 robot episodes (expert + HG-DAgger) and 18,726 human videos, 100 tasks | 40 scripted demonstrations per task, 100 tasks (4,000 episodes) |
# | policy | ResNet-18 with FiLM, full width, about 200 px | the same design at width 32, 64 px (chapter 4) |
# | training | days on accelerators | 20,000 steps of 32 states, about an hour on one CPU core |
# | sentence encoder | Universal Sentence Encoder (512-d) | MiniLM (384-d), frozen (chapter 4) |
# | held-out, language | 38% (1 distractor), 32% (4–5); non-zero on 24 of 28 (§6.2) | in the tables above |
#
# The targets this chapter set itself — held-out mean success of at least 40% with
# non-zero success on at least 20 of the 28 tasks, and one-hot within 10 points of
# language on the training tasks — are for the policy to meet; here is what it did, attempt
# by attempt, as the paper's negative-results appendix would list them. Attempt 2 asks the
# opposite trade: chapter 4's first language policy (attempt 3), trained on only the 21 family-1 tasks but
# with twice the demonstrations per task and about three times the steps per task, on the same
# held-out episodes (`bcz reproduce --stage eval-21-heldout-1`).

# %%
def pct(value):
    return f"{100 * value:.0f}%" if value is not None else "-"


second = artifacts.load_result("ch7_attempt2_21task_heldout_1")
train21 = artifacts.load_result("ch4_21task_language")
attempts = [  # (attempt, held-out 1, 4-5, tasks > 0 with 1, training tasks: language, one-hot)
    ("1: chapter 4's recipe on 100 tasks x 40 demos, 20,000 steps", ours["1"]["mean_success"],
     ours["4-5"]["mean_success"], sum(r["success"] > 0 for r in ours["1"]["tasks"].values()),
     train["language"]["mean_success"], train["onehot"]["mean_success"]),
    ("2: chapter 4's 21-task policy (80 demos each, 12,000 steps)", second["mean_success"], None,
     sum(r["success"] > 0 for r in second["tasks"].values()), train21["mean_success"],
     artifacts.load_result("ch4_21task_onehot")["mean_success"]),
]
print(f"{'attempt':<62} {'held-out 1':>10} {'4-5':>6} {'> 0 (1)':>9} {'train lang':>10} {'one-hot':>8}")
for name, h1, h45, nonzero, tl, to in attempts:
    print(f"{name:<62} {pct(h1):>10} {pct(h45):>6} {nonzero:>9} {pct(tl):>10} {pct(to):>8}")
print("targets: held-out >= 40% and > 0 on >= 20 of 28; |one-hot - language| <= 10 points on training tasks")

# %% [markdown]
# **An honest reading.** The first attempt misses every target, and by far. On the held-out
# tasks the policy succeeded in 3 of 280 episodes with one distractor (1%, all three on
# pushing a bowl) and in none with 4–5, against the paper's 38% and 32%. The diagnostic of
# `tbl:traintest` points at the reason: on its own *training* tasks the same policy
# succeeds about as rarely — 3 of 210 episodes with language, 2 of 210 with one-hot, the
# two "within 10 points" only because both are near zero — where chapter 4's first 21-task
# policies reach 10% and 8%. A control layer that cannot do the tasks it was trained on has nothing to
# transfer, so held-out success says nothing yet about the embedding. The failure classes
# agree: in most held-out episodes the gripper never came near the named object ("never
# reached"), and in about a quarter it disturbed another one ("wrong object").
#
# The language side, on the other hand, is doing its part. Every held-out sentence lands
# next to the training sentences that share its verb and objects (cosine about 0.8 in the
# figure above), close paraphrases stay close to the original (0.89 on average) and far
# ones do not (0.50). While the policy fails on the original words, the paraphrase rows
# cannot show more than that: 1 of 280 episodes succeeded with the close rewordings, none
# with the far ones, against 3 with the original words.
#
# Attempt 2 trades tasks for depth and does no better where it matters: chapter 4's first 21-task
# policy, which succeeds 10% on its own tasks, succeeded in 4 of the 280 held-out episodes
# (1%; once picking up the pepper, three pushes). Neither policy has enough control to
# transfer.
#
# Why the control layer fails here is measured in chapter 4's ablation. The same compute
# spread over 100 tasks leaves each task about 200 of the 20,000 steps and 40
# demonstrations; one task alone needed 200 demonstrations and 3,000 steps of its own to
# reach 20% in this simulation. The next attempt is therefore more demonstrations per task
# with the steps to match: hours of CPU time per policy instead of one, which the stages
# of `bcz reproduce` can run (`--stage`, resumable) but this edition has not.

# %% [markdown]
# ## Summary
#
# * Zero-shot here means: one sentence, no demonstration; the policy's only handle on a new
#   task is where its embedding lands among the 100 it trained on.
# * Every number above is a success rate over 10 seeded episodes with its std of the mean;
#   with 10 episodes a task's rate is uncertain by ±15 points, so read the averages.
# * `tbl:traintest` separates the embedding from the control layer; paraphrases separate the
#   sentence encoder from the wording.

# %% [markdown]
# ## Exercises
#
# **Exercise 7.1 — a command of your own.** Write a new sentence for the held-out task
# "place banana in ceramic bowl" — not one of the 128 task sentences — that the sentence
# encoder still reads as that task (its embedding must be closest to that task's). Then the
# cell evaluates the policy on it.

# %%
my_command = ""  # Your sentence here.

grade = exercises.check_new_command(my_command, "place banana in ceramic bowl", encoder)
print(grade)
if grade.passed:
    mine = evaluate.evaluate_policy(loaded, ["place banana in ceramic bowl"], episodes=2, distractors=1, seed=3,
                                    conditioning="language", n_envs=2,
                                    embeddings={"place banana in ceramic bowl": encoder.embed([my_command])[0]})
    print(mine.table())

# %% [markdown]
# **Exercise 7.2 — do two policies differ?** Write `my_differ(k1, n1, k2, n2)`: True when
# success rates `k1/n1` and `k2/n2` differ at the 5% level under the pooled two-proportion
# z-test. Then use it on the one-hot and language rows above.

# %%
def my_differ(k1, n1, k2, n2):
    # Your code here.
    raise NotImplementedError


exercises.check_policies_differ(my_differ)
