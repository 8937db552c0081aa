"""``bcz reproduce``: regenerate what ``data/`` ships, stage by stage (chapters 4 and 7; DESIGN §5).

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

This module declares the stages (:data:`STAGES`): each names its command
lines, the files they read that other stages make (``inputs``: a catalog, a
policy, task vectors) and the files it writes (``outputs``, and ``leaves`` in
``runs/`` that later stages read). The order, the refusal of a stage whose
inputs are missing and the archive of files no stage makes are
:mod:`bcz_lib.pipeline`'s; the command line that lists and runs them is
:mod:`bcz_lib.commands.reproduce`.
"""

from __future__ import annotations

import json
import shlex
from collections.abc import Callable
from pathlib import Path

from bcz_lib.pipeline import Stage, done  # noqa: F401  (re-exported: the command line reads them here)
from bcz_lib.runs import data_dir, repo_relative, repo_root

RUNS = "runs"
DEMOS_21 = f"{RUNS}/demos21x80"
DEMOS_PER_TASK_21 = 80
TRAIN_STEPS_21 = 12000
WARMUP_STEPS_21 = 500
DEMOS_21_MORE = f"{RUNS}/demos21x200"  # chapter 4's attempt 7: the data lever, with the steps to match
DEMOS_PER_TASK_21_MORE = 200
TRAIN_STEPS_21_MORE = 32000
ATTEMPT_7 = "ch4_attempts/7_200demos_32k"  # + _<conditioning>.json
DEMOS_21_MOST = f"{RUNS}/demos21x400"  # attempt 8: twice attempt 7's demos, continuing attempt 7's policy
DEMOS_PER_TASK_21_MOST = 400
TRAIN_STEPS_21_WARM = 24000
LR_21_WARM = 5e-4  # a warm restart at half the peak rate: the policy starts trained
ATTEMPT_8 = "ch4_21task_400demos"  # + _<conditioning>.json: chapter 4's headline table
DEMOS_100 = f"{RUNS}/demos100"
DEMOS_PER_TASK_100 = 40
TRAIN_STEPS_100 = 20000
DAGGER_ITERATIONS = 4
DAGGER_EXPERT_EPISODES = 40
DAGGER_FINAL_STEPS = 6000
DAGGER_RUN = f"{RUNS}/ch5_dagger8"
SINGLE_SCENE_SEED = 7  # the fixed scene of the single-task ablation (App. B)
SINGLE_STEPS = 3000
SINGLE_COLLECTIONS = (("fixed", 200), ("random", 1000))  # (scenes, episodes collected)
SINGLE_ARMS = (("fixed", 40), ("fixed", 200), ("random", 40), ("random", 200), ("random", 1000))  # (scenes, demos)


def _label_flags(fixed_n: int | None) -> tuple[str, ...]:
    """``bcz train``'s label flags: adaptive (none), or fixed ``N = fixed_n`` (chapter 3's ablation)."""
    return ("--labels", "fixed", "--n", str(fixed_n)) if fixed_n else ()


def _train_argv(conditioning: str, chapter: int = 4, fixed_n: int | None = None,
                out: str | None = None, *, demos: str = DEMOS_21, steps: int = TRAIN_STEPS_21) -> tuple[str, ...]:
    """Chapter 4: the 21-task family; chapter 7: all 100 training tasks of ``runs/demos100``.

    ``fixed_n``: chapter 3's label ablation, the same 21-task recipe with fixed-N labels; ``out``: another run
    folder than :func:`_run_dir`'s (the ablation's adaptive arm, retrained beside the shipped policy);
    ``demos``, ``steps``: chapter 4's attempt 7, the same recipe on more demonstrations for longer.
    """
    which = (("--catalog", f"{DEMOS_100}/catalog.sqlite") if chapter == 7 else
             ("--catalog", f"{demos}/catalog.sqlite", "--family", "21-task"))
    steps = TRAIN_STEPS_100 if chapter == 7 else steps
    labels = _label_flags(fixed_n)
    return ("train", *which, "--conditioning", conditioning, *labels, "--balanced", "--steps", str(steps),
            "--lr-schedule", "cosine", "--warmup-steps", str(WARMUP_STEPS_21), "--val-every", "1000",
            "--checkpoint-every", "500", "--threads", "1", "--seed", "0",
            "--out", out or _run_dir(conditioning, chapter, fixed_n), "--no-progress")


def _run_dir(conditioning: str, chapter: int, fixed_n: int | None = None) -> str:
    return f"{RUNS}/ch{chapter}_{conditioning}" + (f"_n{fixed_n}" if fixed_n else "")


