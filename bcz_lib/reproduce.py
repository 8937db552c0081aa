"""``bcz reproduce``: regenerate what ``data/`` ships, stage by stage (chapters 4 and 7; README "Where results come from").

Each stage is one command line of the pipeline (collect, train, evaluate) with
the exact arguments that made the shipped file, so a shipped figure always has
a command beside it. Stages are resumable: a stage whose outputs exist is
skipped (``--force`` reruns it), and the commands themselves resume
(``bcz collect`` keeps finished episodes, ``bcz train --resume`` continues a
run). Intermediate data (demonstrations, training runs) goes to ``runs/``,
which is not shipped; what the chapters load goes to ``data/``.

    bcz reproduce --list              # the stages and what each writes
    bcz reproduce --list --json       # the graph: every stage's commands, inputs and outputs
    bcz reproduce --stage train-21-language
    bcz reproduce                     # every stage whose outputs are missing

This module declares the stages (:data:`STAGES`), chapter 5's and chapter 6's
from their own modules (:mod:`bcz_lib.reproduce_dagger`, :mod:`bcz_lib.reproduce_video`),
on the shared recipe of :mod:`bcz_lib.recipes`: each stage names its command
lines, the files they read that other stages make (``inputs``: a catalog, a
policy, task vectors) and the files it writes (``outputs``, and ``leaves`` in
``runs/`` that later stages read). The order, the refusal of a stage whose
inputs are missing and the archive of files no stage makes are
:mod:`bcz_lib.pipeline`'s; the command line that lists and runs them is
:mod:`bcz_lib.commands.reproduce`.
"""

from __future__ import annotations

from collections.abc import Callable

from bcz_lib import reproduce_dagger, reproduce_video
from bcz_lib.modes import RENDER_SIZE
from bcz_lib.pipeline import Stage, done  # noqa: F401  (re-exported: the command line reads them here)
from bcz_lib.recipes import (DART_PER_TASK_21, DEMOS_21, DEMOS_21_DART, DEMOS_21_MOST, DEMOS_100, DEMOS_PER_TASK_21,
                             ONE_TASK, RUNS, TRAIN_STEPS_21, TRAIN_STEPS_100, attempt8_checkpoint, catalog_file, dart_run,
                             label_flags, ship, shipped_checkpoint, train_argv)

DEMOS_21_MORE = f"{RUNS}/demos21x200"  # chapter 4's attempt 7: the data lever, with the steps to match
DEMOS_PER_TASK_21_MORE = 200
TRAIN_STEPS_21_MORE = 32000
ATTEMPT_7 = "ch4_attempts/7_200demos_32k"  # + _<conditioning>.json
DEMOS_PER_TASK_21_MOST = 400
TRAIN_STEPS_21_WARM = 24000
LR_21_WARM = 5e-4  # a warm restart at half the peak rate: the policy starts trained
ATTEMPT_8 = "ch4_21task_400demos"  # + _<conditioning>.json: chapter 4's headline table
DEMOS_PER_TASK_100 = 40
SINGLE_SCENE_SEED = 7  # the fixed scene of the single-task ablation (App. B)
SINGLE_STEPS = 3000
SINGLE_COLLECTIONS = (("fixed", 200), ("random", 1000))  # (scenes, episodes collected)
SINGLE_ARMS = (("fixed", 40), ("fixed", 200), ("random", 40), ("random", 200), ("random", 1000))  # (scenes, demos)


def _export(conditioning: str, chapter: int = 4, fixed_n: int | None = None,
            dest: str | None = None) -> Callable[[], None]:
    """Ship the run of :func:`train_argv` to ``dest`` (default: the shipped checkpoint of that conditioning)."""
    return ship(lambda: train_argv(conditioning, chapter, fixed_n), dest or shipped_checkpoint(conditioning, chapter))


def _eval_argv(conditioning: str, checkpoint: str | None = None, out: str | None = None,
               *extra: str) -> tuple[str, ...]:
    """Chapter 4's protocol: the 21 tasks, 10 episodes each, 1-5 distractors, seed 0."""
    return ("eval", "--checkpoint", checkpoint or f"data/checkpoints/policy_{conditioning}.safetensors",
            "--family", "21-task", "--episodes", "10", "--distractors", "1-5", "--seed", "0",
            "--conditioning", conditioning, "--n-envs", "4", "--no-progress", *extra,
            "--out", out or f"data/results/ch4_21task_{conditioning}.json")


def _demos_argv(per_task: int = DEMOS_PER_TASK_21, out: str = DEMOS_21) -> tuple[str, ...]:
    from bcz_lib.tasks import train_tasks

    return ("collect", "--tasks", *[t.sentence for t in train_tasks("21-task")], "--episodes-per-task", str(per_task),
            "--workers", "2", "--distractors", "1-5", "--image-size", str(RENDER_SIZE), "--seed", "0", "--out", out,
            "--no-progress")


def _attempt7_argv(conditioning: str) -> tuple[str, ...]:
    """Chapter 4's attempt 7: the shipped recipe on 200 demos per task (2.5x), for 32,000 steps (2.7x)."""
    return train_argv(conditioning, out=_attempt7_run(conditioning), demos=DEMOS_21_MORE, steps=TRAIN_STEPS_21_MORE)


def _attempt7_run(conditioning: str) -> str:
    return f"{RUNS}/ch4_{conditioning}_x200"


