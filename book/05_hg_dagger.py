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
# # Chapter 5 — Shared autonomy and HG-DAgger
#
# *Paper: §4 ("Shared Autonomy Data Collection", "Shared Autonomy Evaluation"), §6.3,
# Appendix K, Table `ablation-results` (right), the intervention-rate figure.*
#
# **After this chapter you can**
#
# 1. explain why a cloned policy drifts off the demonstrations, and how human-gated DAgger
#    (HG-DAgger) collects exactly the data that fixes it;
# 2. run a shared-autonomy episode: the policy drives, a supervisor takes over by a gating
#    rule and hands back, and every step records who was in control;
# 3. take over yourself with the teleop controls of chapter 2;
# 4. read the iterations, the intervention rate as a free live metric, and the equal-data
#    ablation, next to the paper's numbers.

# %% [markdown]
# ## Why plain behaviour cloning drifts
#
# A cloned policy is trained on the states the *operator* visited. Its own small errors
# take it to states no demonstration passed through — a gripper two centimetres too high,
# a cup nudged aside — where its predictions are worse, so the errors compound. Chapter 4
# showed it: over the cup the arm stops with its gripper half closed, a state the
# demonstrations never lingered in. DAgger's fix is to label the states the *policy*
# visits. BC-Z does it the human way (HG-DAgger, Kelly et al. 2019): the policy drives, a
# person watches with a hand on the override switch, takes over when the policy is about
# to fail, drives until the task is back on track, and lets go. Only the person's
# corrections are added to the data; the policy is retrained on the aggregate and deployed
# again. In the paper this went on for 16 iterations, and the number of take-overs per
# episode — the **intervention rate** — doubled as a free estimate of how good the
# deployed policy was.

# %%
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering; set before mujoco starts

import json
from dataclasses import asdict

import matplotlib.pyplot as plt
import numpy as np

from bcz_lib import artifacts, conditioning, gate, live_metric, modes, paper, policy, shared_autonomy, teleop
from bcz_lib.exercises import ch5 as exercises
from bcz_lib.sim.env import make_env
from bcz_lib.stats import format_rate, two_proportion_p_value, wilson_interval
from bcz_lib.supervisor import Supervisor

SIZES = modes.sizes()
policy.set_threads(1)
print("mode:", modes.mode())

# %% [markdown]
# ## The supervisor and its gating rule
#
# Our person at the clutch is scripted. At every step it asks the task's scripted expert
# (chapter 2) what *it* would do from the current state and judges the policy's step wrong
# when it points the wrong way, makes no progress, or has the gripper wrong; a few wrong
# steps in a row, or an imminent failure (an object dropped in mid-air, pushed out of
# reach), and it takes over. It hands back once the expert has reached its next sub-goal.
# The thresholds:

# %%
print(json.dumps(asdict(gate.DEFAULT_RULE), indent=1))

# %% [markdown]
# ## Is the gate right? False alarms and misses
#
# A gate is only as good as the moments it picks. One that fires on a driver that would
# have succeeded costs the person's time and records states the policy already handles;
# one that stays quiet while a policy fails records no correction at all. `bcz bench gate`
# (`bcz_lib.gate_audit`) measures both in *shadow mode*: a driver drives whole episodes of
# the 8-task subset while the supervisor only watches, and every rule is replayed over the
# same recorded steps. Two drivers that do not fail (chapter 3's oracle with 6 mm of noise
# on every step, and chapter 2's seven scripted operators) give the false alarms; chapter
# 4's best one-hot policy gives the misses (its failed episodes in which a rule never
# fired). Five rules: the thresholds above judged against the recording expert's next raw
# command (`expert`, this chapter's first gate), and the same thresholds, a stricter and a
# more lenient set judged against the oracle's App. C label of the current state, the label
# a policy is trained to predict (`oracle`, `oracle-strict`, `oracle-lenient`), and the rule
# this section arrives at (`oracle-progress`, read on below).

# %%
def gate_table(audit: dict) -> dict:
    """Print one audit's rules: false alarms per good driver, misses on the policy; return the rates."""
    print(f"{'rule':>15} {'false alarms: oracle':>22} {'operators':>16} {'misses: policy':>18}   take-overs per episode")
    for name, cells in audit["rules"].items():
        fa = [cells[d]["false_alarm"] for d in ("oracle", "operator")]
        miss = cells["policy"]["miss"]
        print(f"{name:>15} " + " ".join(f"{r['count']:>4}/{r['of']:<3} = {r['rate']:4.0%}   " for r in fa)
              + f"{miss['count']:>4}/{miss['of']:<3} = {miss['rate']:4.0%}   "
              + " / ".join(f"{cells[d]['takeovers_per_episode']:.1f}" for d in ("oracle", "operator", "policy")))
    print(f"{len(audit['tasks'])} tasks x {audit['episodes_per_task']} episodes per driver; "
          f"the policy succeeded in {audit['rules']['oracle']['policy']['successes']} of "
          f"{audit['rules']['oracle']['policy']['episodes']}")
    return {(n, d): c[d]["false_alarm" if d != "policy" else "miss"] for n, c in audit["rules"].items()
            for d in ("oracle", "operator", "policy")}


audit = artifacts.load_result("ch5_gate_audit")
found = gate_table(audit)
print("regenerate:", artifacts.regenerate_command("results/ch5_gate_audit.json"))
rate = {k: v["rate"] for k, v in found.items()}
assert rate["oracle", "oracle"] == 0 and rate["expert", "oracle"] > 0.5 and rate["oracle", "operator"] > 0.3
assert rate["oracle-lenient", "operator"] < rate["oracle", "operator"] and rate["oracle-lenient", "policy"] > 0.1

# %% [markdown]
# Judged against the oracle's label, the chapter's thresholds stop firing on an
# expert-quality driver: no false alarm in 80 episodes of the noisy oracle, where the
# raw-command gate fired in four of five (a label over the adaptive horizon is not the
# recording expert's next 10 Hz command, and a policy predicts labels). That driver executes
# the very label the rule judges against, plus 6 mm of noise, so its zero says the thresholds
# tolerate that much noise, no more; and a watcher's expert is operator "ada", so the
# raw-command gate judges ada's own episodes (one in seven) against themselves. They still fire on
# about half of the operators' demonstrations: slow and hesitating operators look
# "stalled", other approach heights "off course", against a teacher that moves at full
# speed. The lenient set (90 degrees, 8 steps of patience) fires on few operators but misses
# one failure in five; the strict set fires on nearly every operator.
#
# **What the step rules miss.** The audit keeps every episode's situations
# (`--save-episodes`), so a new rule is scored on them in a second, without driving again
# (`bcz bench gate --replay`). The failures the lenient set missed were nearly all of one
# kind: the policy hovers over the object, or grasps and loses it again and again, for the
# whole episode; at each step it moves roughly the right way, so no step rule fires for long.
# What gives it away is the plan: the oracle's sub-goal (approach, lift, carry) never
# changes. Rule (d) takes over when the plan has sat in one phase for more than 50 steps
# (5 s). Replayed over these episodes with a grid of thresholds, the best rule that fires on
# at most one good episode per driver is `oracle-progress` (`bcz_lib.gate.ORACLE_RULE`: 90
# degrees and 15 steps of patience per step, plus (d)). Chosen on these episodes, its
# figures here flatter it; the audit below measures it on fresh ones (another seed: other
# layouts, noise and operators' draws), where nothing was chosen.