def shipped_checkpoint(conditioning: str, chapter: int = 4) -> str:
    """The repo path of a shipped policy: ``data/checkpoints/policy[100]_<conditioning>.safetensors``."""
    return f"data/checkpoints/policy{'' if chapter == 4 else '100'}_{conditioning}.safetensors"


def export_checkpoint(run_dir: str | Path, dest: str | Path, command: str) -> Path:
    """Copy a finished run's policy into ``data/`` as fp16, recording the command and run facts."""
    from bcz_lib.policy import load_policy, save_policy

    run_dir = Path(run_dir)
    loaded = load_policy(run_dir / "policy.safetensors")
    run = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").exists() else {}
    extra = {**loaded.extra, "command": command, "commit": run.get("commit", loaded.extra.get("commit")),
             "wall_s": run.get("wall_s"), "dataset": run.get("dataset", loaded.extra.get("dataset"))}
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    return save_policy(dest, loaded.policy, loaded.config, extra, half=True)


def _ship(train_argv: Callable[[], tuple[str, ...]], dest: str) -> Callable[[], None]:
    """A stage's ``after``: export the run that ``train_argv()`` writes (its ``--out``) to ``dest`` in ``data/``."""
    def run() -> None:
        argv = train_argv()
        export_checkpoint(repo_root() / argv[argv.index("--out") + 1], data_dir() / Path(dest).relative_to("data"),
                          "bcz " + shlex.join(argv))

    return run


def _export(conditioning: str, chapter: int = 4, fixed_n: int | None = None,
            dest: str | None = None) -> Callable[[], None]:
    """Ship the run of :func:`_train_argv` to ``dest`` (default: the shipped checkpoint of that conditioning)."""
    return _ship(lambda: _train_argv(conditioning, chapter, fixed_n), dest or shipped_checkpoint(conditioning, chapter))


def _eval_argv(conditioning: str, checkpoint: str | None = None, out: str | None = None) -> tuple[str, ...]:
    """Chapter 4's protocol: the 21 tasks, 10 episodes each, 1-5 distractors, seed 0."""
    return ("eval", "--checkpoint", checkpoint or f"data/checkpoints/policy_{conditioning}.safetensors",
            "--family", "21-task", "--episodes", "10", "--distractors", "1-5", "--seed", "0",
            "--conditioning", conditioning, "--n-envs", "4", "--no-progress",
            "--out", out or f"data/results/ch4_21task_{conditioning}.json")


def _demos_argv(per_task: int = DEMOS_PER_TASK_21, out: str = DEMOS_21) -> tuple[str, ...]:
    from bcz_lib.tasks import train_tasks

    return ("collect", "--tasks", *[t.sentence for t in train_tasks("21-task")], "--episodes-per-task", str(per_task),
            "--workers", "2", "--distractors", "1-5", "--image-size", "72", "--seed", "0", "--out", out,
            "--no-progress")


def _attempt7_argv(conditioning: str) -> tuple[str, ...]:
    """Chapter 4's attempt 7: the shipped recipe on 200 demos per task (2.5x), for 32,000 steps (2.7x)."""
    return _train_argv(conditioning, out=_attempt7_run(conditioning), demos=DEMOS_21_MORE, steps=TRAIN_STEPS_21_MORE)


def _attempt7_run(conditioning: str) -> str:
    return f"{RUNS}/ch4_{conditioning}_x200"


def _attempt8_argv(conditioning: str) -> tuple[str, ...]:
    """Chapter 4's attempt 8: attempt 7's policy trained on, on 400 demos per task, 24,000 more steps at half the rate."""
    return (*_train_argv(conditioning, out=_attempt8_run(conditioning), demos=DEMOS_21_MOST, steps=TRAIN_STEPS_21_WARM),
            "--init-from", f"{_attempt7_run(conditioning)}/policy.safetensors", "--lr", str(LR_21_WARM))


def _attempt8_run(conditioning: str) -> str:
    return f"{RUNS}/ch4_{conditioning}_x400"


def attempt8_checkpoint(conditioning: str) -> str:
    """Chapter 4's best policy, attempt 8, as shipped: ``data/checkpoints/policy_<conditioning>_400demos.safetensors``.

    Chapter 4's first shipped policies (attempt 3, :func:`shipped_checkpoint`) stay beside it: chapters 3, 5
    and 7 start from them or compare with them.
    """
    return f"data/checkpoints/policy_{conditioning}_400demos.safetensors"