def _attempt8_argv(conditioning: str) -> tuple[str, ...]:
    """Chapter 4's attempt 8: attempt 7's policy trained on, on 400 demos per task, 24,000 more steps at half the rate."""
    return (*train_argv(conditioning, out=_attempt8_run(conditioning), demos=DEMOS_21_MOST, steps=TRAIN_STEPS_21_WARM),
            "--init-from", f"{_attempt7_run(conditioning)}/policy.safetensors", "--lr", str(LR_21_WARM))


def _attempt8_run(conditioning: str) -> str:
    return f"{RUNS}/ch4_{conditioning}_x400"


def _demos_100_argv() -> tuple[str, ...]:
    return ("collect", "--all-train", "--episodes-per-task", str(DEMOS_PER_TASK_100), "--workers", "2",
            "--distractors", "1-5", "--image-size", str(RENDER_SIZE), "--seed", "0", "--out", DEMOS_100, "--no-progress")


def _dart_train_argv(conditioning: str) -> tuple[str, ...]:
    """The shipped 21-task recipe (:func:`bcz_lib.recipes.train_argv`) on the DART demonstrations."""
    return train_argv(conditioning, out=dart_run(conditioning), demos=DEMOS_21_DART)


N1_CHECKPOINT = "data/checkpoints/policy_onehot_n1.safetensors"  # chapter 3's rollout pair
_ARM_N = {"n3": 3, "adaptive": None}  # chapter 3's family label arms kept in runs/ (N = 1 is shipped)


def _ablation_run(arm: str) -> str:
    """The run folder of one of chapter 3's family label arms: ``runs/ch4_onehot_<arm>``."""
    return f"{RUNS}/ch4_onehot_{arm}"


def _single_demos(scenes: str) -> str:
    return f"{RUNS}/single_bottle_{scenes}"


def _single_demos_argv(scenes: str, n: int) -> tuple[str, ...]:
    """Demos of the ablations' one task (chapter 4; §6.3, App. B): one fixed scene, or randomised ones."""
    fixed = ("--scene-seed", str(SINGLE_SCENE_SEED)) if scenes == "fixed" else ()
    return ("collect", "--tasks", ONE_TASK, "--episodes-per-task", str(n), "--distractors", "1", *fixed,
            "--image-size", str(RENDER_SIZE), "--seed", "11", "--out", _single_demos(scenes), "--no-progress")


def _single_run(scenes: str, n: int, fixed_n: int | None = None) -> str:
    return f"{RUNS}/single_{scenes}{n}" + (f"_n{fixed_n}" if fixed_n else "")


def _single_result(scenes: str, n: int, fixed_eval: bool) -> str:
    return f"ch4_single_{scenes}{n}" + ("_fixedscene" if fixed_eval else "")


def _single_train_argv(scenes: str, n: int, fixed_n: int | None = None) -> tuple[str, ...]:
    """One single-task arm: ``n`` demos; adaptive labels, or fixed ``N = fixed_n`` (chapter 3's ablation)."""
    labels = label_flags(fixed_n)
    # the largest arm takes every successful demo of its collection (998 of the 1000 collected)
    subset = ("--episodes-per-task", str(n)) if n < dict(SINGLE_COLLECTIONS)[scenes] else ()
    return ("train", "--catalog", f"{_single_demos(scenes)}/catalog.sqlite", "--tasks", ONE_TASK,
            *subset, "--conditioning", "onehot", *labels, "--steps", str(SINGLE_STEPS),
            "--lr-schedule", "cosine", "--warmup-steps", "300", "--val-every", "1000", "--checkpoint-every", "500",
            "--threads", "1", "--seed", "0", "--out", _single_run(scenes, n, fixed_n), "--no-progress")


def _single_eval_argv(checkpoint: str, name: str, fixed_scene: bool, conditioning: str = "onehot") -> tuple[str, ...]:
    fixed = ("--scene-seed", str(SINGLE_SCENE_SEED)) if fixed_scene else ()
    return ("eval", "--checkpoint", checkpoint, "--tasks", ONE_TASK, "--episodes", "20", "--distractors", "1",
            *fixed, "--seed", "0", "--conditioning", conditioning, "--n-envs", "4", "--no-progress", "--out",
            f"data/results/{name}.json")


STEP0 = ("--ensemble", "1")  # the paper's execution rule: the predicted step 0 alone (the rows measured before ensembling)
CONSTANT_BETA = ("--beta-decay", "1")  # the oracle drives half of every DAgger round (the rows measured before the decay)
CURVE_DEMOS = (10, 20, 40)
CURVE_METHODS = {  # how the data is made: (what it is, the bench learn flags that make it)
    "bc": ("behaviour cloning from plain demonstrations", ("--noise", "0", "--iterations", "0")),
    "dart": ("DART: the demonstrations' executed actions perturbed, every state labelled clean",
             ("--iterations", "0")),
    "dagger": ("DART demonstrations and 6 DAgger rounds (the book's recipe)", ()),
}
RECIPE_AB = {  # issue 20's learner A/Bs: one change each to the recipe's random arm on bench-learn-all's seed; the
    # arm without the change is bench-learn-all-random-beta-decay (the book's recipe, the same seed)
    "fovy40": ("the head camera's field of view narrowed from 50 to 40 degrees (1.6 times the pixels on the "
               "table)", ("--camera-fovy", "40")),
    "loss-balanced": ("loss weights 100 / 400 / 15 instead of App. D's 100 / 10 / 0.5, so that xyz, rotation and "
                      "gripper carry comparable shares of the loss (each result reports its fit's loss_shares)",
                      ("--loss-weights", "100,400,15")),
    "steps2x": ("twice the training steps (8,000 on the demonstrations, 3,000 per DAgger round): is the arm starved "
                "of epochs?", ("--pixel-steps", "8000", "--pixel-finetune-steps", "3000")),
}
RECIPE_AB_MINUTES = {"fovy40": 40, "loss-balanced": 40, "steps2x": 65}
CURVE_FROM_CHECK = ("dagger", 40)  # that point of the curve is bench-learn-check's arm: the same command
ABLATION_DEMOS = (200, 1000)  # the single-task ablation's larger arms with the book's recipe (40: bench-learn-check)
ABLATION_MINUTES = {200: 50, 1000: 90}  # random 1000: 89 min measured beside other jobs