# %%
check = artifacts.load_result("ch5_gate_audit_check")
held = gate_table(check)
print("regenerate:", artifacts.regenerate_command("results/ch5_gate_audit_check.json"))
good = [held["oracle-progress", d] for d in ("oracle", "operator")]
pooled = sum(r["count"] for r in good), sum(r["of"] for r in good)
print(f"oracle-progress on fresh episodes: {pooled[0]}/{pooled[1]} = {pooled[0] / pooled[1]:.1%} false alarms over "
      f"both good drivers; misses {held['oracle-progress', 'policy']['count']}/{held['oracle-progress', 'policy']['of']}")
assert [r["count"] for r in good] == [2, 1] and pooled[1] == 160 and held["oracle-progress", "policy"]["count"] == 2
assert held["oracle-lenient", "policy"]["count"] == 10 and held["oracle", "policy"]["count"] == 5

# %% [markdown]
# On fresh episodes the rule keeps most of its promise: it fires in 3 of 160 good episodes
# (1.9%; 2 of 80 noisy-oracle episodes, 2.5%, where the noise made a grasp or a carry take
# more than 5 s, and 1 of 80 operators) and misses 2 of 68 policy failures, where the
# lenient set misses 10 and the chapter's thresholds 5. Pooled over the good drivers it
# meets the goal of at most 2% false alarms; per driver the oracle's 2 of 80 is just above
# it, and with 80 episodes a driver the interval runs to 9%. It is the rule the oracle
# supervisor uses (`ORACLE_RULE`); the first HG-DAgger runs below were made with the
# raw-command gate, before this audit, the 21-task runs after them with this one.

# %% [markdown]
# ## One shared-autonomy episode
#
# Chapter 4's first shipped language policy (attempt 3: 80 demonstrations per task) drives "place the bottle in the ceramic bowl";
# the supervisor watches. The strip below marks who was in control at each step.

# %%
loaded = policy.load_policy(artifacts.data_path("checkpoints/policy_language.safetensors"))
TASK = "place the bottle in the ceramic bowl"
embedding = conditioning.embedding_table([TASK], "language")[0]
env = make_env(TASK, distractors=1, seed=5, image_size=loaded.config.image_size)
session = teleop.TeleopSession(env, operator="supervisor", kind="hgdagger")
supervisor = Supervisor(TASK, operator="ada", seed=5)
outcome = shared_autonomy.run_shared_autonomy(session, shared_autonomy.policy_function(loaded, embedding), supervisor,
                                              seed=5)
episode = session.last.episode
print(f"success {outcome.success}, {outcome.interventions} take-over(s), {outcome.intervention_steps} of "
      f"{outcome.length} steps by the supervisor; {outcome.notes() or 'no take-overs'}")
fig, ax = plt.subplots(figsize=(10, 1.2))
ax.imshow(np.asarray(episode.interventions, float)[None], aspect="auto", cmap="coolwarm", vmin=0, vmax=1)
ax.set_yticks([])
ax.set_xlabel("step (red: supervisor in control, blue: policy)")
plt.show()

# %% [markdown]
# ## Your turn at the clutch
#
# The same controls as chapter 2, with autonomy engaged (button **Y**): the policy drives
# whenever the clutch is released; hold it and the sliders drive. Every step you drive is
# recorded as an intervention. Headless, the cell after the widgets plays a reader who lets
# the policy drive, takes over for a few steps to lift the arm, and hands back.

# %%
you = teleop.TeleopSession(env, operator="you", kind="hgdagger",
                           policy=shared_autonomy.policy_function(loaded, embedding))
you.reset(seed=9)
teleop.teleop_widgets(you)

# %%
you.reset(seed=9)
you.engage()                      # Y: the policy drives
you.press_a()                     # A: record
for t in range(12 if modes.is_quick() else 30):
    if t == 4:
        you.hold_clutch()         # take over ...
    if t == 8:
        you.release_clutch()      # ... and hand back
    you.step(np.r_[0, 0, 0.02, 0, 0, 0] if you.clutch_held else None)
mine = you.press_x()
print(f"your episode: {mine.length} steps, {mine.interventions} intervention(s), "
      f"{int(np.count_nonzero(mine.episode.interventions))} steps by you")
env.close()

# %% [markdown]
# ## HG-DAgger iterations
#
# `bcz dagger` repeats: deploy the latest policy in shared autonomy for 10 episodes per
# task, aggregate the supervisor's corrections with the data so far, fine-tune, deploy
# again. Fine-tuned, not retrained from scratch: each iteration starts from the deployed
# policy's weights (2,000 steps at a lower rate, on all the data so far, so nothing is
# forgotten), because a from-scratch run costs half an hour per iteration on two CPU cores;
# the equal-data ablation below does train its policies from scratch. The shipped run (`bcz reproduce --stage dagger-8`) does four iterations on the
# paper's 8-task subset, starting from 40 expert demonstrations per task.

# %%
doc = artifacts.load_result("ch5_dagger_8task")
rows = doc["iterations"]
k = [r["iteration"] for r in rows]
fig, ax = plt.subplots(1, 2, figsize=(10, 3.2))
ax[0].errorbar(k, [r["intervention_rate"] for r in rows], [r["intervention_rate_std"] for r in rows], marker="o")
ax[0].set_xlabel("iteration (policy deployed)")
ax[0].set_ylabel("interventions per episode")
ax[1].errorbar(k, [100 * r["autonomous_success"] for r in rows], [100 * r["autonomous_success_std"] for r in rows],
               marker="o", color="tab:green")
ax[1].set_xlabel("iteration (policy deployed)")
ax[1].set_ylabel("autonomous success (%)")
plt.tight_layout()
plt.show()
for r in rows:
    print(f"iteration {r['iteration']}: {r['episodes']} episodes, {r['intervention_rate']:.2f} interventions/episode, "
          f"autonomous success {format_rate(r['autonomous_success'], r['autonomous_success_std'])}, "
          f"with help {format_rate(r['success'], r['success_std'])}; take-overs {r['takeover_reasons']}")

# %% [markdown]
# **Reading the iterations.** Four iterations did not move this policy. It needed about
# three take-overs per episode in every iteration; with the supervisor's help 70–80% of
# the episodes finished, but none finished without it. Most take-overs were "off-course":
# the policy heads somewhere the expert's plan does not. Evaluated alone (below), the four
# deployed policies succeed on 0–1% of the subset's episodes. HG-DAgger corrects a policy
# that is *nearly* right in the states it visits; a policy that cannot yet grasp at all is
# mostly corrected back to the demonstrations it already had, and 2,000 fine-tuning steps
# per iteration on a few hundred intervention steps do not change that. The paper ran 16
# iterations on a policy that already succeeded a third of the time.