def _demos_100_argv() -> tuple[str, ...]:
    return ("collect", "--all-train", "--episodes-per-task", str(DEMOS_PER_TASK_100), "--workers", "2",
            "--distractors", "1-5", "--image-size", "72", "--seed", "0", "--out", DEMOS_100, "--no-progress")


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
            "--image-size", "72", "--seed", "11", "--out", _single_demos(scenes), "--no-progress")


def _single_run(scenes: str, n: int, fixed_n: int | None = None) -> str:
    return f"{RUNS}/single_{scenes}{n}" + (f"_n{fixed_n}" if fixed_n else "")


def _single_result(scenes: str, n: int, fixed_eval: bool) -> str:
    return f"ch4_single_{scenes}{n}" + ("_fixedscene" if fixed_eval else "")


def _single_train_argv(scenes: str, n: int, fixed_n: int | None = None) -> tuple[str, ...]:
    """One single-task arm: ``n`` demos; adaptive labels, or fixed ``N = fixed_n`` (chapter 3's ablation)."""
    labels = _label_flags(fixed_n)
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


# --------------------------------------------------------------------------- chapter 6: human videos, the encoder
HUMAN = f"{RUNS}/human"
HUMAN_VIDEOS_PER_TASK = 20  # 10 recordings x 2 webcams; the last 2 recordings of a training task are split val
VIDEO_STEPS = 5000
VIDEO_BATCH_TASKS = 16
VIDEO_LR = 1e-3  # attempt 1 (8 tasks, 3e-4, 4,000 steps) stayed at chance: data/results/ch6_attempts/
VIDEO_ENCODER = "data/encoders/video_encoder.safetensors"
VIDEO_ARMS = (("bcz", "task"), ("language", "task"), ("language", "50-50"), ("language", "uniform"),
              ("tecnet", "task"))  # (loss, batch mode): the paper's encoder, table:video-batch, App. F's TecNet


def _vectors(which: str) -> str:
    """Shipped task vectors: ``train`` / ``heldout`` (the policy's, from the paper's encoder), ``val`` and
    ``tecnet_val`` (App. F's similarity matrices: held-out videos of training tasks, the paper's and the
    contrastive encoder)."""
    return f"data/encoders/task_vectors_{which}.npz"


def _encoder_name(loss: str, mode: str) -> str:
    return loss if mode == "task" and loss != "language" else f"{loss}_{mode}"


def _human_argv() -> tuple[str, ...]:
    return ("human-videos", "--all", "--videos-per-task", str(HUMAN_VIDEOS_PER_TASK), "--val-rollouts", "2",
            "--workers", "1", "--seed", "0", "--out", HUMAN, "--no-progress")


def _encoder_argv(loss: str, mode: str) -> tuple[str, ...]:
    """One video-encoder run on the 100 training tasks' human videos and robot demos (App. E)."""
    return ("train-video", "encoder", "--robot-catalog", f"{DEMOS_100}/catalog.sqlite", "--human-catalog",
            f"{HUMAN}/catalog.sqlite", "--loss", loss, "--batch-mode", mode, "--steps", str(VIDEO_STEPS),
            "--batch-tasks", str(VIDEO_BATCH_TASKS), "--lr", str(VIDEO_LR),
            "--seed", "0", "--threads", "1", "--out", f"{RUNS}/ch6_encoder_{_encoder_name(loss, mode)}",
            "--no-progress")


def _ship_encoder_run(loss: str, mode: str) -> Callable[[], None]:
    """The run's ``result.json``, its loss curve (every 50th step) and accuracy, and the command, into
    ``data/results/ch6_encoder_<name>.json``; the paper's encoder also to :data:`VIDEO_ENCODER`."""
    def run() -> None:
        import shutil

        name = _encoder_name(loss, mode)
        src = repo_root() / RUNS / f"ch6_encoder_{name}"
        rows = [json.loads(line) for line in (src / "metrics.jsonl").read_text().splitlines() if line.strip()]
        curve = [r for r in rows if "loss" in r and (r["step"] % 50 == 0 or r["step"] == 1)]
        doc = {**json.loads((src / "result.json").read_text()), "command": "bcz " + shlex.join(_encoder_argv(loss, mode)),
               "config": json.loads((src / "config.json").read_text()), "curve": curve}
        dest = data_dir() / "results" / f"ch6_encoder_{name}.json"
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(json.dumps(repo_relative(doc), indent=1))
        if name == "bcz":
            target = data_dir() / Path(VIDEO_ENCODER).relative_to("data")
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src / "encoder.safetensors", target)

    return run