def curve_result(arm: str, method: str, demos: int) -> str:
    """The result file (``data/results/<name>.json``, key ``arm``) of one point of chapter 4's curve of success
    against demonstrations: ``method`` one of :data:`CURVE_METHODS`, ``demos`` one of :data:`CURVE_DEMOS`."""
    if method not in CURVE_METHODS or demos not in CURVE_DEMOS:
        raise ValueError(f"no curve point {method!r} at {demos} demos; methods {', '.join(CURVE_METHODS)}, "
                         f"demos {', '.join(map(str, CURVE_DEMOS))}")
    if (method, demos) == CURVE_FROM_CHECK:
        return "ch4_bench_learn_check"
    return f"ch4_bench_learn_curve_{arm}_{method}_{demos}"


CURVE_MINUTES = {("state", "bc"): 4, ("state", "dart"): 4, ("state", "dagger"): 16,
                 ("random", "bc"): 12, ("random", "dart"): 12, ("random", "dagger"): 35}
GATE_AUDIT = "data/results/ch5_gate_audit.json"
BENCH_SCALE = "data/results/bench_scale.json"  # README, "Scaling up"
GATE_EPISODES = f"{RUNS}/gate_audit/episodes.npz"  # its shadow episodes: `bcz bench gate --replay` scores a new rule
GATE_AUDIT_CHECK = "data/results/ch5_gate_audit_check.json"  # the same audit on fresh episodes (seed 1)
GATE_EPISODES_CHECK = f"{RUNS}/gate_audit/episodes_check.npz"
ORACLE_CONTACT = "data/results/ch3_oracle_contact.json"


def _contact_tasks() -> list[str]:
    """The 21-task family's contact tasks (not pick-family) the oracle can label."""
    from bcz_lib.corrective import PICK_SKILLS
    from bcz_lib.oracle import resumable
    from bcz_lib.tasks import train_tasks

    return [t.sentence for t in train_tasks("21-task") if t.skill not in PICK_SKILLS and resumable(t)]


def _gate_tasks() -> list[str]:
    """The 8-task subset's tasks the oracle can label (all eight since drag, push and knock over resume)."""
    from bcz_lib.oracle import resumable
    from bcz_lib.tasks import train_tasks

    return [t.sentence for t in train_tasks("21-task") if t.eight_task and resumable(t)]


CHECK_SEED = 2094320647  # picked by a helper from the SHA-256 of a phrase of its own, after the recipe was fixed
SAVED_RUN = "runs/bench-learn-random-saved"
SAVED_STEP0 = "data/results/ch4_bench_learn_random_saved_step0.json"
SAVED_ENSEMBLED = "data/results/ch4_bench_learn_random_saved_ensembled.json"


def _bench_learn(name: str, description: str, seed: int, arm: str, *extra: str, minutes: int) -> Stage:
    """A stage of ``bcz bench learn`` (chapter 4): ``name`` writes ``data/results/ch4_<name with _>.json``."""
    out = f"data/results/ch4_{name.replace('-', '_')}.json"
    return Stage(name, description, (out,), lambda: [("bench", "learn", "--seed", str(seed), "--arms", arm, *extra,
                                                      "--threads", "1", "--out", out)], minutes=minutes)