# %% [markdown]
# ## HG-DAgger over the 21-task family, the oracle at the clutch
#
# The runs above judged the policy against the recording expert's raw command, the gate
# the audit above retired, and deployed chapter 4's *first* policy. The runs of this
# section change the supervisor: the oracle watches (`ORACLE_RULE`), drives a take-over
# with its own App. C labels and records them, the very targets the policy is trained on
# (`bcz dagger --supervisor oracle`). They cover the whole 21-task family, 10 episodes per
# task and iteration, and fine-tune 3,000 steps on the aggregate, whose demonstrations are
# chapter 4's 40 DART episodes per task (`bcz reproduce --stage dagger-21-onehot-oracle-1`,
# 34 minutes). The first run starts from the one-hot policy trained on those DART
# demonstrations alone (11% in chapter 4's protocol). Per task: take-overs per episode
# while collecting, the episodes that succeeded with none (the paper's *autonomous
# success*) and with the oracle's help, and chapter 4's evaluation of the policy deployed
# (before) and of the one the iteration trained (after).

# %%
def iteration_table(row: dict, before: dict, after: dict) -> None:
    """One oracle-supervised iteration per task, beside the deployed and the trained policy evaluated alone."""
    print(f"{'task':<44}{'take-overs':>11}{'autonomous':>11}{'with help':>10}{'alone: before':>15}{'after':>7}")
    for task, cell in row["per_task"].items():
        print(f"{task:<44}{cell['intervention_rate']:>11.1f}{cell['autonomous_success']:>11.0%}{cell['success']:>10.0%}"
              f"{before['tasks'][task]['success']:>15.0%}{after['tasks'][task]['success']:>7.0%}")
    print(f"{'all 21':<44}{row['intervention_rate']:>11.2f}{row['autonomous_success']:>11.0%}{row['success']:>10.0%}"
          f"{before['mean_success']:>15.0%}{after['mean_success']:>7.0%}   take-overs: {row['takeover_reasons']}")


oracle_run = artifacts.load_result("ch5_dagger21_onehot_oracle/iteration_01")
dart_before = artifacts.load_result("ch4_21task_onehot_dart")
dart_after = artifacts.load_result("ch5_dagger21_onehot_oracle/eval_iteration_01")
iteration_table(oracle_run, dart_before, dart_after)
print("regenerate:", artifacts.regenerate_command("results/ch5_dagger21_onehot_oracle/iteration_01.json"))
alone = [round(210 * d["mean_success"]) for d in (dart_before, dart_after)]
assert alone == [23, 23] and oracle_run["episodes"] == 210 and round(100 * oracle_run["success"]) == 55
assert round(oracle_run["intervention_rate"], 2) == 1.85 and round(100 * oracle_run["autonomous_success"]) == 7
assert oracle_run["interventions"] == 389 and oracle_run["train_states"] == 34210
assert oracle_run["dataset"]["hgdagger_successful"] == 116

# %% [markdown]
# **Reading the oracle's first iteration.** The oracle's gate asks for less than the first
# gate did: 1.85 take-overs per episode instead of about three, most of them "off-course"
# (the policy heads away from the label) and "no-progress" or "stalled" (it hovers), and
# 7% of the episodes needed none. With its help 55% of the episodes finish, and that is
# the trouble: a take-over hands back once the oracle's plan reaches its next sub-goal,
# and the policy, on its own again, loses the task as it did before. The iteration
# recorded 389 take-overs, but it trained only on those of the 116 episodes that succeeded:
# 34,210 training states, of which about 2,900 are its own and the rest the DART
# demonstrations' (31,267 in the DART policy's run). Evaluated alone, the policy it
# trained does exactly as well as the one deployed: 23 of 210 episodes before and after,
# the arm circle solved, most picks never.
# One iteration this size is no lever for a policy this weak; the next run changes what it
# starts from and what it keeps.

# %% [markdown]
# The second run starts from chapter 4's best one-hot policy (attempt 8, 400 scripted
# demonstrations per task: 41% through its temporal ensemble), the regime the paper ran
# HG-DAgger in, a policy that already does a third of its episodes. Two more things change
# with it, each because the first run did them wrong, not as tuning: the policy drives
# through the same temporal ensemble it is evaluated with (`--ensemble 10`; the first run
# executed step 0 alone, a worse policy than the one evaluated), and the take-overs of the
# episodes that failed are kept (`--failed-takeovers`: the oracle's label of a state is
# right however the episode ended; the first run dropped the 45% that failed). The
# aggregate's demonstrations are still the 40 DART episodes per task, not the 400 this
# policy was trained on (`bcz reproduce --stage dagger-21-onehot-x400-1`, 24 minutes).

# %%
x400_run = artifacts.load_result("ch5_dagger21_onehot_x400/iteration_01")
x400_before = artifacts.load_result("ch4_21task_400demos_onehot_ensemble")
x400_after = artifacts.load_result("ch5_dagger21_onehot_x400/eval_iteration_01")
iteration_table(x400_run, x400_before, x400_after)
print("regenerate:", artifacts.regenerate_command("results/ch5_dagger21_onehot_x400/iteration_01.json"))
moved = {t: (x400_before["tasks"][t]["successes"], x400_after["tasks"][t]["successes"]) for t in x400_before["tasks"]}
print("the largest moves:", sorted(moved.items(), key=lambda kv: abs(kv[1][1] - kv[1][0]))[-4:])
print("before vs after: p =", round(two_proportion_p_value(86, 210, 88, 210), 2))
assert [round(210 * d["mean_success"]) for d in (x400_before, x400_after)] == [86, 88]
assert round(x400_run["intervention_rate"], 2) == 0.92 and round(100 * x400_run["autonomous_success"]) == 33
assert round(100 * x400_run["success"]) == 76 and x400_run["interventions"] == 193
reasons = x400_run["takeover_reasons"]
assert (reasons["off-course"], reasons["no-progress"] + reasons["stalled"]) == (71, 113)
assert round(100 * (1 - oracle_run["dataset"]["hgdagger_successful"] / oracle_run["episodes"])) == 45
assert moved["drag the ceramic bowl in a circle"] == (0, 9) and moved["place the pepper in the ceramic cup"] == (8, 3)

# %% [markdown]
# **Reading the second run.** A better policy asks for half the help: 0.92 take-overs per
# episode, a third of the episodes done with none, three in four done with the oracle's.
# Its take-overs are no longer mostly "off-course" (71 of 193): more are "no-progress" or
# "stalled" (113), a policy that is on the way but does not get there. Evaluated alone, the
# fine-tuned policy does 88 of 210 episodes against attempt 8's 86 (p = 0.84): no change
# overall, but not for want of change per task. Dragging the bowl in a circle went from 0
# to 9 of 10, and other tasks lost: placing the pepper in the cup from 8 to 3, in the bowl
# from 9 to 5. The fine-tuning set explains both: 3,000 steps on the aggregate, whose
# demonstrations are 40 DART episodes per task and not the 400 the policy learnt from, pull
# the policy towards what 40 episodes teach, better on the tasks whose DART demonstrations
# are good, worse where attempt 8's skill came from its 400. The next run aggregates the
# take-overs with the policy's own demonstrations (`bcz reproduce --stage demos-21x400`
# regenerates them).

# %% [markdown]
# Two more runs from attempt 8 follow, each one change from the one before. **own400**
# aggregates the same take-overs with the policy's own 400 scripted demonstrations per
# task (`bcz reproduce --stage dagger-21-onehot-own400-1`). With 8,400 demonstrations the
# take-overs become a sliver of the aggregate, so **share** then draws a fifth of every
# fine-tuning batch from them (`--takeover-share 0.2`, stage `dagger-21-onehot-share-1`).
# Both deploy attempt 8 with the same seed, so they collect the very same 210 episodes as
# x400; only what they train on differs.