def _vectors_argv(encoder: str, which: str) -> tuple[str, ...]:
    """``which``: ``train`` (split train), ``heldout`` (the 28 tasks' videos), ``val`` / ``tecnet_val`` (split val)."""
    split = ("--heldout",) if which == "heldout" else ("--split", "val") if which.endswith("val") else ()
    return ("train-video", "vectors", "--encoder", encoder, "--catalog", f"{HUMAN}/catalog.sqlite", *split,
            "--per-task", "10", "--seed", "0", "--out", _vectors(which))


VIDEO_RUN = f"{RUNS}/ch6_video"
VIDEO_POLICY = "data/checkpoints/policy_video.safetensors"


def _video_policy_argv() -> tuple[str, ...]:
    """Chapter 4's 21-task recipe on frozen video task vectors (BC-Z's second stage, App. D)."""
    return (*_train_argv("video", 4, out=VIDEO_RUN), "--task-vectors", _vectors("train"))


def _video_eval_argv(which: str) -> tuple[str, ...]:
    """The video policy on its 21 training tasks (``which="21"``) or on the held-out tasks (``"heldout"``)."""
    heldout = which == "heldout"
    select = ("--heldout", "--distractors", "4-5") if heldout else ("--family", "21-task", "--distractors", "1-5")
    return ("eval", "--checkpoint", VIDEO_POLICY, *select, "--episodes", "10", "--seed", "0",
            "--conditioning", "video", "--task-vectors", _vectors("heldout" if heldout else "train"), "--n-envs", "4",
            "--no-progress", "--out", f"data/results/ch6_{'heldout_4-5' if heldout else '21task'}_video.json")


# --------------------------------------------------------------------------- what stages read of each other
def _catalog(folder: str) -> str:
    """The catalog of a collection folder (what ``--catalog`` reads)."""
    return f"{folder}/catalog.sqlite"


def _encoder_file(loss: str, mode: str) -> str:
    """The encoder a ``train-video-*`` stage leaves in its run folder."""
    return f"{RUNS}/ch6_encoder_{_encoder_name(loss, mode)}/encoder.safetensors"


LIVE_TASKS = ("knock the bottle over", "push the ceramic bowl across the table", "move the arm in a circular motion",
              "knock the eraser over")
LIVE_RUN = f"{RUNS}/ch5_dagger_live"
ONE_TASK = "place the bottle in the ceramic bowl"
ONE_RUN = f"{RUNS}/ch5_dagger1"
ONE_FINAL_STEPS = 3000  # a shorter recipe than the 8-task arms': one task, and the session's budget


def _iteration_checkpoint(k: int) -> str:
    """The policy HG-DAgger iteration ``k`` of ``dagger-8`` deploys: the shipped one (k = 1) or iteration k - 1's."""
    return shipped_checkpoint("language") if k == 1 else f"{DAGGER_RUN}/iter_{k - 1:02d}/train/policy.safetensors"


def _live_checkpoint(k: int) -> str:
    """The same for the live run (``dagger-live``)."""
    return shipped_checkpoint("language") if k == 1 else f"{LIVE_RUN}/iter_{k - 1:02d}/train/policy.safetensors"


def _ablation_checkpoint(arm: str) -> str:
    """Chapter 5's equal-data arms on the 8-task subset: expert demos alone, or HG-DAgger's final policy."""
    return f"{RUNS}/ch5_expert8/policy.safetensors" if arm == "expert" else f"{DAGGER_RUN}/final/policy.safetensors"


def _one_checkpoint(arm: str) -> str:
    """The same arms on the paper's one task."""
    return f"{RUNS}/ch5_expert1/policy.safetensors" if arm == "expert" else f"{ONE_RUN}/final/policy.safetensors"