STAGES: tuple[Stage, ...] = (
    Stage("demos-21", f"expert demonstrations of the 21-task family: {DEMOS_PER_TASK_21} per task, 1-5 distractors, "
                      f"{RENDER_SIZE} px",
          (f"{DEMOS_21}/catalog.sqlite",), lambda: [_demos_argv()], minutes=7),
    Stage("demos-21-dart", f"DART demonstrations of the 21-task family (issue 21's policy of record): "
                           f"{DART_PER_TASK_21} per task, the oracle's label plus per-episode noise executed and every "
                           f"state labelled by the oracle, 1-5 distractors, {RENDER_SIZE} px",
          (f"{DEMOS_21_DART}/catalog.sqlite",),
          lambda: [(*_demos_argv(DART_PER_TASK_21, DEMOS_21_DART), "--expert", "oracle")], minutes=35),
    Stage("labels-retrace", "chapter 3's retrace check: 42 of those demos replayed from their labels, per labelling",
          ("data/results/ch3_label_retrace.json",),
          lambda: [("bench", "labels", "--catalog", f"{DEMOS_21}/catalog.sqlite", "--episodes", "42",
                    "--out", "data/results/ch3_label_retrace.json")],
            inputs=(catalog_file(DEMOS_21),), minutes=2),
    Stage("oracle", "chapter 3's closed-loop label check: the oracle executed one App. C label per step, 40 "
                    "episodes on each of three pick tasks",
          ("data/results/ch3_oracle.json",),
          lambda: [("bench", "oracle", "--episodes", "40", "--tasks", "place the bottle in the ceramic bowl",
                    "place the pepper in the ceramic bowl", "pick up the ceramic cup",
                    "--out", "data/results/ch3_oracle.json")], minutes=3),
    Stage("oracle-contact", "the same check on the 21-task family's nine contact tasks (push, drag, knock over, "
                            "circle, stand upright, wipe: issue 21's oracle), 40 episodes each",
          (ORACLE_CONTACT,), lambda: [("bench", "oracle", "--episodes", "40", "--tasks", *_contact_tasks(),
                                       "--out", ORACLE_CONTACT)], minutes=10),
    _bench_learn("bench-learn-state", "App. B's single-task check, perception-free arm: 40 oracle-labelled DART "
                 "demos, 6 DAgger rounds, 50 fresh layouts (chapter 4)", 1, "state", *CONSTANT_BETA, minutes=10),
    _bench_learn("bench-learn-state-seed2", "bench-learn-state on another seed (other demos, DAgger rounds and "
                 "networks; the same 50 test layouts)", 2, "state", *CONSTANT_BETA, minutes=10),
    _bench_learn("bench-learn-fixed", f"App. B's single-task check, fixed scene: the FiLM ResNet on {RENDER_SIZE} px "
                 "head-camera images, every episode on one layout from a jittered arm start, otherwise as "
                 "bench-learn-state; the paper's execution, step 0 alone (chapter 4)", 1, "fixed", *STEP0, *CONSTANT_BETA,
                 minutes=35),
    _bench_learn("bench-learn-fixed-seed2", "bench-learn-fixed on another seed (another layout, other demos, DAgger "
                 "rounds and networks)", 2, "fixed", *STEP0, *CONSTANT_BETA, minutes=35),
    _bench_learn("bench-learn-random", "App. B's single-task check over random layouts: the FiLM ResNet on "
                 f"{RENDER_SIZE} px images, otherwise as bench-learn-state; step 0 alone (chapter 4)", 1, "random",
                 *STEP0, *CONSTANT_BETA, minutes=40),
    _bench_learn("bench-learn-random-demos-only", "App. B's single-task check over random layouts from the 40 DART "
                 "demonstrations alone (no DAgger): its step-0 error on its training states and on held-out "
                 "layouts (chapter 4, fit or generalisation?)", 1, "random", "--iterations", "0", *STEP0,
                 minutes=15),
    _bench_learn("bench-learn-random-dagger40", "App. B's single-task check over random layouts with 40 DAgger "
                 "episodes per round instead of 20 (twice the layouts seen; chapter 4)", 1, "random",
                 "--dagger-episodes", "40", *STEP0, *CONSTANT_BETA, minutes=40),
    _bench_learn("bench-learn-random-beta-decay", "bench-learn-random with beta halved every DAgger round (the "
                 "policy drives more and more of the rollouts alone; chapter 4)", 1, "random", "--beta-decay", "0.5",
                 *STEP0, minutes=40),
    _bench_learn("bench-learn-random-ensemble", "the book's default recipe over random layouts: bench-learn-random "
                 "with temporal ensembling of 10 predicted trajectories, in the DAgger rollouts and in evaluation "
                 "(chapter 4)", 1, "random", *CONSTANT_BETA, minutes=40),
    _bench_learn("bench-learn-fixed-ensemble", "the book's default recipe in the fixed scene: bench-learn-fixed with "
                 "temporal ensembling of 10 predicted trajectories (chapter 4)", 1, "fixed", *CONSTANT_BETA,
                 minutes=35),
    _bench_learn("bench-learn-all", "issue 20's check: every arm of the book's default recipe side by side "
                 "(--workers 3, one core each of two) on a seed chosen by someone else", 271828,
                 ",".join(("fixed", "random", "state")), "--workers", "3", *CONSTANT_BETA, minutes=45),
    _bench_learn("bench-learn-all-fixed-step0", "bench-learn-all's fixed arm with the paper's execution, step 0 "
                 "alone: does the temporal ensemble cost the fixed scene?", 271828, "fixed", *STEP0, *CONSTANT_BETA,
                 minutes=35),
    _bench_learn("bench-learn-all-fixed-beta-decay", "bench-learn-all's fixed arm with beta halved every DAgger "
                 "round: the policy drives more and more of the rollouts alone, so its own failures are labelled",
                 271828, "fixed", "--beta-decay", "0.5", minutes=35),
    _bench_learn("bench-learn-all-random-beta-decay", "bench-learn-all's random arm with beta halved every DAgger "
                 "round (does what helps the fixed scene carry to random layouts?)", 271828, "random",
                 "--beta-decay", "0.5", minutes=40),
    _bench_learn("bench-learn-check", "issue 20's check of the book's default recipe (beta halved every DAgger "
                 "round since bench-learn-all): every arm side by side (--workers 3) on a seed chosen by someone else, "
                 "after the recipe was fixed", CHECK_SEED, ",".join(("fixed", "random", "state")), "--workers", "3",
                 minutes=45),
    *(_bench_learn(f"bench-learn-curve-{arm}-{method}-{n}", f"chapter 4's figure of success against demonstrations: "
                   f"the {arm} arm, {n} demos, {CURVE_METHODS[method][0]}", CHECK_SEED, arm, "--demos", str(n),
                   *CURVE_METHODS[method][1], minutes=CURVE_MINUTES[arm, method])
      for arm in ("state", "random") for method in CURVE_METHODS for n in CURVE_DEMOS
      if (method, n) != CURVE_FROM_CHECK),
    *(_bench_learn(f"bench-learn-ab-random-{change}", f"issue 20's learner A/B: bench-learn-all-random-beta-decay "
                   f"with {what}", 271828, "random", *flags, minutes=RECIPE_AB_MINUTES[change])
      for change, (what, flags) in RECIPE_AB.items()),
    Stage("bench-scale", "the README's scaling-up figures: one scripted episode's cost on one core and the paper's "
                         "policy's (width 64) training samples/s here, with the paper's 25,877 episodes and 1,000 "
                         "steps of its batch of 4,096 at those costs (run it on otherwise idle cores)", (BENCH_SCALE,),
          lambda: [("bench", "scale", "--width", "64", "--out", BENCH_SCALE)], minutes=3),
    Stage("bench-gate", "issue 21's gate audit: every gating rule replayed over the same shadow episodes (the noisy "
          "oracle, the operators, and chapter 4's best one-hot policy driving) on the 8-task subset's tasks the oracle "
          "labels: "
          "false alarms and misses (chapter 5)", (GATE_AUDIT,),
          lambda: [("bench", "gate", "--tasks", *_gate_tasks(), "--episodes", "10", "--checkpoint",
                    attempt8_checkpoint("onehot"), "--save-episodes", GATE_EPISODES, "--out", GATE_AUDIT)],
          inputs=(attempt8_checkpoint("onehot"),), minutes=18),
    Stage("bench-gate-check", "the gate audit again on fresh episodes (another seed: other layouts, noise and "
          "operators' draws): the rule chosen on bench-gate's episodes (oracle-progress) measured where it was not "
          "chosen (chapter 5)", (GATE_AUDIT_CHECK,),
          lambda: [("bench", "gate", "--tasks", *_gate_tasks(), "--episodes", "10", "--seed", "1", "--checkpoint",
                    attempt8_checkpoint("onehot"), "--save-episodes", GATE_EPISODES_CHECK, "--out", GATE_AUDIT_CHECK)],
          inputs=(attempt8_checkpoint("onehot"),), minutes=18),
    *(_bench_learn(f"bench-learn-ablation-{arm}-{n}", f"chapter 4's single-task ablation with the book's recipe: "
                   f"the {arm} arm from {n} demonstrations, the same training steps and DAgger rounds as with 40 "
                   "(bench-learn-check)", CHECK_SEED, arm, "--demos", str(n), minutes=ABLATION_MINUTES[n])
      for arm in ("fixed", "random") for n in ABLATION_DEMOS),
    *(_bench_learn(f"bench-learn-check-{arm}-all-robots", f"bench-learn-check's {arm} arm with its episodes on all "
                   "12 robot variants in turn (App. B's simulation had one robot; chapter 4's 12-variant arm)",
                   CHECK_SEED, f"{arm}-all-robots", minutes=40)
      for arm in ("fixed", "random")),
    Stage("bench-learn-random-saved", "one checkpoint, two execution rules: bench-learn-random trained again and "
          "saved, then that policy evaluated on the same 50 layouts with temporal ensembling (chapter 4)",
          (SAVED_STEP0, SAVED_ENSEMBLED),
          lambda: [("bench", "learn", "--seed", "1", "--arms", "random", *STEP0, *CONSTANT_BETA, "--save", SAVED_RUN,
                    "--threads", "1", "--out", SAVED_STEP0),
                   ("bench", "learn", "--seed", "1", "--arms", "random", "--evaluate", SAVED_RUN, "--threads", "1",
                    "--out", SAVED_ENSEMBLED)], minutes=40),
    *(Stage(f"train-21-{c}", f"the {c}-conditioned policy on the 21-task family ({TRAIN_STEPS_21} steps)",
            (f"data/checkpoints/policy_{c}.safetensors",), lambda c=c: [train_argv(c)], after=_export(c),
            inputs=(catalog_file(DEMOS_21),), minutes=30)
      for c in ("language", "onehot")),
    *(Stage(f"eval-21-{c}", f"closed-loop success of the shipped {c} policy on the 21 tasks, 10 episodes each",
            (f"data/results/ch4_21task_{c}.json",), lambda c=c: [_eval_argv(c)],
            inputs=(shipped_checkpoint(c),), minutes=5)
      for c in ("language", "onehot")),
    Stage("demos-21x200", f"chapter 4's attempt 7: {DEMOS_PER_TASK_21_MORE} expert demonstrations per task of the "
                          "21-task family, otherwise as demos-21",
          (f"{DEMOS_21_MORE}/catalog.sqlite",), lambda: [_demos_argv(DEMOS_PER_TASK_21_MORE, DEMOS_21_MORE)],
          minutes=16),
    *(Stage(f"train-21-{c}-x200", f"attempt 7: the {c} recipe on those demos, {TRAIN_STEPS_21_MORE} steps",
            (f"{_attempt7_run(c)}/policy.safetensors",), lambda c=c: [_attempt7_argv(c)],
            inputs=(catalog_file(DEMOS_21_MORE),),
            minutes=106)  # measured: 105 and 107 min with the two arms side by side on the 2 cores
      for c in ("language", "onehot")),
    *(Stage(f"eval-21-{c}-x200", "that policy on the 21 tasks, chapter 4's protocol",
            (f"data/results/{ATTEMPT_7}_{c}.json",),
            lambda c=c: [_eval_argv(c, f"{_attempt7_run(c)}/policy.safetensors",
                                    f"data/results/{ATTEMPT_7}_{c}.json")],
                                    inputs=(f"{_attempt7_run(c)}/policy.safetensors",), minutes=5)
      for c in ("language", "onehot")),
    Stage("demos-21x400", f"chapter 4's attempt 8: {DEMOS_PER_TASK_21_MOST} expert demonstrations per task of the "
                          "21-task family, otherwise as demos-21",
          (f"{DEMOS_21_MOST}/catalog.sqlite",), lambda: [_demos_argv(DEMOS_PER_TASK_21_MOST, DEMOS_21_MOST)],
          minutes=28),  # measured: 28 min, 4.87 episodes/s
    *(Stage(f"train-21-{c}-x400", f"attempt 8: attempt 7's {c} policy trained on those demos, "
                                  f"{TRAIN_STEPS_21_WARM} more steps (needs train-21-{c}-x200); shipped",
            (attempt8_checkpoint(c),), lambda c=c: [_attempt8_argv(c)],
            after=ship(lambda c=c: _attempt8_argv(c), attempt8_checkpoint(c)),
            inputs=(catalog_file(DEMOS_21_MOST), f"{_attempt7_run(c)}/policy.safetensors"),
            minutes=93)  # measured: 93 min each with the two arms side by side on the 2 cores
      for c in ("language", "onehot")),
    *(Stage(f"eval-21-{c}-x400", "that shipped policy on the 21 tasks, chapter 4's protocol",
            (f"data/results/{ATTEMPT_8}_{c}.json",),
            lambda c=c: [_eval_argv(c, attempt8_checkpoint(c), f"data/results/{ATTEMPT_8}_{c}.json")],
            inputs=(attempt8_checkpoint(c),), minutes=5)
      for c in ("language", "onehot")),
    *(Stage(f"eval-21-{c}-x400-ensemble", "that shipped policy on the 21 tasks, chapter 4's protocol, executed "
            "through a temporal ensemble of its last 10 predicted trajectories (the single-task recipe's rule)",
            (f"data/results/{ATTEMPT_8}_{c}_ensemble.json",),
            lambda c=c: [_eval_argv(c, attempt8_checkpoint(c), f"data/results/{ATTEMPT_8}_{c}_ensemble.json",
                                    "--ensemble", "10")],
            inputs=(attempt8_checkpoint(c),), minutes=5)
      for c in ("language", "onehot")),
    *(Stage(f"train-21-{c}-dart", f"issue 21's first step to a policy of record: the {c} recipe ({TRAIN_STEPS_21} "
                                  "steps) on demos-21-dart's DART demonstrations, trained on the oracle's labels",
            (f"{dart_run(c)}/policy.safetensors",), lambda c=c: [_dart_train_argv(c)],
            inputs=(catalog_file(DEMOS_21_DART),), minutes=30)
      for c in ("language", "onehot")),
    *(Stage(f"eval-21-{c}-dart", "that policy on the 21 tasks, chapter 4's protocol, through the temporal ensemble",
            (f"data/results/ch4_21task_{c}_dart.json",),
            lambda c=c: [_eval_argv(c, f"{dart_run(c)}/policy.safetensors", f"data/results/ch4_21task_{c}_dart.json",
                                    "--ensemble", "10")],
            inputs=(f"{dart_run(c)}/policy.safetensors",), minutes=8)
      for c in ("language", "onehot")),
    *(Stage(f"eval-21-{c}-{start}-{k}", f"the policy HG-DAgger iteration {k} trained (dagger-21-{c}-{start}-{k}) on "
                                         "the 21 tasks, chapter 4's protocol, through the temporal ensemble",
            (reproduce_dagger.oracle21_eval_result(c, k, start),),
            lambda c=c, k=k, start=start: [_eval_argv(c, reproduce_dagger.oracle21_checkpoint(c, k, start),
                                                      reproduce_dagger.oracle21_eval_result(c, k, start),
                                                      "--ensemble", "10")],
            inputs=(reproduce_dagger.oracle21_checkpoint(c, k, start),), minutes=8)
      for start in reproduce_dagger.ORACLE_STARTS for c in ("onehot", "language")
      for k in range(1, reproduce_dagger.ORACLE_ITERATIONS_21 + 1)),
    *(Stage(f"eval-21-{c}-extend", f"the policy extend-21-{c} trained, on the 21 tasks, chapter 4's protocol, "
                                    "through the temporal ensemble", (reproduce_dagger.extend21_eval_result(c),),
            lambda c=c: [_eval_argv(c, reproduce_dagger.extend21_checkpoint(c), reproduce_dagger.extend21_eval_result(c),
                                    "--ensemble", "10")],
            inputs=(reproduce_dagger.extend21_checkpoint(c),), minutes=8)
      for c in reproduce_dagger.RECORD_21),
    *reproduce_dagger.STAGES,
    Stage("demos-100", f"expert demonstrations of all 100 training tasks (chapter 7): {DEMOS_PER_TASK_100} per task, "
                       f"1-5 distractors, {RENDER_SIZE} px", (f"{DEMOS_100}/catalog.sqlite",), lambda: [_demos_100_argv()],
          minutes=15),  # estimated from demos-21's 4.5 episodes/s
    *(Stage(f"train-100-{c}", f"the {c}-conditioned policy on all 100 training tasks ({TRAIN_STEPS_100} steps)",
            (shipped_checkpoint(c, 7),), lambda c=c: [train_argv(c, 7)], after=_export(c, 7),
            inputs=(catalog_file(DEMOS_100),), minutes=55)
      for c in ("language", "onehot")),
    *(Stage(f"eval-100-heldout-{d}", f"chapter 7: the 100-task language policy on the 28 held-out tasks, {d} "
                                     "distractor(s), 10 episodes each",
            (f"data/results/ch7_heldout_{d}.json",), lambda d=d: [_eval_100_argv("language", "heldout", d)],
            inputs=(shipped_checkpoint("language", 7),),
            minutes=8)
      for d in ("1", "4-5")),
    *(Stage(f"eval-100-paraphrase-{w}", f"chapter 7: held-out tasks, 1 distractor, commands reworded ({w})",
            (f"data/results/ch7_paraphrase_{w}.json",), lambda w=w: [_eval_100_argv("language", "heldout", "1", w)],
            inputs=(shipped_checkpoint("language", 7),),
            minutes=8)
      for w in ("close", "far")),
    Stage("eval-21-heldout-1", "chapter 7's attempt 2: chapter 4's 21-task language policy on the 28 held-out tasks, "
                               "1 distractor, 10 episodes each",
          ("data/results/ch7_attempt2_21task_heldout_1.json",),
          lambda: [("eval", "--checkpoint", shipped_checkpoint("language"), "--heldout", "--episodes", "10",
                    "--distractors", "1", "--seed", "0", "--conditioning", "language", "--n-envs", "4",
                    "--no-progress", "--out", "data/results/ch7_attempt2_21task_heldout_1.json")],
            inputs=(shipped_checkpoint("language"),), minutes=8),
    *(Stage(f"eval-100-train-{c}", f"chapter 7: the 100-task {c} policy on the 21 family-1 training tasks",
            (f"data/results/ch7_train21_{c}.json",), lambda c=c: [_eval_100_argv(c, "21-task", "1-5")],
            inputs=(shipped_checkpoint(c, 7),), minutes=6)
      for c in ("language", "onehot")),
    Stage("eval-100-train-language-ensemble", "eval-100-train-language executed through a temporal ensemble of 10 "
          "(chapter 4's attempt 9 rule)", ("data/results/ch7_train21_language_ensemble.json",),
          lambda: [_eval_100_argv("language", "21-task", "1-5", ensemble=10)],
          inputs=(shipped_checkpoint("language", 7),), minutes=8),
    Stage("eval-100-heldout-1-ensemble", "eval-100-heldout-1 executed through a temporal ensemble of 10",
          ("data/results/ch7_heldout_1_ensemble.json",),
          lambda: [_eval_100_argv("language", "heldout", "1", ensemble=10)],
          inputs=(shipped_checkpoint("language", 7),), minutes=10),
    *(Stage(f"demos-single-{scenes}", f"the ablations' single task, {n} demos, 1 distractor, "
                                      f"{'one fixed scene' if scenes == 'fixed' else 'randomised scenes'}",
            (f"{_single_demos(scenes)}/catalog.sqlite",), lambda scenes=scenes, n=n: [_single_demos_argv(scenes, n)],
            minutes=2 if scenes == "fixed" else 6)
      for scenes, n in SINGLE_COLLECTIONS),
    *(Stage(f"train-single-{scenes}-{n}", f"single-task policy on the first {n} {scenes}-scene demos "
                                          f"({SINGLE_STEPS} steps, one-hot)",
            (f"{_single_run(scenes, n)}/policy.safetensors",), lambda scenes=scenes, n=n: [_single_train_argv(scenes, n)],
            inputs=(catalog_file(_single_demos(scenes)),),
            minutes=10)
      for scenes, n in SINGLE_ARMS),
    *(Stage(f"eval-single-{scenes}-{n}{'-fixed' if fixed else ''}",
            f"that policy on the single task, 20 episodes, 1 distractor, {'the fixed' if fixed else 'random'} scene(s)",
            (f"data/results/{_single_result(scenes, n, fixed)}.json",),
            lambda scenes=scenes, n=n, fixed=fixed: [_single_eval_argv(f"{_single_run(scenes, n)}/policy.safetensors",
                                                                       _single_result(scenes, n, fixed), fixed)],
            inputs=(f"{_single_run(scenes, n)}/policy.safetensors",),
            minutes=1)
      for scenes, n in SINGLE_ARMS for fixed in ((False, True) if scenes == "fixed" else (False,))),
    *(Stage(f"train-single-random-200-n{k}", f"chapter 3's label ablation: the random-200 arm with fixed N = {k} "
                                             "labels, the same recipe",
            (f"{_single_run('random', 200, k)}/policy.safetensors",),
            lambda k=k: [_single_train_argv("random", 200, k)],
            inputs=(catalog_file(_single_demos("random")),), minutes=10)
      for k in (1, 3)),
    *(Stage(f"eval-single-random-200-n{k}", f"that policy on the single task, 20 episodes, 1 distractor",
            (f"data/results/ch3_labels_single_n{k}.json",),
            lambda k=k: [_single_eval_argv(f"{_single_run('random', 200, k)}/policy.safetensors",
                                           f"ch3_labels_single_n{k}", False)],
                                           inputs=(f"{_single_run('random', 200, k)}/policy.safetensors",), minutes=1)
      for k in (1, 3)),
    Stage("train-21-onehot-n1", f"chapter 3's label ablation on the family: the one-hot 21-task recipe "
                                f"({TRAIN_STEPS_21} steps) with N = 1 labels",
          (N1_CHECKPOINT,), lambda: [train_argv("onehot", 4, 1)], after=_export("onehot", 4, 1, N1_CHECKPOINT),
          inputs=(catalog_file(DEMOS_21),), minutes=35),
    Stage("eval-21-onehot-n1", "that policy on the 21 tasks, 10 episodes each (chapter 4's protocol)",
          ("data/results/ch3_labels_21task_onehot_n1.json",),
          lambda: [_eval_argv("onehot", N1_CHECKPOINT, "data/results/ch3_labels_21task_onehot_n1.json")],
          inputs=(N1_CHECKPOINT,), minutes=5),
    Stage("eval-single-multi-onehot-n1", "that policy on the single task, 20 episodes, 1 distractor, random scenes "
                                         "(the paper's 'no adaptive state-diff' row)",
          ("data/results/ch3_labels_single_multitask_onehot_n1.json",),
          lambda: [_single_eval_argv(N1_CHECKPOINT, "ch3_labels_single_multitask_onehot_n1", False)],
          inputs=(N1_CHECKPOINT,), minutes=1),
    *(Stage(f"train-21-onehot-{arm}", f"chapter 3's label ablation on the family, {what}: the one-hot 21-task "
                                      f"recipe ({TRAIN_STEPS_21} steps)",
            (f"{_ablation_run(arm)}/policy.safetensors",),
            lambda arm=arm: [train_argv("onehot", 4, _ARM_N[arm], _ablation_run(arm))],
            inputs=(catalog_file(DEMOS_21),), minutes=35)
      for arm, what in (("n3", "the larger fixed N = 3"),
                        ("adaptive", "the adaptive arm retrained on the current labels (N varies alone)"))),
    *(Stage(f"eval-{where}-onehot-{arm}", f"that policy on {what}",
            (f"data/results/{name}_{arm}.json",), lambda where=where, name=name, arm=arm: [
                _eval_argv("onehot", f"{_ablation_run(arm)}/policy.safetensors", f"data/results/{name}_{arm}.json")
                if where == "21" else
                _single_eval_argv(f"{_ablation_run(arm)}/policy.safetensors", f"{name}_{arm}", False)],
                inputs=(f"{_ablation_run(arm)}/policy.safetensors",), minutes=5)
      for arm in ("n3", "adaptive")
      for where, what, name in (("21", "the 21 tasks, 10 episodes each", "ch3_labels_21task_onehot"),
                                ("single-multi", "the single task, 20 episodes, 1 distractor",
                                 "ch3_labels_single_multitask_onehot"))),
    *(Stage(f"eval-single-multi{tag}-{c}", f"the shipped {tasks} {c} policy on the single task, 20 episodes, "
                                           "1 distractor, random scenes",
            (f"data/results/ch4_single_multitask{tag}_{c}.json",),
            lambda c=c, tag=tag: [_single_eval_argv(shipped_checkpoint(c, 7 if tag else 4),
                                                    f"ch4_single_multitask{tag}_{c}", False, c)],
                                                    inputs=(shipped_checkpoint(c, 7 if tag else 4),), minutes=1)
      for tag, tasks in (("", "21-task"), ("100", "100-task")) for c in ("language", "onehot")),
    *(Stage(f"eval-single-multi-{c}-x400", f"chapter 4's attempt-8 {c} policy (400 demos per task) on the single "
                                          "task, 20 episodes, 1 distractor, random scenes",
            (f"data/results/ch4_single_multitask_400demos_{c}.json",),
            lambda c=c: [_single_eval_argv(attempt8_checkpoint(c), f"ch4_single_multitask_400demos_{c}", False, c)],
            inputs=(attempt8_checkpoint(c),),
            minutes=1)
      for c in ("language", "onehot")),
    *reproduce_video.STAGES,
)


def _eval_100_argv(conditioning: str, which: str, distractors: str, paraphrase: str | None = None,
                   ensemble: int = 1) -> tuple[str, ...]:
    """Chapter 7's evaluations of the 100-task policies (``which``: ``heldout`` or a family)."""
    select = ("--heldout",) if which == "heldout" else ("--family", which)
    name = (f"ch7_paraphrase_{paraphrase}" if paraphrase else
            f"ch7_heldout_{distractors}" if which == "heldout" else f"ch7_train21_{conditioning}")
    rule = ("--ensemble", str(ensemble)) if ensemble > 1 else ()
    return ("eval", "--checkpoint", shipped_checkpoint(conditioning, 7), *select, "--episodes", "10",
            "--distractors", distractors, "--seed", "0", "--conditioning", conditioning, "--n-envs", "4",
            *(("--paraphrase", paraphrase) if paraphrase else ()), *rule, "--no-progress", "--out",
            f"data/results/{name}{'_ensemble' if ensemble > 1 else ''}.json")