# %%
runs_21 = {name: (artifacts.load_result(f"ch5_dagger21_onehot_{name}/iteration_01"),
                  artifacts.load_result(f"ch5_dagger21_onehot_{name}/eval_iteration_01"))
           for name in ("x400", "own400", "share")}
alone_21 = {name: after["tasks"] for name, (_, after) in runs_21.items()}
print(f"{'task':<44}{'attempt 8':>10}" + "".join(f"{name:>8}" for name in runs_21))
for task in x400_before["tasks"]:
    print(f"{task:<44}{x400_before['tasks'][task]['successes']:>10}"
          + "".join(f"{alone_21[name][task]['successes']:>8}" for name in runs_21))
totals = {name: round(210 * after["mean_success"]) for name, (_, after) in runs_21.items()}
print(f"{'all 21 (of 210)':<44}{86:>10}" + "".join(f"{totals[name]:>8}" for name in runs_21))
for name, (row, _) in runs_21.items():
    print(f"{name}: {row['train_states']:,} training states, {row['interventions']} take-overs, "
          f"fine-tuning {row['train_wall_s'] / 60:.0f} min")
print("attempt 8 vs own400: p =", round(two_proportion_p_value(86, 210, totals["own400"], 210), 2),
      "| own400 vs share: p =", round(two_proportion_p_value(totals["own400"], 210, totals["share"], 210), 3))
assert totals == {"x400": 88, "own400": 91, "share": 67}
assert {runs_21[n][0]["interventions"] for n in runs_21} == {193}  # one collection, three ways to train on it
assert runs_21["own400"][0]["train_states"] == runs_21["share"][0]["train_states"] == 377628
circle = "drag the ceramic bowl in a circle"
assert [alone_21[n][circle]["successes"] for n in runs_21] == [9, 1, 1]
assert [alone_21[n]["place the pepper in the ceramic cup"]["successes"] for n in runs_21] == [3, 7, 6]
assert artifacts.load_result("ch4_21task_onehot_dart")["tasks"][circle]["successes"] == 3

# %% [markdown]
# **Reading own400 and share.** Aggregated with its own demonstrations, the fine-tuned
# policy keeps most of what attempt 8 knew: the pepper in the cup 7 of 10 (attempt 8: 8)
# instead of x400's 3, and in all it does 91 of 210 episodes, 43%, the best of the four runs (against
# attempt 8's 86, p = 0.62: one iteration buys little either way). It does not learn x400's
# circle (1 of 10 against 9), so that gain came with the 40 DART demonstrations of x400's
# aggregate (the DART policy itself drags the bowl in a circle 3 times in 10), not from
# the take-overs. Giving the take-overs a fifth of every batch is worse, not better: 67 of
# 210 (p = 0.016 against own400), down on most tasks, and still no circle. (A guess, not
# tested: a few thousand take-over states, weighted many times over the demonstration
# states, crowd out what the policy needs to keep.) own400's iteration 1 is the **one-hot
# policy of record**
# (`data/checkpoints/policy21_onehot.safetensors`, stage `record-21-onehot`), checked
# below on a seed it was not chosen on.

# %% [markdown]
# **A second iteration.** own400's iteration 2 (stage `dagger-21-onehot-own400-2`) deploys
# iteration 1's policy, collects another 210 episodes with the oracle at the clutch, adds
# their take-overs to the aggregate and fine-tunes again, 3,000 steps from iteration 1.

# %%
second = (artifacts.load_result("ch5_dagger21_onehot_own400/iteration_02"),
          artifacts.load_result("ch5_dagger21_onehot_own400/eval_iteration_02"))
right2 = round(210 * second[1]["mean_success"])  # counted as `totals` counts
p_second = two_proportion_p_value(totals["own400"], 210, right2, 210)
print(f"collecting with iteration 1's policy: {second[0]['intervention_rate']:.2f} take-overs per episode "
      f"(iteration 1's collection: {runs_21['own400'][0]['intervention_rate']:.2f}), autonomous success "
      f"{100 * second[0]['autonomous_success']:.0f}% ({100 * runs_21['own400'][0]['autonomous_success']:.0f}%)")
print(f"iteration 2 alone: {right2}/210 = {right2 / 2.1:.0f}% (iteration 1: {totals['own400']}/210; p = {p_second:.2f})")
assert right2 == 89 == sum(t["successes"] for t in second[1]["tasks"].values()) and p_second > 0.8
assert second[0]["policy_deployed"] == runs_21["own400"][0]["policy_trained"] and second[0]["init"] == "previous"
assert (second[0]["interventions"], runs_21["own400"][0]["interventions"], second[0]["dataset"]["hgdagger"]) == (209, 193, 420)
assert round(second[0]["intervention_rate"], 2) == 1.00 and round(100 * second[0]["autonomous_success"]) == 32

# %% [markdown]
# It moves by noise: 89 of 210 against 91, with about as many take-overs per episode while
# collecting (1.00 against 0.92: 209 against 193) and as few episodes done with none (32%
# against 33%). The first round's 193 take-overs did not make the policy need less help.
# The record stays iteration 1.

# %% [markdown]
# **More iterations, more steps.** The language run's iteration 2
# (`dagger-21-language-own400-2`) and, for both records, the policy trained 12,000 more
# steps on its run's whole aggregate, four times an iteration's fine-tuning, at its rate
# and recipe (`extend-21-<c>`, `eval-21-<c>-extend`): each iteration's validation loss was
# still falling when its 3,000 steps ended.

# %%
def seed0_successes(stem: str) -> int:
    return sum(t["successes"] for t in artifacts.load_result(stem)["tasks"].values())


attempt8_language = seed0_successes("ch4_21task_400demos_language_ensemble")
language_first = seed0_successes("ch5_dagger21_language_own400/eval_iteration_01")
more = {"language, iteration 2": ("ch5_dagger21_language_own400/eval_iteration_02", attempt8_language),
        "language, record + 12,000 steps": ("ch5_dagger21_language_extend", attempt8_language),
        "one-hot, record + 12,000 steps": ("ch5_dagger21_onehot_extend", totals["own400"])}
for what, (stem, before) in more.items():
    more[what] = seed0_successes(stem), two_proportion_p_value(before, 210, seed0_successes(stem), 210)
    print(f"{what}: {more[what][0]}/210 on seed 0 (its record there: {before}; p = {more[what][1]:.2f})")
print(f"the language run's iteration 1: {language_first}/210; the one-hot run's iteration 2: {right2}/210")
assert (attempt8_language, totals["own400"], language_first, right2) == (88, 91, 79, 89)
assert [n for n, _ in more.values()] == [80, 90, 91] and all(p > 0.4 for _, p in more.values())

# %% [markdown]
# None moves by a detectable amount: the language run's second iteration does 80 of 210
# (its first: 79; attempt 8: 88), and four times the fine-tuning leaves both records where
# they were (90 against 88, 91 against 91; the one-hot one also saw iteration 2's
# take-overs, and iteration 2 itself did 89). One training seed and 210 episodes each, so
# only a difference of about 13 points would show; within that, 12,000 more steps at the
# fine-tuning rate do not lift the 21-task learner. The records stay as they are.