def _video_stages() -> tuple[Stage, ...]:
    return (
        Stage("human-videos", f"human videos of all 128 tasks, {HUMAN_VIDEOS_PER_TASK} each (a floating hand, 5x "
                              "faster, 2 webcams per recording, 16 rooms)",
              (f"{HUMAN}/catalog.sqlite",), lambda: [_human_argv()], minutes=8),
        *(Stage(f"train-video-{_encoder_name(loss, mode).replace('_', '-')}",
                f"a video encoder, loss {loss}, batches {mode}, {VIDEO_STEPS} steps (App. E)",
                (f"data/results/ch6_encoder_{_encoder_name(loss, mode)}.json",
                 *((VIDEO_ENCODER,) if loss == "bcz" else ())),
                lambda loss=loss, mode=mode: [_encoder_argv(loss, mode)], after=_ship_encoder_run(loss, mode),
                inputs=(_catalog(DEMOS_100), _catalog(HUMAN)), leaves=(_encoder_file(loss, mode),),
                minutes=25 if loss != "language" else 18)
          for loss, mode in VIDEO_ARMS),
        Stage("vectors-video", "task vectors of the shipped encoder: the mean of 10 human videos per task, for "
                               "training tasks, held-out tasks and (App. F) held-out videos of training tasks",
              tuple(_vectors(w) for w in ("train", "heldout", "val")),
              lambda: [_vectors_argv(VIDEO_ENCODER, w) for w in ("train", "heldout", "val")],
              inputs=(VIDEO_ENCODER, _catalog(HUMAN)), minutes=2),
        Stage("vectors-tecnet", "the contrastive encoder's mean embeddings of held-out videos of training tasks "
                                "(App. F's comparison)", (_vectors("tecnet_val"),),
              lambda: [_vectors_argv(_encoder_file("tecnet", "task"), "tecnet_val")],
              inputs=(_encoder_file("tecnet", "task"), _catalog(HUMAN)), minutes=1),
        Stage("train-21-video", f"the video-conditioned policy: chapter 4's 21-task recipe ({TRAIN_STEPS_21} steps) "
                                "on frozen video task vectors", (VIDEO_POLICY,),
              lambda: [_video_policy_argv()], after=_ship(_video_policy_argv, VIDEO_POLICY),
              inputs=(_catalog(DEMOS_21), _vectors("train")), minutes=40),
        Stage("eval-21-video", "that policy on the 21 tasks, 10 episodes each, conditioned on video task vectors",
              ("data/results/ch6_21task_video.json",), lambda: [_video_eval_argv("21")],
              inputs=(VIDEO_POLICY, _vectors("train")), minutes=5),
        Stage("eval-21-video-heldout", "that policy on the 28 held-out tasks, 4-5 distractors (the paper's video "
                                       "column), conditioned on held-out videos",
              ("data/results/ch6_heldout_4-5_video.json",), lambda: [_video_eval_argv("heldout")],
              inputs=(VIDEO_POLICY, _vectors("heldout")), minutes=14),
    )


STAGES: tuple[Stage, ...] = (
    Stage("demos-21", f"expert demonstrations of the 21-task family: {DEMOS_PER_TASK_21} per task, 1-5 distractors, "
                      "72 px",
          (f"{DEMOS_21}/catalog.sqlite",), lambda: [_demos_argv()], minutes=7),
    Stage("labels-retrace", "chapter 3's retrace check: 42 of those demos replayed from their labels, per labelling",
          ("data/results/ch3_label_retrace.json",),
          lambda: [("bench", "labels", "--catalog", f"{DEMOS_21}/catalog.sqlite", "--episodes", "42",
                    "--out", "data/results/ch3_label_retrace.json")],
            inputs=(_catalog(DEMOS_21),), minutes=2),
    Stage("oracle", "chapter 3's closed-loop label check: the oracle executed one App. C label per step, 40 "
                    "episodes on each of three pick tasks",
          ("data/results/ch3_oracle.json",),
          lambda: [("bench", "oracle", "--episodes", "40", "--tasks", "place the bottle in the ceramic bowl",
                    "place the pepper in the ceramic bowl", "pick up the ceramic cup",
                    "--out", "data/results/ch3_oracle.json")], minutes=3),
    Stage("bench-learn-state", "App. B's single-task check, perception-free arm: 40 oracle-labelled DART demos, "
                               "6 DAgger rounds, 50 fresh layouts (chapter 4)",
          ("data/results/ch4_bench_learn_state.json",),
          lambda: [("bench", "learn", "--seed", "1", "--arms", "state", "--threads", "1",
                    "--out", "data/results/ch4_bench_learn_state.json")], minutes=10),
    Stage("bench-learn-state-seed2", "bench-learn-state on another seed (other demos, DAgger rounds and networks; "
                                     "the same 50 test layouts)",
          ("data/results/ch4_bench_learn_state_seed2.json",),
          lambda: [("bench", "learn", "--seed", "2", "--arms", "state", "--threads", "1",
                    "--out", "data/results/ch4_bench_learn_state_seed2.json")], minutes=10),
    Stage("bench-learn-fixed", "App. B's single-task check, fixed scene: the FiLM ResNet on 72 px head-camera "
                               "images, every episode on one layout from a jittered arm start, otherwise as "
                               "bench-learn-state (chapter 4)",
          ("data/results/ch4_bench_learn_fixed.json",),
          lambda: [("bench", "learn", "--seed", "1", "--arms", "fixed", "--threads", "1",
                    "--out", "data/results/ch4_bench_learn_fixed.json")], minutes=35),
    *(Stage(f"train-21-{c}", f"the {c}-conditioned policy on the 21-task family ({TRAIN_STEPS_21} steps)",
            (f"data/checkpoints/policy_{c}.safetensors",), lambda c=c: [_train_argv(c)], after=_export(c),
            inputs=(_catalog(DEMOS_21),), minutes=30)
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
            inputs=(_catalog(DEMOS_21_MORE),),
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
            after=_ship(lambda c=c: _attempt8_argv(c), attempt8_checkpoint(c)),
            inputs=(_catalog(DEMOS_21_MOST), f"{_attempt7_run(c)}/policy.safetensors"),
            minutes=93)  # measured: 93 min each with the two arms side by side on the 2 cores
      for c in ("language", "onehot")),
    *(Stage(f"eval-21-{c}-x400", "that shipped policy on the 21 tasks, chapter 4's protocol",
            (f"data/results/{ATTEMPT_8}_{c}.json",),
            lambda c=c: [_eval_argv(c, attempt8_checkpoint(c), f"data/results/{ATTEMPT_8}_{c}.json")],
            inputs=(attempt8_checkpoint(c),), minutes=5)
      for c in ("language", "onehot")),
    Stage("dagger-8", f"chapter 5: {DAGGER_ITERATIONS} HG-DAgger iterations on the 8-task subset from "
                      f"{DAGGER_EXPERT_EPISODES} expert demos per task, then a policy from scratch on the aggregate",
          ("data/results/ch5_dagger_8task.json",), lambda: [_dagger_argv()],
          after=lambda: _ship_iterations(DAGGER_RUN, "ch5_dagger_8task.json", _dagger_argv()),
          inputs=(_catalog(DEMOS_21), shipped_checkpoint("language")), leaves=(*map(_iteration_checkpoint, range(2, DAGGER_ITERATIONS + 1)), _ablation_checkpoint("hgdagger")), minutes=50),
    Stage("dagger-live", "chapter 5's live metric: 3 HG-DAgger iterations on the four tasks the shipped policy "
                         "sometimes does alone (knocking over, pushing, the arm circle)",
          ("data/results/ch5_dagger_live.json",), lambda: [_dagger_live_argv()],
          after=lambda: _ship_iterations(LIVE_RUN, "ch5_dagger_live.json", _dagger_live_argv()),
          inputs=(_catalog(DEMOS_21), shipped_checkpoint("language")), leaves=tuple(map(_live_checkpoint, (2, 3))), minutes=25),
    *(Stage(f"eval-5-live-iteration-{k}", f"chapter 5: the policy deployed in live-run iteration {k}, evaluated "
                                           "autonomously on its four tasks",
            (f"data/results/ch5_live_iteration{k}.json",), lambda k=k: [_live_eval_argv(k)],
            inputs=(_live_checkpoint(k),), minutes=2)
      for k in (1, 2, 3)),
    Stage("train-5-expert", f"chapter 5: the equal-data arm, {2 * DAGGER_EXPERT_EPISODES} expert demos per task of "
                            "the 8-task subset, the same recipe from scratch",
          (f"{RUNS}/ch5_expert8/policy.safetensors",), lambda: [_expert_arm_argv()],
          inputs=(_catalog(DEMOS_21),), minutes=16),
    *(Stage(f"eval-5-iteration-{k}", f"chapter 5: the policy deployed in HG-DAgger iteration {k}, evaluated "
                                      "autonomously on the 8-task subset (the live metric's success axis)",
            (f"data/results/ch5_iteration{k}_8task.json",), lambda k=k: [_iteration_eval_argv(k)],
            inputs=(_iteration_checkpoint(k),), minutes=3)
      for k in range(1, DAGGER_ITERATIONS + 1)),
    *(Stage(f"eval-5-{arm}", f"chapter 5: the {arm} arm on the 8-task subset, 10 episodes each",
            (f"data/results/ch5_ablation_{arm}_8task.json",), lambda arm=arm: [_ablation_eval_argv(arm)],
            inputs=(_ablation_checkpoint(arm),), minutes=3)
      for arm in ("expert", "hgdagger")),
    Stage("dagger-1", "chapter 5: the equal-data ablation on the paper's one task, 4 short HG-DAgger iterations "
                      f"from {DAGGER_EXPERT_EPISODES} expert demos, then a policy from scratch",
          ("data/results/ch5_dagger_1task.json",), lambda: [_dagger_one_argv()],
          after=lambda: _ship_iterations(ONE_RUN, "ch5_dagger_1task.json", _dagger_one_argv()),
          inputs=(_catalog(DEMOS_21), shipped_checkpoint("language")), leaves=(_one_checkpoint("hgdagger"),), minutes=15),
    Stage("train-5-expert-1", f"chapter 5: the one-task expert arm, {2 * DAGGER_EXPERT_EPISODES} demos, the same recipe",
          (f"{RUNS}/ch5_expert1/policy.safetensors",), lambda: [_expert_one_argv()],
          inputs=(_catalog(DEMOS_21),), minutes=8),
    *(Stage(f"eval-5-{arm}-1", f"chapter 5: the one-task {arm} arm, 20 episodes",
            (f"data/results/ch5_ablation_{arm}_1task.json",), lambda arm=arm: [_one_eval_argv(arm)],
            inputs=(_one_checkpoint(arm),), minutes=1)
      for arm in ("expert", "hgdagger")),
    Stage("demos-100", f"expert demonstrations of all 100 training tasks (chapter 7): {DEMOS_PER_TASK_100} per task, "
                       "1-5 distractors, 72 px", (f"{DEMOS_100}/catalog.sqlite",), lambda: [_demos_100_argv()],
          minutes=15),  # estimated from demos-21's 4.5 episodes/s
    *(Stage(f"train-100-{c}", f"the {c}-conditioned policy on all 100 training tasks ({TRAIN_STEPS_100} steps)",
            (shipped_checkpoint(c, 7),), lambda c=c: [_train_argv(c, 7)], after=_export(c, 7),
            inputs=(_catalog(DEMOS_100),), minutes=55)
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
    *(Stage(f"demos-single-{scenes}", f"the ablations' single task, {n} demos, 1 distractor, "
                                      f"{'one fixed scene' if scenes == 'fixed' else 'randomised scenes'}",
            (f"{_single_demos(scenes)}/catalog.sqlite",), lambda scenes=scenes, n=n: [_single_demos_argv(scenes, n)],
            minutes=2 if scenes == "fixed" else 6)
      for scenes, n in SINGLE_COLLECTIONS),
    *(Stage(f"train-single-{scenes}-{n}", f"single-task policy on the first {n} {scenes}-scene demos "
                                          f"({SINGLE_STEPS} steps, one-hot)",
            (f"{_single_run(scenes, n)}/policy.safetensors",), lambda scenes=scenes, n=n: [_single_train_argv(scenes, n)],
            inputs=(_catalog(_single_demos(scenes)),),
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
            inputs=(_catalog(_single_demos("random")),), minutes=10)
      for k in (1, 3)),
    *(Stage(f"eval-single-random-200-n{k}", f"that policy on the single task, 20 episodes, 1 distractor",
            (f"data/results/ch3_labels_single_n{k}.json",),
            lambda k=k: [_single_eval_argv(f"{_single_run('random', 200, k)}/policy.safetensors",
                                           f"ch3_labels_single_n{k}", False)],
                                           inputs=(f"{_single_run('random', 200, k)}/policy.safetensors",), minutes=1)
      for k in (1, 3)),
    Stage("train-21-onehot-n1", f"chapter 3's label ablation on the family: the one-hot 21-task recipe "
                                f"({TRAIN_STEPS_21} steps) with N = 1 labels",
          (N1_CHECKPOINT,), lambda: [_train_argv("onehot", 4, 1)], after=_export("onehot", 4, 1, N1_CHECKPOINT),
          inputs=(_catalog(DEMOS_21),), minutes=35),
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
            lambda arm=arm: [_train_argv("onehot", 4, _ARM_N[arm], _ablation_run(arm))],
            inputs=(_catalog(DEMOS_21),), minutes=35)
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
    *_video_stages(),
)