# %% [markdown]
# **The policies of record, checked.** The issue's check runs the exported checkpoint exactly
# as a reader would, `bcz eval --checkpoint data/checkpoints/policy21_onehot.safetensors
# --family 21-task --distractors 1-5 --seed S --json`, on a seed a helper chose after the
# policy was (stages `check-21-onehot`, `check-21-language`); the checkpoint carries its
# temporal ensemble of 10, so `bcz eval` runs it that way unless told `--ensemble 1`. The
# language record is attempt 8 itself (`record-21-language` re-exports it with that
# setting): its own400 iteration did 79 of 210 on seed 0 against attempt 8's 88, so no
# HG-DAgger iteration has yet earned the place.

# %%
RECORDS = {"onehot": (91, 0.42), "language": (88, 0.40)}  # seed-0 successes where each was chosen; the paper's rate
checked = {}
for c, (seed0, paper_rate) in RECORDS.items():
    check = artifacts.load_result(f"ch4_21task_record_{c}_check")
    record = policy.load_policy(artifacts.data_path(f"checkpoints/policy21_{c}.safetensors"))
    right = sum(t["successes"] for t in check["tasks"].values())
    low, high = wilson_interval(right, 210)
    checked[c] = right, low, high, two_proportion_p_value(seed0, 210, right, 210)
    print(f"{c}: made by {record.extra['command'][:60]}...")
    print(f"    seed {check['seed']}: {right}/210 = {right / 2.1:.1f}% [{100 * low:.0f}, {100 * high:.0f}] "
          f"(seed 0, where it was chosen: {seed0}/210, p = {checked[c][3]:.2f}); the paper: {paper_rate:.0%}")
    assert policy.deployed_ensemble(record.extra) == 10 and check["config"]["ensemble"] == 10
    assert check["seed"] != 0 and "--ensemble" not in check["command"]
assert [checked[c][0] for c in RECORDS] == [77, 78]
assert all(checked[c][1] < RECORDS[c][1] < checked[c][2] for c in RECORDS)  # inside each interval ...
assert all(checked[c][0] / 210 < RECORDS[c][1] for c in RECORDS)  # ... and below each rate
assert [round(checked[c][3], 2) for c in RECORDS] == [0.16, 0.32]

# %% [markdown]
# On the fresh seed the one-hot record does 77 of 210 episodes, 37% [30, 43], and the
# language record 78, 37% [31, 44]: each interval holds the paper's 42% and 40%, but each
# measured rate is below it, and below what the same policy did on seed 0 (91 and 88; p =
# 0.16 and 0.32). Both were picked as the best of several runs on seed 0, so their seed-0
# figures are flattered by the choice as well as by seed noise; the checks are the ones to
# believe. (The one-hot check also runs the fp16 export where seed 0 ran the run's fp32
# weights; that difference is not measured apart.) The issue's bars, 42% and 40% measured
# on someone else's seed, are not met.

# %% [markdown]
# ## The intervention rate as a live metric
#
# Is the intervention rate, counted for free while collecting, an estimate of how well the
# deployed policy does on its own? The paper plots the mean number of interventions of
# each policy evaluated during collection against its success. Our supervisor is strict:
# it took over at least once in almost every episode, so "success without any
# intervention" during collection is zero nearly everywhere and says nothing. So each
# deployed policy was *also* evaluated alone, no supervisor, 10 episodes per task, with
# the same seeds (`bcz reproduce --stage eval-5-iteration-k`, `eval-5-live-iteration-k`).
# Two runs give the points: the 8-task run above, and a shorter one
# (`bcz reproduce --stage dagger-live`: three iterations on the four tasks the shipped
# policy sometimes does alone — knocking over, pushing, the arm circle). One point per
# (iteration, task): its intervention rate while collecting, its success alone.

# %%
live = artifacts.load_result("ch5_dagger_live")


def cells(run, stem):
    """(intervention rate, evaluated success) of every (iteration, task) of a run."""
    out = []
    for r in run["iterations"]:
        ev = artifacts.load_result(f"{stem.format(k=r['iteration'])}")
        out += [(c["intervention_rate"], ev["tasks"][t]["success"]) for t, c in r["per_task"].items()]
    return np.array(out)


points = {"8-task run": cells(doc, "ch5_iteration{k}_8task"), "live run": cells(live, "ch5_live_iteration{k}")}
everything = np.vstack(list(points.values()))
r_all = live_metric.intervention_success_correlation(everything[:, 0], everything[:, 1])
plt.figure(figsize=(5, 3.6))
for name, xy in points.items():
    plt.scatter(xy[:, 0], 100 * xy[:, 1], alpha=0.6, label=f"{name} ({len(xy)} cells)")
plt.xlabel("interventions per episode (while collecting)")
plt.ylabel("success alone (%)")
plt.title(f"Pearson r = {r_all:.2f} over {len(everything)} (iteration, task) cells", fontsize=9)
plt.legend(fontsize=7)
plt.show()
live_xy = points["live run"]
print(f"r over all cells: {r_all:.2f}; over the live run's {len(live_xy)}: "
      f"{live_metric.intervention_success_correlation(live_xy[:, 0], live_xy[:, 1]):.2f}")
for r in live["iterations"]:
    ev = artifacts.load_result(f"ch5_live_iteration{r['iteration']}")
    print(f"live run, iteration {r['iteration']}: {r['intervention_rate']:.2f} interventions/episode, success alone "
          f"{100 * ev['mean_success']:.0f}%, during collection without any intervention "
          f"{100 * r['autonomous_success']:.0f}%")
for r in rows:
    ev = artifacts.load_result(f"ch5_iteration{r['iteration']}_8task")
    print(f"8-task run, iteration {r['iteration']}: {r['intervention_rate']:.2f} interventions/episode, success alone "
          f"{100 * ev['mean_success']:.0f}%")

# %% [markdown]
# **Reading the live metric.** Over all cells the correlation is negative, as in the
# paper — but only because the 8-task cells sit at zero success with about three
# take-overs each. *Within* the live run it is positive: the arm circle draws the most
# take-overs and is among the tasks the policy does best. Our scripted supervisor is not the
# paper's person. It judges every step against the expert's own path (off by more than
# 60 degrees for four steps: take over), so it intervenes whenever the policy takes a
# different road, failing or not, and long tasks give it more steps to object to. A
# gating rule that fires only when failure is imminent would make the rate a better proxy
# for success; exercise 5.2 measures exactly that trade-off, in false alarms.

# %% [markdown]
# **With the oracle at the clutch.** The oracle's gate fires when the policy's step departs
# from the label it is trained to predict, or its plan stops progressing, not whenever it
# takes another road; on good drivers it fired in 2% of the episodes. So its take-overs
# should track failure, and "success without any take-over" during collection, the paper's
# own measure, is no longer zero nearly everywhere. The cells: every task of the two
# oracle-supervised runs' first iteration, the DART policy and chapter 4's best one (the
# next section), each from 10 episodes while collecting, beside the deployed policy's
# success in chapter 4's evaluation.

# %%
oracle_cells = {"DART policy": (oracle_run, dart_before), "attempt 8": (x400_run, x400_before)}
plt.figure(figsize=(5, 3.6))
xs, ys, alone = [], [], []
for name, (row, evaluated) in oracle_cells.items():
    rate, auto = live_metric.iteration_points({"iterations": [row]}, per_task=True)
    plt.scatter(rate, 100 * np.array(auto), alpha=0.6, label=f"{name} ({len(rate)} tasks)")
    xs += rate
    ys += auto
    alone += [evaluated["tasks"][t]["success"] for t in row["per_task"]]