def _eight_tasks() -> list[str]:
    from bcz_lib.tasks import train_tasks

    return [t.sentence for t in train_tasks("21-task") if t.eight_task]


def _dagger_argv() -> tuple[str, ...]:
    return ("dagger", "--catalog", DEMOS_21, "--family", "8-task", "--policy", shipped_checkpoint("language"),
            "--iterations", str(DAGGER_ITERATIONS), "--episodes", "10", "--expert-episodes",
            str(DAGGER_EXPERT_EPISODES), "--final-steps", str(DAGGER_FINAL_STEPS), "--seed", "0", "--workers", "1",
            "--out", DAGGER_RUN, "--no-progress")




def _dagger_live_argv() -> tuple[str, ...]:
    return ("dagger", "--catalog", DEMOS_21, "--tasks", *LIVE_TASKS, "--policy", shipped_checkpoint("language"),
            "--iterations", "3", "--episodes", "10", "--seed", "0", "--workers", "1", "--out", LIVE_RUN,
            "--no-progress")


def _live_eval_argv(k: int) -> tuple[str, ...]:
    return ("eval", "--checkpoint", _live_checkpoint(k), "--tasks", *LIVE_TASKS, "--episodes", "10", "--distractors", "1-5",
            "--seed", "0", "--conditioning", "language", "--n-envs", "4", "--no-progress", "--out",
            f"data/results/ch5_live_iteration{k}.json")