r_oracle = live_metric.intervention_success_correlation(xs, ys)
r_alone = live_metric.intervention_success_correlation(xs, alone)
plt.xlabel("take-overs per episode (while collecting)")
plt.ylabel("autonomous success while collecting (%)")
plt.title(f"Pearson r = {r_oracle:.2f} over {len(xs)} (policy, task) cells", fontsize=9)
plt.legend(fontsize=7)
plt.show()
print(f"r (take-overs, autonomous success while collecting) = {r_oracle:.2f} over {len(xs)} cells; "
      f"(take-overs, success alone in chapter 4's evaluation) = {r_alone:.2f}; paper: strongly negative")
r_attempt8 = live_metric.intervention_success_correlation(*live_metric.iteration_points({"iterations": [x400_run]},
                                                                                      per_task=True))
print(f"attempt 8's 21 cells alone: r = {r_attempt8:.2f}")
assert len(xs) == 42 and round(r_oracle, 2) == -0.82 and round(r_alone, 2) == -0.74 and round(r_attempt8, 2) == -0.78

# %% [markdown]
# With a gate that fires on failure rather than on difference, the intervention rate
# becomes the live metric the paper describes: r = −0.82 between a (policy, task) cell's
# take-overs per episode and its autonomous success while collecting, over 42 cells that
# run from 0 to 100%, and −0.74 against the deployed policy's success alone in chapter 4's
# separate evaluation. It is not only the arm circle (no take-over, every episode done)
# pulling the line: attempt 8's 21 cells alone, most of them between 0 and 80%, give
# r = −0.78. The paper's figure has one point per policy over its whole task mix; with
# 10 episodes a cell, ours are noisier and more of them.

# %% [markdown]
# ## The equal-data ablation (§6.3, App. K)
#
# Same number of episodes per task, spent two ways: 40 expert demonstrations, or 20 expert
# demonstrations plus 20 HG-DAgger episodes. The paper ran it on its one task, "place the
# bottle in the ceramic bowl", and on its 8-task subset. Here both run on `bcz bench
# learn`'s pixel arm, the single-task recipe that meets App. B's simulated check (chapter
# 4), with one policy conditioned on a one-hot of the task for the eight. The expert
# demonstrations are plain, as the paper's teleoperated ones are (no DART noise). The
# HG-DAgger episodes come in two rounds of 10 per task: the latest policy drives, the
# oracle's gate (above) takes over when it is about to fail, and only the states it drives
# are labelled and learned from; after each round the policy is fine-tuned on the
# aggregate. As in the paper, each arm's evaluated policy is then trained from scratch on
# its final dataset, with the same number of steps in every arm (7,000 on one task, 14,000
# on eight), and meets the same evaluation layouts (50 episodes on one task, 20 per task on
# eight), on bench-learn-check's seed. Beside them, the comparison the paper did not run:
# full DAgger (Ross et al.), the same 20 + 20 episodes with the policy driving (the oracle
# takes a shrinking share of the steps) and the oracle labelling the states it visits, held
# to the labels HG-DAgger asked for: each round keeps a uniform draw of as many states as
# HG-DAgger's round labelled, the same supervisor effort. On one task also DAgger with every
# visited state labelled, HG-DAgger's last fine-tuned policy evaluated as it was
# deployed, HG-DAgger whose take-overs last at least 40 steps, and the 20 demonstrations
# the mixed arms start from, alone, trained as long (what the 20 supervised episodes add),
# and an arm held to equal *labels* rather than equal episodes: the same 20 demonstrations
# and HG-DAgger episodes in four rounds of 20, until the take-overs have labelled about as
# many states as the expert arm's other 20 demonstrations. `bcz reproduce --stage
# equal-data-<1task|8task>-<arm>` reruns each arm.

# %%
from pathlib import Path

from bcz_lib.reproduce_dagger import EQUAL_RUNS, equal_data_result

PAPER = paper.ABLATION_HGDAGGER  # table:ablation-results, right
ARM_NAMES = {"expert": "100% expert", "expert-half": "the 50% expert alone", "hgdagger": "50% expert + 50% HG-DAgger",
             "hgdagger-finetuned": "... its last fine-tune, not retrained", "dagger": "50% + 50% DAgger, HG's labels",
             "dagger-all": "50% + 50% DAgger, every state labelled",
             "hgdagger-hold40": "50% + 50% HG-DAgger, take-overs held 40 steps",
             "hgdagger-labels": "50% expert + 80 HG-DAgger episodes (equal labels)"}
SHOWN = [("1task", "expert"), ("1task", "expert-half"), ("1task", "hgdagger"), ("1task", "hgdagger-finetuned"),
         ("1task", "dagger"), ("1task", "dagger-all"), ("1task", "hgdagger-hold40"), ("1task", "hgdagger-labels"),
         ("8task", "expert"),
         ("8task", "hgdagger"), ("8task", "dagger")]
assert set(EQUAL_RUNS) == set(SHOWN)  # every arm measured
equal = {run: artifacts.load_result(Path(equal_data_result(*run)).stem)["random"] for run in SHOWN}
print(f"{'arm':<40}{'setting':>7}{'success':>24}{'labels':>8}{'take-overs':>11}{'paper':>7}")
for (scope, arm), r in equal.items():
    labels = r["demo_states"] + r["corrective_states"]
    takeovers = sum(d["takeovers"] for d in r["dagger"]) if arm.startswith("hgdagger") else "-"
    theirs = f"{PAPER[scope, arm][0]:.0%}" if (scope, arm) in PAPER else "-"
    print(f"{ARM_NAMES[arm]:<40}{scope:>7}{r['successes']:>6}/{r['episodes']:<4}{r['success']:>5.0%} "
          f"[{r['wilson_low']:.0%}, {r['wilson_high']:.0%}]{labels:>8}{takeovers!s:>11}{theirs:>7}")
one = {arm: equal["1task", arm] for scope, arm in equal if scope == "1task"}
assert [one[a]["successes"] for a in ("expert", "hgdagger", "hgdagger-finetuned", "dagger", "dagger-all",
                                      "hgdagger-hold40", "expert-half")] == [30, 13, 17, 16, 19, 16, 9]
assert one["expert-half"]["demo_states"] == one["hgdagger"]["demo_states"] and one["expert-half"]["corrective_states"] == 0
assert one["hgdagger-hold40"]["corrective_states"] == 276
assert [d["takeovers"] for d in one["hgdagger-hold40"]["dagger"]] == [10, 5]
assert one["dagger-all"]["corrective_states"] == 948
assert one["hgdagger"]["corrective_states"] == one["dagger"]["corrective_states"] == 177
assert one["expert"]["demo_states"] == 1490 and one["hgdagger"]["demo_states"] == 732
p_one = two_proportion_p_value(30, 50, 13, 50)
print(f"\none task, expert vs HG-DAgger: p = {p_one:.4f}")
assert p_one < 0.001
gain = {arm: (one[arm]["successes"] - one["expert-half"]["successes"],
              one[arm]["demo_states"] + one[arm]["corrective_states"] - one["expert-half"]["demo_states"])
        for arm in ("expert", "hgdagger", "dagger", "dagger-all", "hgdagger-hold40")}