def _dagger_one_argv() -> tuple[str, ...]:
    return ("dagger", "--catalog", DEMOS_21, "--tasks", ONE_TASK, "--policy", shipped_checkpoint("language"),
            "--iterations", str(DAGGER_ITERATIONS), "--episodes", "10", "--train-steps", "500", "--expert-episodes",
            str(DAGGER_EXPERT_EPISODES), "--final-steps", str(ONE_FINAL_STEPS), "--seed", "0", "--workers", "1",
            "--out", ONE_RUN, "--no-progress")


def _expert_one_argv() -> tuple[str, ...]:
    return ("train", "--catalog", f"{DEMOS_21}/catalog.sqlite", "--tasks", ONE_TASK, "--conditioning", "language",
            "--balanced", "--steps", str(ONE_FINAL_STEPS), "--lr-schedule", "cosine", "--warmup-steps", "300",
            "--val-every", "1000", "--checkpoint-every", "500", "--threads", "1", "--seed", "0",
            "--out", f"{RUNS}/ch5_expert1", "--no-progress")


def _one_eval_argv(arm: str) -> tuple[str, ...]:
    return ("eval", "--checkpoint", _one_checkpoint(arm), "--tasks", ONE_TASK, "--episodes", "20", "--distractors", "1-5",
            "--seed", "0", "--conditioning", "language", "--n-envs", "4", "--no-progress", "--out",
            f"data/results/ch5_ablation_{arm}_1task.json")


def _ship_iterations(run: str, name: str, argv: tuple[str, ...]) -> None:
    """Copy a run's ``iterations.json`` (every row carries its commit) into ``data/results``, paths repo-relative."""
    src = repo_root() / run / "iterations.json"
    doc = repo_relative(json.loads(src.read_text()))
    doc["command"] = "bcz " + shlex.join(argv)
    dest = data_dir() / "results" / name
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(doc, indent=1))


def _expert_arm_argv() -> tuple[str, ...]:
    return ("train", "--catalog", f"{DEMOS_21}/catalog.sqlite", "--tasks", *_eight_tasks(), "--conditioning",
            "language", "--balanced", "--steps", str(DAGGER_FINAL_STEPS), "--lr-schedule", "cosine",
            "--warmup-steps", "500", "--val-every", "1500", "--checkpoint-every", "500", "--threads", "1",
            "--seed", "0", "--out", f"{RUNS}/ch5_expert8", "--no-progress")


def _eight_task_eval_argv(checkpoint: str, out: str) -> tuple[str, ...]:
    return ("eval", "--checkpoint", checkpoint, "--tasks", *_eight_tasks(), "--episodes", "10", "--distractors",
            "1-5", "--seed", "0", "--conditioning", "language", "--n-envs", "4", "--no-progress", "--out", out)


def _ablation_eval_argv(arm: str) -> tuple[str, ...]:
    return _eight_task_eval_argv(_ablation_checkpoint(arm), f"data/results/ch5_ablation_{arm}_8task.json")


def _iteration_eval_argv(k: int) -> tuple[str, ...]:
    """Iteration ``k`` deploys the shipped policy (k = 1) or the one iteration ``k - 1`` trained."""
    return _eight_task_eval_argv(_iteration_checkpoint(k), f"data/results/ch5_iteration{k}_8task.json")


def _eval_100_argv(conditioning: str, which: str, distractors: str, paraphrase: str | None = None) -> tuple[str, ...]:
    """Chapter 7's evaluations of the 100-task policies (``which``: ``heldout`` or a family)."""
    select = ("--heldout",) if which == "heldout" else ("--family", which)
    name = (f"ch7_paraphrase_{paraphrase}" if paraphrase else
            f"ch7_heldout_{distractors}" if which == "heldout" else f"ch7_train21_{conditioning}")
    return ("eval", "--checkpoint", shipped_checkpoint(conditioning, 7), *select, "--episodes", "10",
            "--distractors", distractors, "--seed", "0", "--conditioning", conditioning, "--n-envs", "4",
            *(("--paraphrase", paraphrase) if paraphrase else ()), "--no-progress", "--out",
            f"data/results/{name}.json")