print("over the 20 demonstrations alone (9 of 50), successes gained per 100 labels added: "
      + ", ".join(f"{arm} +{k} for {n} ({100 * k / n:.1f})" for arm, (k, n) in gain.items()))
p_half = {arm: two_proportion_p_value(9, 50, one[arm]["successes"], 50) for arm in ("hgdagger", "dagger-all")}
print("the 20 alone vs " + ", ".join(f"{arm}: p = {p:.2f}" for arm, p in p_half.items()))
assert gain["expert"] == (21, 758) and gain["hgdagger"] == (4, 177) and gain["dagger-all"] == (10, 948)
assert [round(100 * k / n, 1) for k, n in (gain["hgdagger"], gain["expert"], gain["dagger-all"])] == [2.3, 2.8, 1.1]
assert (round(p_half["hgdagger"], 2), round(p_half["dagger-all"], 2)) == (0.33, 0.03)
assert (round(100 * one["expert-half"]["wilson_low"]), round(100 * one["expert-half"]["wilson_high"])) == (10, 31)
assert gain["dagger"] == (7, 177) and gain["hgdagger-hold40"] == (7, 276)
assert [round(100 * k / n, 1) for k, n in (gain["dagger"], gain["hgdagger-hold40"])] == [4.0, 2.5]

# %% [markdown]
# **Reading the ablation, one task.** The paper's order is reversed: 40 expert
# demonstrations place the bottle in 30 of 50 episodes (60% [46, 72]), 20 demonstrations
# and 20 HG-DAgger episodes in 13 (26% [16, 40]; p < 0.001), where the paper measured 27%
# against 53%. Evaluating HG-DAgger's last fine-tune instead of retraining (17 of 50) does
# not change the reading. What the 20 HG-DAgger episodes gave is the measurement that
# explains it: 18 take-overs and 177 labelled states, about 9 per episode, where one
# demonstration gives 37 (1,490 states in 40). The oracle's gate takes over only when the
# policy is about to fail and hands back once it is on track again, so at equal
# *episodes* the mixed arm learned from 909 states against the expert arm's 1,490. Held to
# those same 177 labels, full DAgger does no better (16 of 50, 32% [21, 46]): at this
# budget, HG-DAgger's choice of states does not beat DAgger's. But the count is not all of
# it: DAgger with every visited state labelled, 948 states from its
# 20 episodes and 1,680 in all (more than the expert arm's), reaches 19 of 50 (38% [26, 52]).
# Labels on the policy's own, mostly failing, states do not buy what 20 more clean
# demonstrations buy. They are not worthless, though: the 20 demonstrations the mixed arms
# start from, alone and trained as long, place the bottle in only 9 of 50 (18% [10, 31]).
# Over that start, HG-DAgger's 177 labels add 4 successes (p = 0.33, one seed), DAgger held
# to the same 177 adds 7, the 40-step take-overs' 276 add 7, DAgger's 948 add 10 (p = 0.03),
# and 20 more demonstrations' 758 labels add 21. Per 100 labels added that is 2.3, 4.0,
# 2.5, 1.1 and 2.8 successes in 50. The rates come from very different label counts (and
# returns fall as labels grow, as DAgger's every-state arm shows), and on these counts they
# cannot be told apart; an HG-DAgger episode here yields a quarter of a demonstration's
# labels. Whether labels are most of the gap is what the equal-labels arm below asks. Nor does a longer take-over: holding each one at least 40 steps (4 s)
# before the gate may hand back, one change to HG-DAgger's rule (`--hg-hold 40`), took over
# 15 times and labelled 276 states, 18 per take-over against 10, and reached 16 of 50 (32%
# [21, 46]; p = 0.51 against the 10-step rule, p = 0.005 against the expert arm). The
# paper's claim is about episodes of a human's time; in this simulator a demonstration
# costs the supervisor no more than a watched episode.

# %% [markdown]
# **At equal labels.** The counts above leave one question open: is a take-over label worth
# what a demonstration's label is? The equal-labels arm answers it on this task. Its 80
# HG-DAgger episodes labelled 726 states, against the 758 of the expert arm's other 20
# demonstrations, on the same 20 demonstrations and with the same 7,000 steps.

# %%
lab, expert1, half = one["hgdagger-labels"], one["expert"], one["expert-half"]
print(f"equal labels: {lab['successes']}/50 from {lab['corrective_states']} take-over labels, against "
      f"{expert1['successes']}/50 from {expert1['demo_states'] - half['demo_states']} demonstration labels "
      f"(p = {two_proportion_p_value(lab['successes'], 50, expert1['successes'], 50):.1e}); the 20 alone: {half['successes']}/50")
print("rounds (take-overs, labels, collection episodes that succeeded, ... with no take-over, of 20):",
      [(d["takeovers"], d["states"], d["rollout_success"], d["autonomous_success"]) for d in lab["dagger"]])
print("failures:", {arm: one[arm]["failures"] for arm in ("expert", "hgdagger", "hgdagger-labels")})
print("step-0 error on held-out demonstrations, cm:",
      {arm: one[arm]["step0_error"]["heldout"]["xyz_cm"] for arm in ("expert", "expert-half", "hgdagger",
                                                                     "hgdagger-hold40", "hgdagger-labels")})
print(f"over the 20 alone: +{lab['successes'] - half['successes']} for {lab['corrective_states']} labels "
      f"({100 * (lab['successes'] - half['successes']) / lab['corrective_states']:.2f} per 100)")
assert (lab["successes"], lab["corrective_states"], lab["demo_states"]) == (10, 726, 732)
assert expert1["demo_states"] - half["demo_states"] == 758
assert (round(100 * lab["wilson_low"]), round(100 * lab["wilson_high"])) == (11, 33)
assert round(two_proportion_p_value(10, 50, 13, 50), 2) == 0.48 and round(two_proportion_p_value(6, 20, 3, 20), 2) == 0.26
assert two_proportion_p_value(10, 50, 30, 50) < 1e-4 and round(two_proportion_p_value(10, 50, 9, 50), 2) == 0.80
assert [d["autonomous_success"] for d in lab["dagger"]] == [6, 6, 4, 3] and [d["takeovers"] for d in lab["dagger"]] == [17, 19, 22, 25]
assert (lab["failures"]["tipped"], expert1["failures"]["tipped"]) == (17, 3)
assert [one[a]["step0_error"]["heldout"]["xyz_cm"] for a in ("expert", "expert-half", "hgdagger", "hgdagger-hold40",
                                                              "hgdagger-labels")] == [1.156, 1.543, 1.592, 1.517, 1.84]

# %% [markdown]
# At equal labels the gap does not close. The 726 take-over labels add one success to the
# 20 demonstrations alone (10 of 50, 20% [11, 33], against 9; p = 0.80; 0.14 per 100
# labels), where 758 demonstration labels add 21 (30 of 50; p < 0.0001 between the two
# arms). Nor is it better than HG-DAgger at equal episodes (13 of 50; p = 0.48). The
# policies that collected did not get better over the four rounds: the episodes they
# finished alone went 6, 6, 4, 3 of 20 (6 against 3: p = 0.26), their take-overs 17, 19,
# 22, 25 (each round also fine-tunes 1,500 steps more, so this is not the labels alone).
# The final policy tips the bottle over in 17 of 50 episodes, the expert arm's in 3, and on
# held-out demonstration states its step-0 error is 1.84 cm, against 1.54 for the 20
# demonstrations alone and 1.52-1.59 for the arms with fewer take-overs. On this task, one
# seed, HG-DAgger's take-over labels are worth far less to this learner than a clean
# demonstration's, and labelling more of them does not recover the paper's App. K result
# (the paper did not run an equal-labels arm). Why they pull the fit away from the
# demonstrations (the oracle's recoveries from states the demonstrations never visit,
# learned by a network that cannot tell those states from nearby ones in 64 pixels, is one
# guess) is not measured here.

# %%
eight = {arm: equal["8task", arm] for scope, arm in equal if scope == "8task"}
assert [eight[a]["successes"] for a in ("expert", "hgdagger", "dagger")] == [17, 14, 15]
assert (round(100 * eight["dagger"]["wilson_low"]), round(100 * eight["dagger"]["wilson_high"])) == (6, 15)
assert eight["expert"]["episodes"] == eight["dagger"]["episodes"] == 160
assert eight["dagger"]["corrective_states"] == eight["hgdagger"]["corrective_states"] == 3669
assert round(two_proportion_p_value(17, 160, 14, 160), 2) == 0.57
for arm, r in eight.items():
    print(f"{ARM_NAMES[arm]}: " + ", ".join(f"{t.split(' the ')[-1]} {o['successes']}/{o['episodes']}"
                                             for t, o in r["tasks"].items()))
EIGHT_TASK_ROW = ("equal data, 8-task subset: expert / 50-50", "23% / 47%",
                  f"{eight['expert']['success']:.0%} / {eight['hgdagger']['success']:.0%} (160 episodes each)")

# %% [markdown]
# **Reading the ablation, eight tasks.** Here the recipe itself falls short: one policy for
# the eight tasks, with 40 episodes a task and 14,000 steps, succeeds in 17 of 160 episodes
# on expert demonstrations alone (11% [7, 16]) and 14 of 160 with half of them HG-DAgger's
# (9% [5, 14]; p = 0.57), against the paper's 23% and 47%. The two arms cannot be told
# apart, and neither reaches the 20% the issue asks of HG-DAgger. The HG-DAgger rounds took
# over 255 times in 160 episodes and labelled 3,669 states, 23 an episode (the policy fails
# more often on eight tasks), against the expert arm's 40 demonstrations a task.
# Full DAgger held to those same 3,669 labels (stage `equal-data-8task-dagger`) does as
# HG-DAgger does: 15 of 160 (9% [6, 15]). An earlier edition ran both settings with chapter 5's first gate and chapter 4's first
# policies, and every arm was at 0–5% (`data/results/ch5_ablation_*.json`).

# %% [markdown]
# ## Summary
#
# * A cloned policy drifts to states its data never covered; HG-DAgger labels exactly those,
#   with a person (here a scripted supervisor) taking over only when needed.
# * Every step of a shared-autonomy episode records who was in control; only the
#   supervisor's steps are trained on (all the oracle labelled, with `--supervisor
#   oracle-dagger`: full DAgger).
# * A gate judged against the label the policy learns, plus a no-progress rule, fires on
#   2% of good episodes; with it the intervention rate is a live estimate of policy
#   quality (r = −0.82).
# * Oracle-supervised iterations over the 21 tasks (one in each of four one-hot runs, a
#   second in the best and in the language run), and four times the fine-tuning on the
#   aggregate, moved success alone by little: the best run's first iteration,
#   attempt 8 aggregated with its own demonstrations, did 43% on seed 0 and 37% on a seed it
#   was not chosen on (the paper: 42%, after 16 iterations); its second did 42% on seed 0.
#   The language record, attempt 8 itself, did 37% there too (the paper: 40%).
# * The equal-data ablation reverses the paper's order on the bottle task at equal episodes
#   (60% expert, 26% HG-DAgger), and an arm held to equal labels does no better (20%): on
#   this task and seed, HG-DAgger's take-over labels are worth far less to the learner than
#   a clean demonstration's.
#
# **The paper and this book, chapter 5.** Every figure of ours below is read from
# `data/results/`.

# %%
box = [
    ("gate: false alarms on good drivers", "(not reported)", f"{pooled[0]}/{pooled[1]} episodes (oracle-progress)"),
    ("HG-DAgger iterations over the family", "16", "2 in each record's run, 1 in 3 others (21 tasks); "
                                                    "4 on the 8-task subset"),
    ("intervention rate vs autonomous success", "negative (figure)", f"r = {r_oracle:.2f}, {len(xs)} cells"),
    ("21-task one-hot after HG-DAgger", "42%", f"{checked['onehot'][0] / 210:.0%} on a helper's seed (policy of "
                                                f"record: attempt 8 + 1 iteration, own400)"),
    ("21-task language after HG-DAgger", "40%", f"{checked['language'][0] / 210:.0%} on a helper's seed (policy of "
                                                 f"record: attempt 8; its iteration did no better)"),
    ("equal data, bottle task: expert / 50-50", "27% / 53%", f"{one['expert']['success']:.0%} / "
                                                            f"{one['hgdagger']['success']:.0%} (50 episodes each)"),
    ("equal labels, bottle: 20 demos + 80 HG eps", "(not run)",
     f"{one['hgdagger-labels']['success']:.0%} ({one['hgdagger-labels']['corrective_states']} take-over labels)"),
    ("the same, full DAgger at HG-DAgger's labels", "(not run)", f"{one['dagger']['success']:.0%} (bottle), "
                                                                 f"{eight['dagger']['success']:.0%} (8 tasks)"),
    EIGHT_TASK_ROW,
]
for what, theirs, ours in box:
    print(f"{what:<44}{theirs:>20}   {ours}")

# %% [markdown]
# What reproduces: the live metric, once the gate fires on failure. What does not: HG-DAgger's
# gain. At equal episodes on the bottle task the expert demonstrations win (60% against
# 26%), and an HG-DAgger episode here labels a quarter of the states a demonstration
# does; but at equal labels the take-overs do no better (20%; p = 0.48 against 26%), and
# full DAgger at HG-DAgger's labels does no better than HG-DAgger. One or two iterations of
# the oracle runs over the 21 tasks left success alone where it was, and the paper's 16
# iterations have not been run.

# %% [markdown]
# ## Exercises
#
# **Exercise 5.1 — a gating rule.** Write `my_gate(recent)`: `recent` is the list of the
# last few `gate.Situation`s the supervisor saw (the newest last). Return True when the
# supervisor should take over. The check replays recorded situations whose truth is known.

# %%
def my_gate(recent):
    # Your code here: compare recent[-1].policy_move with recent[-1].expert_move, the grips, .moved, .dropped ...
    raise NotImplementedError


exercises.check_gating_rule(my_gate)

# %% [markdown]
# **Exercise 5.2 — intervention rate and false alarms.** Write
# `my_stats(flags, failing)`: `flags` is a list of per-step boolean arrays (one per
# episode) saying when a rule intervened, `failing` the same shape saying when the policy
# really was failing. Return `(interventions per episode, false alarms)`, where an
# intervention is a run of consecutive True flags and a false alarm is an intervention
# that starts at a step where the policy was not failing.

# %%
def my_stats(flags, failing):
    # Your code here.
    raise NotImplementedError


exercises.check_intervention_stats(my_stats)
