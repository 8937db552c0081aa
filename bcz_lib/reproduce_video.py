"""Chapter 6's stages: human videos, the video encoders, task vectors and the video policy (chapter 6; paper §5.1, App. E, F).

``human-videos`` records the human videos of all 128 tasks; one
``train-video-*`` stage per encoder arm (:data:`VIDEO_ARMS`: the paper's loss,
the language-only loss under three batch modes, App. F's contrastive TecNet)
trains an encoder for :data:`VIDEO_STEPS` steps on them and the 100 tasks'
robot demonstrations; ``vectors-*`` embeds videos into task vectors; and
``train-21-video`` trains chapter 4's 21-task recipe (:func:`bcz_lib.recipes.train_argv`)
on frozen video task vectors, evaluated on its training tasks and on the
held-out tasks. ``demos-100-val`` records a few held-out robot demos of the
100 training tasks and ``diagnose-video`` takes the shipped encoder's video
accuracy apart (:mod:`bcz_lib.video_diagnosis`). :data:`STAGES` is this
chapter's part of :data:`bcz_lib.reproduce.STAGES`.
"""

from __future__ import annotations

import json
import shlex
from collections.abc import Callable, Sequence
from pathlib import Path

from bcz_lib.pipeline import Stage, out_folder
from bcz_lib.modes import RENDER_SIZE
from bcz_lib.recipes import DEMOS_100, DEMOS_21, RUNS, TRAIN_STEPS_21, catalog_file, ship, train_argv
from bcz_lib.runs import data_dir, repo_relative, repo_root, write_json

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


def _ship_video_run(name: str, argv: Callable[[], tuple[str, ...]], encoder: str | None = None,
                    until: int | None = None) -> Callable[[], None]:
    """The run ``argv`` writes (its ``--out``): ``result.json``, its loss curve (every 50th step), its video
    accuracy along the way (``--eval-every``) and the command, into ``data/results/<name>.json``; with
    ``encoder``, the encoder is copied there too. With ``until``, a part of a longer run: its first ``until``
    steps, and in place of the result what its snapshot ``encoder_step<until>.safetensors`` records."""
    def run() -> None:
        import shutil

        from bcz_lib.video_encoder import load_video_encoder

        args = argv()
        src = repo_root() / out_folder(args)
        rows = [json.loads(line) for line in (src / "metrics.jsonl").read_text().splitlines() if line.strip()]
        rows = [r for r in rows if until is None or r["step"] <= until]
        curve = [r for r in rows if "loss" in r and (r["step"] % 50 == 0 or r["step"] == 1)]
        result = (json.loads((src / "result.json").read_text()) if until is None
                  else load_video_encoder(src / f"encoder_step{until}.safetensors")[1])
        doc = {**result, "command": "bcz " + shlex.join(args),
               "config": json.loads((src / "config.json").read_text()), "curve": curve,
               "accuracy_curve": [r for r in rows if "video_accuracy" in r]}
        dest = data_dir() / "results" / f"{name}.json"
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(json.dumps(repo_relative(doc), indent=1))
        if encoder is not None:
            target = data_dir() / Path(encoder).relative_to("data")
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src / "encoder.safetensors", target)

    return run


def _ship_encoder_run(loss: str, mode: str) -> Callable[[], None]:
    """``data/results/ch6_encoder_<name>.json``; the paper's encoder also to :data:`VIDEO_ENCODER`."""
    name = _encoder_name(loss, mode)
    return _ship_video_run(f"ch6_encoder_{name}", lambda: _encoder_argv(loss, mode),
                           VIDEO_ENCODER if name == "bcz" else None)


#: The encoders on the paper's volume of human videos (:data:`HUMAN_FULL`): the paper's design (loss
#: ``bcz``, the reference) and its language-only arm (``table:video-batch``'s task batches), with the
#: shipped stages' settings, trained longer, in parts of at most 90 minutes (``--until-step``).
FULL_LOSSES = ("bcz", "language", "sentence-softmax")  # the last beyond the paper: the object probe's arm, 100 tasks
FULL_STEPS = 15000
FULL_PART_STEPS = 5000


def _full_run(loss: str) -> str:
    return f"{RUNS}/ch6_encoder_{loss}190"


def _full_argv(loss: str, until: int | None = None) -> tuple[str, ...]:
    """An encoder (``loss``, task batches) on all 100 tasks' 180 human training videos each."""
    return ("train-video", "encoder", "--robot-catalog", catalog_file(DEMOS_100), "--human-catalog",
            catalog_file(HUMAN_FULL), "--loss", loss, "--batch-mode", "task", "--steps", str(FULL_STEPS),
            "--batch-tasks", str(VIDEO_BATCH_TASKS), "--lr", str(VIDEO_LR), "--eval-every", "1000", "--seed", "0",
            "--threads", "1", "--out", _full_run(loss), "--no-progress",
            *(() if until is None else ("--until-step", str(until))))


def _parted_stages(stage: str, result: str, what: str, argv: Callable[[int | None], tuple[str, ...]], steps: int,
                   part_steps: int, inputs: tuple[str, ...], minutes: int) -> tuple[Stage, ...]:
    """A run of ``steps`` steps in parts of ``part_steps`` (``argv(until)`` passes ``--until-step``), each a
    stage of at most 90 minutes that resumes the last: ``<stage>-<k>`` for each part but the last (each ships
    its curve so far as ``data/results/<result>_part<k>.json``), then ``<stage>``, which ships the whole run as
    ``data/results/<result>.json``."""
    run, parts, prev = out_folder(argv(None)), [], ()
    for until in range(part_steps, steps, part_steps):
        snapshot, k = f"{run}/encoder_step{until}.safetensors", until // part_steps
        parts.append(Stage(f"{stage}-{k}", f"{what}: steps {until - part_steps + 1}-{until} of {steps}, and the "
                                           "curve so far", (f"data/results/{result}_part{k}.json",),
                           lambda until=until: [argv(until)],
                           after=_ship_video_run(f"{result}_part{k}", lambda until=until: argv(until), until=until),
                           inputs=inputs + prev, leaves=(snapshot,), minutes=minutes))
        prev = (snapshot,)
    parts.append(Stage(stage, f"{what}: its last {part_steps} steps, and the whole run",
                       (f"data/results/{result}.json",), lambda: [argv(None)],
                       after=_ship_video_run(result, lambda: argv(None)),
                       inputs=inputs + prev, leaves=(f"{run}/encoder.safetensors",), minutes=minutes))
    return tuple(parts)


def _full_stages(loss: str) -> tuple[Stage, ...]:
    """``train-video-<loss>190-<k>`` for each part, then ``train-video-<loss>190`` (:func:`_parted_stages`)."""
    what = {"bcz": "the reference encoder", "language": "the language-only encoder",
            "sentence-softmax": "the sentence-softmax encoder (beyond the paper)"}[loss]
    return _parted_stages(f"train-video-{loss}190", f"ch6_encoder_{loss}190",
                          f"{what} on {HUMAN_FULL_PER_TASK} human videos per task",
                          lambda until: _full_argv(loss, until), FULL_STEPS, FULL_PART_STEPS,
                          (catalog_file(DEMOS_100), catalog_file(HUMAN_FULL), HUMAN_FULL_DONE),  # the marker: whole
                          50 if loss == "bcz" else 30)


#: Chapter 6's data probe: ten training tasks (numpy ``default_rng(0).choice`` of the 100, without
#: replacement), with 100 human videos each, 20 of them held out.
PROBE_TASKS = ("place apple in red bowl", "place apple in plastic cup", "place eraser in tray",
               "place towel in plastic cup", "wipe red bowl with towel", "pick up the ceramic bowl",
               "knock the bottle over", "wipe red bowl with brush", "move the arm in a circular motion",
               "place the white sponge in the ceramic bowl")
HUMAN_PROBE = f"{RUNS}/human_probe"
PROBE_PER_TASK = (16, 80)  # human training videos per task: what runs/human has, and five times that
PROBE_STEPS = 2000


#: Chapter 6's full human-video set: the paper's volume (18,726 videos of 100 tasks, about 190 each), 95
#: recordings x 2 webcams of every training task, the last 5 recordings (10 videos) held out; another seed.
HUMAN_FULL = f"{RUNS}/human190"
HUMAN_FULL_PER_TASK = 190
HUMAN_FULL_VAL_ROLLOUTS = 5


#: Written once ``human-videos-190`` has finished: its catalog exists from the first video on, so the catalog
#: alone would let a cut collection pass for a whole one (and feed a partial set to the 15,000-step runs).
HUMAN_FULL_DONE = f"{HUMAN_FULL}/complete.json"


def _mark_human_full_done() -> None:
    from bcz_lib.catalog import Catalog

    cat = Catalog(repo_root() / catalog_file(HUMAN_FULL), create=False)
    try:
        rows = cat.query("SELECT split, COUNT(*) AS n, SUM(success) AS ok FROM episodes GROUP BY split").dicts()
    finally:
        cat.close()
    write_json(repo_root() / HUMAN_FULL_DONE, {"command": "bcz " + shlex.join(_human_full_argv()),
                                               "splits": {r["split"]: {"videos": r["n"], "succeeded": r["ok"]}
                                                          for r in rows}})


def _human_full_argv() -> tuple[str, ...]:
    return ("human-videos", "--all-train", "--videos-per-task", str(HUMAN_FULL_PER_TASK), "--val-rollouts",
            str(HUMAN_FULL_VAL_ROLLOUTS), "--workers", "1", "--seed", "2", "--out", HUMAN_FULL, "--no-progress")


def _human_probe_argv() -> tuple[str, ...]:
    return ("human-videos", "--tasks", *PROBE_TASKS, "--videos-per-task", "100", "--val-rollouts", "10",
            "--workers", "1", "--seed", "1", "--out", HUMAN_PROBE, "--no-progress")


def _probe_argv(n: int, loss: str = "bcz", frame_size: int | None = None, steps: int = PROBE_STEPS,
                out: str | None = None, human: str = HUMAN_PROBE, tasks: tuple[str, ...] = PROBE_TASKS,
                until: int | None = None) -> tuple[str, ...]:
    """An encoder (by default the paper's: ``loss`` bcz, task batches) on a probe's ten ``tasks``, ``n`` of
    ``human``'s videos per task; ``frame_size``: the side of each tiled frame (default: the encoder's 32 px);
    ``until``: a part of the run (``--until-step``)."""
    size = () if frame_size is None else ("--frame-size", str(frame_size))
    return ("train-video", "encoder", "--robot-catalog", catalog_file(DEMOS_100), "--human-catalog",
            catalog_file(human), "--tasks", *tasks, "--human-per-task", str(n), "--loss", loss,
            "--batch-mode", "task", "--steps", str(steps), "--batch-tasks", str(VIDEO_BATCH_TASKS), *size,
            "--lr", str(VIDEO_LR), "--eval-every", "250", "--seed", "0", "--threads", "1",
            "--out", out or f"{RUNS}/ch6_probe_{n}", "--no-progress",
            *(() if until is None else ("--until-step", str(until))))


#: The resolution probe: the probe's ten tasks and all their human videos, language loss only (the
#: encoder alone, three times faster a step than with the BC term), tiled frames of 32 or 64 px.
PROBE_FRAME_SIZES = (32, 64)
PROBE_RES_STEPS = 1500


def _probe_res_argv(frame_size: int) -> tuple[str, ...]:
    return _probe_argv(max(PROBE_PER_TASK), "language", frame_size, PROBE_RES_STEPS,
                       f"{RUNS}/ch6_probe_res_{frame_size}")


#: The object probe: where the 100 tasks differ, they mostly differ by object (70 are pick-and-place), and
#: the shipped encoder names the skill of 76 % of its training videos but the task of 3 %. Ten pick-and-place
#: tasks (numpy ``default_rng(0).choice`` of the 70, without replacement, in task order), 80 of
#: :data:`HUMAN_FULL`'s human videos each, the resolution probe's language loss and steps, at each frame size:
#: does seeing the objects at twice the pixels tell the tasks apart?
OBJECT_PROBE_TASKS = ("place the ceramic cup in the ceramic bowl", "place the white sponge in the ceramic bowl",
                      "place the pepper on the white sponge", "place sponge in table surface",
                      "place towel in red bowl", "place towel in metal cup", "place eraser in tray",
                      "place grapes in table surface", "place apple in red bowl", "place pepper in purple bowl")


#: The object probe's arms, name -> (frame side, loss, steps, human videos per task). ``32`` and ``64``: the
#: language loss at each frame size. ``softmax`` (beyond the paper): at 32 px, the cross-entropy of the own
#: sentence among the 100 training sentences in place of the cosine regression; the one change.
#: ``softmax-long``: that arm three times as long (does it level off, or is it the steps?). ``softmax-64``:
#: that, at 64 px frames (once the steps no longer help, are the pixels what it lacks?), in parts of 1,500
#: steps, as a 64 px step costs about four 32 px ones. ``softmax-180``: ``softmax-long`` on all 180 training
#: videos per task instead of 80 (it memorises its 80: do more videos of each task cure that?).
OBJECT_PER_TASK = max(PROBE_PER_TASK)  # 80 of HUMAN_FULL's 180 training videos per task
OBJECT_PROBE_ARMS = {"32": (32, "language", PROBE_RES_STEPS, OBJECT_PER_TASK),
                     "64": (64, "language", PROBE_RES_STEPS, OBJECT_PER_TASK),
                     "softmax": (32, "sentence-softmax", PROBE_RES_STEPS, OBJECT_PER_TASK),
                     "softmax-long": (32, "sentence-softmax", 3 * PROBE_RES_STEPS, OBJECT_PER_TASK),
                     "softmax-64": (64, "sentence-softmax", 3 * PROBE_RES_STEPS, OBJECT_PER_TASK),
                     "softmax-180": (32, "sentence-softmax", 3 * PROBE_RES_STEPS,
                                     HUMAN_FULL_PER_TASK - 2 * HUMAN_FULL_VAL_ROLLOUTS)}
OBJECT_PROBE_PARTED = ("softmax-64",)


def _object_probe_argv(arm: str, until: int | None = None) -> tuple[str, ...]:
    frame_size, loss, steps, per_task = OBJECT_PROBE_ARMS[arm]
    return _probe_argv(per_task, loss, frame_size, steps, f"{RUNS}/ch6_probe_object_{arm}", HUMAN_FULL,
                       OBJECT_PROBE_TASKS, until)


def _object_probe_encoder(arm: str) -> str:
    """The encoder an object-probe arm's run leaves."""
    return f"{out_folder(_object_probe_argv(arm))}/encoder.safetensors"


def _object_probe_stages(arm: str) -> tuple[Stage, ...]:
    """``train-video-probe-object-<arm>`` (in parts for :data:`OBJECT_PROBE_PARTED`), shipping
    ``data/results/ch6_probe_object_<arm>.json``."""
    frame_size, loss, steps, per_task = OBJECT_PROBE_ARMS[arm]
    what = (f"the object probe: {len(OBJECT_PROBE_TASKS)} pick-and-place tasks, {per_task} human videos "
            f"each, " + ("the sentence-softmax loss (beyond the paper)" if loss == "sentence-softmax"
                         else "language loss") + f", {frame_size} px frames, {steps} steps, video accuracy every 250")
    inputs = (catalog_file(DEMOS_100), catalog_file(HUMAN_FULL), HUMAN_FULL_DONE)
    per_part = 60 if frame_size == 64 else 15  # minutes for PROBE_RES_STEPS steps here
    name, result = f"train-video-probe-object-{arm}", f"ch6_probe_object_{arm}"
    if arm in OBJECT_PROBE_PARTED:
        return _parted_stages(name, result, what, lambda until: _object_probe_argv(arm, until), steps,
                              PROBE_RES_STEPS, inputs, per_part)
    return (Stage(name, what, (f"data/results/{result}.json",), lambda: [_object_probe_argv(arm)],
                  after=_ship_video_run(result, lambda: _object_probe_argv(arm)), inputs=inputs,
                  leaves=(_object_probe_encoder(arm),),
                  minutes=per_part * steps // PROBE_RES_STEPS),)


def _vectors_argv(encoder: str, which: str) -> tuple[str, ...]:
    """``which``: ``train`` (split train), ``heldout`` (the 28 tasks' videos), ``val`` / ``tecnet_val`` (split val)."""
    split = ("--heldout",) if which == "heldout" else ("--split", "val") if which.endswith("val") else ()
    return ("train-video", "vectors", "--encoder", encoder, "--catalog", f"{HUMAN}/catalog.sqlite", *split,
            "--per-task", "10", "--seed", "0", "--out", _vectors(which))


VIDEO_RUN = f"{RUNS}/ch6_video"
VIDEO_POLICY = "data/checkpoints/policy_video.safetensors"


def _video_policy_argv() -> tuple[str, ...]:
    """Chapter 4's 21-task recipe on frozen video task vectors (BC-Z's second stage, App. D)."""
    return (*train_argv("video", 4, out=VIDEO_RUN), "--task-vectors", _vectors("train"))


def _video_eval_argv(which: str) -> tuple[str, ...]:
    """The video policy on its 21 training tasks (``which="21"``) or on the held-out tasks (``"heldout"``)."""
    heldout = which == "heldout"
    select = ("--heldout", "--distractors", "4-5") if heldout else ("--family", "21-task", "--distractors", "1-5")
    return ("eval", "--checkpoint", VIDEO_POLICY, *select, "--episodes", "10", "--seed", "0",
            "--conditioning", "video", "--task-vectors", _vectors("heldout" if heldout else "train"), "--n-envs", "4",
            "--no-progress", "--out", f"data/results/ch6_{'heldout_4-5' if heldout else '21task'}_video.json")


def _encoder_file(loss: str, mode: str) -> str:
    """The encoder a ``train-video-*`` stage leaves in its run folder."""
    return f"{RUNS}/ch6_encoder_{_encoder_name(loss, mode)}/encoder.safetensors"


DEMOS_100_VAL = f"{RUNS}/demos100_val"
VAL_DEMOS_PER_TASK = 2
DIAGNOSIS = "data/results/ch6_video_diagnosis.json"
DIAGNOSIS_ROBOT_PER_TASK = 4


def _demos_100_val_argv() -> tuple[str, ...]:
    """Held-out robot demos of the 100 training tasks: ``demos-100``'s settings, split val, another seed."""
    return ("collect", "--all-train", "--episodes-per-task", str(VAL_DEMOS_PER_TASK), "--split", "val",
            "--workers", "1", "--distractors", "1-5", "--image-size", str(RENDER_SIZE), "--seed", "1",
            "--out", DEMOS_100_VAL, "--no-progress")


def _diagnosis_argv(encoder: str = VIDEO_ENCODER, human: str = HUMAN, out: str = DIAGNOSIS,
                    human_per_task: int | None = None, tasks: Sequence[str] = ()) -> tuple[str, ...]:
    """An encoder's video accuracy taken apart (chapter 6; :mod:`bcz_lib.video_diagnosis`): by default the
    shipped one's, on all the human videos it trained on."""
    return ("train-video", "diagnose", "--encoder", encoder, "--human-catalog", catalog_file(human),
            "--robot-catalog", catalog_file(DEMOS_100), "--robot-val-catalog", catalog_file(DEMOS_100_VAL),
            "--robot-per-task", str(DIAGNOSIS_ROBOT_PER_TASK), "--seed", "0", "--threads", "1", "--out", out,
            *(() if human_per_task is None else ("--human-per-task", str(human_per_task))),
            *(("--tasks", *tasks) if tasks else ()))


#: The 100-task encoders of :data:`FULL_LOSSES` are diagnosed as the shipped one is (under- or over-fitting?), on
#: the first 20 of the 180 training videos of each task (all 18,000 do not fit in memory beside two training
#: runs) and all held-out ones.
DIAGNOSED_FULL_PER_TASK = 20


def _full_diagnosis(loss: str) -> str:
    return f"data/results/ch6_video_diagnosis_{loss}190.json"


#: The object probe's arms diagnosed the same way, on their ten tasks: the human videos each trained on (80 or
#: 180 per task) against those tasks' held-out ones. Its training loss keeps falling while its held-out accuracy stays
#: level: is it memorising its training videos?
DIAGNOSED_PROBE_ARMS = ("softmax-long", "softmax-64", "softmax-180")


def _probe_diagnosis(arm: str) -> str:
    return f"data/results/ch6_video_diagnosis_probe_object_{arm}.json"


def _probe_diagnosis_stage(arm: str) -> Stage:
    encoder, per_task = _object_probe_encoder(arm), OBJECT_PROBE_ARMS[arm][3]
    return Stage(f"diagnose-video-probe-object-{arm}",
                 f"the object probe's {arm} encoder diagnosed on its {len(OBJECT_PROBE_TASKS)} tasks: its "
                 f"{per_task} training videos per task vs their held-out ones, human vs robot",
                 (_probe_diagnosis(arm),),
                 lambda: [_diagnosis_argv(encoder, HUMAN_FULL, _probe_diagnosis(arm), per_task,
                                          OBJECT_PROBE_TASKS)],
                 inputs=(encoder, catalog_file(HUMAN_FULL), catalog_file(DEMOS_100), catalog_file(DEMOS_100_VAL)),
                 minutes=3)


STAGES: tuple[Stage, ...] = (
    Stage("human-videos", f"human videos of all 128 tasks, {HUMAN_VIDEOS_PER_TASK} each (a floating hand, 5x "
                          "faster, 2 webcams per recording, 16 rooms)",
          (f"{HUMAN}/catalog.sqlite",), lambda: [_human_argv()], minutes=8),
    *(Stage(f"train-video-{_encoder_name(loss, mode).replace('_', '-')}",
            f"a video encoder, loss {loss}, batches {mode}, {VIDEO_STEPS} steps (App. E)",
            (f"data/results/ch6_encoder_{_encoder_name(loss, mode)}.json",
             *((VIDEO_ENCODER,) if loss == "bcz" else ())),
            lambda loss=loss, mode=mode: [_encoder_argv(loss, mode)], after=_ship_encoder_run(loss, mode),
            inputs=(catalog_file(DEMOS_100), catalog_file(HUMAN)), leaves=(_encoder_file(loss, mode),),
            minutes=25 if loss != "language" else 18)
      for loss, mode in VIDEO_ARMS),
    Stage("vectors-video", "task vectors of the shipped encoder: the mean of 10 human videos per task, for "
                           "training tasks, held-out tasks and (App. F) held-out videos of training tasks",
          tuple(_vectors(w) for w in ("train", "heldout", "val")),
          lambda: [_vectors_argv(VIDEO_ENCODER, w) for w in ("train", "heldout", "val")],
          inputs=(VIDEO_ENCODER, catalog_file(HUMAN)), minutes=2),
    Stage("vectors-tecnet", "the contrastive encoder's mean embeddings of held-out videos of training tasks "
                            "(App. F's comparison)", (_vectors("tecnet_val"),),
          lambda: [_vectors_argv(_encoder_file("tecnet", "task"), "tecnet_val")],
          inputs=(_encoder_file("tecnet", "task"), catalog_file(HUMAN)), minutes=1),
    Stage("train-21-video", f"the video-conditioned policy: chapter 4's 21-task recipe ({TRAIN_STEPS_21} steps) "
                            "on frozen video task vectors", (VIDEO_POLICY,),
          lambda: [_video_policy_argv()], after=ship(_video_policy_argv, VIDEO_POLICY),
          inputs=(catalog_file(DEMOS_21), _vectors("train")), minutes=40),
    Stage("eval-21-video", "that policy on the 21 tasks, 10 episodes each, conditioned on video task vectors",
          ("data/results/ch6_21task_video.json",), lambda: [_video_eval_argv("21")],
          inputs=(VIDEO_POLICY, _vectors("train")), minutes=5),
    Stage("eval-21-video-heldout", "that policy on the 28 held-out tasks, 4-5 distractors (the paper's video "
                                   "column), conditioned on held-out videos",
          ("data/results/ch6_heldout_4-5_video.json",), lambda: [_video_eval_argv("heldout")],
          inputs=(VIDEO_POLICY, _vectors("heldout")), minutes=14),
    Stage("human-videos-probe", f"the data probe's human videos: {len(PROBE_TASKS)} training tasks, 100 each "
                                "(20 held out), another seed", (catalog_file(HUMAN_PROBE),),
          lambda: [_human_probe_argv()], minutes=6),
    Stage("human-videos-190", f"the paper's volume of human videos: {HUMAN_FULL_PER_TASK} of each training task "
                              f"({HUMAN_FULL_PER_TASK // 2 - HUMAN_FULL_VAL_ROLLOUTS} recordings x 2 webcams for "
                              f"training, {2 * HUMAN_FULL_VAL_ROLLOUTS} held out), another seed",
          (catalog_file(HUMAN_FULL), HUMAN_FULL_DONE), lambda: [_human_full_argv()], after=_mark_human_full_done,
          minutes=70),
    *(stage for loss in FULL_LOSSES for stage in _full_stages(loss)),
    *(Stage(f"train-video-probe-{n}", f"the data probe: the paper's encoder on {len(PROBE_TASKS)} tasks, {n} human "
                                      f"videos each, {PROBE_STEPS} steps, video accuracy every 250",
            (f"data/results/ch6_probe_{n}.json",), lambda n=n: [_probe_argv(n)],
            after=_ship_video_run(f"ch6_probe_{n}", lambda n=n: _probe_argv(n)),
            inputs=(catalog_file(DEMOS_100), catalog_file(HUMAN_PROBE)), minutes=27)
      for n in PROBE_PER_TASK),
    *(Stage(f"train-video-probe-res-{f}", f"the resolution probe: language loss, {len(PROBE_TASKS)} tasks, "
                                          f"{max(PROBE_PER_TASK)} human videos each, {f} px frames, "
                                          f"{PROBE_RES_STEPS} steps, video accuracy every 250",
            (f"data/results/ch6_probe_res_{f}.json",), lambda f=f: [_probe_res_argv(f)],
            after=_ship_video_run(f"ch6_probe_res_{f}", lambda f=f: _probe_res_argv(f)),
            inputs=(catalog_file(DEMOS_100), catalog_file(HUMAN_PROBE)), minutes=10 if f == 32 else 40)
      for f in PROBE_FRAME_SIZES),
    *(stage for arm in OBJECT_PROBE_ARMS for stage in _object_probe_stages(arm)),
    Stage("demos-100-val", f"held-out robot demos of the 100 training tasks, {VAL_DEMOS_PER_TASK} each (split val; "
                           "what the video diagnosis measures robot videos on)", (catalog_file(DEMOS_100_VAL),),
          lambda: [_demos_100_val_argv()], minutes=4),
    Stage("diagnose-video", "the shipped encoder's video accuracy taken apart: training vs held-out videos, human "
                            "vs robot, per task vs its sentence's nearest other sentence, videos averaged",
          (DIAGNOSIS,), lambda: [_diagnosis_argv()],
          inputs=(VIDEO_ENCODER, catalog_file(HUMAN), catalog_file(DEMOS_100), catalog_file(DEMOS_100_VAL)),
          minutes=3),
    *(Stage(f"diagnose-video-{loss}190", f"the {loss} encoder of the 100-task runs ({HUMAN_FULL_PER_TASK} "
                                         "human videos per task) diagnosed as the shipped one: training vs "
                                         "held-out videos, human vs robot, per task",
            (_full_diagnosis(loss),),
            lambda loss=loss: [_diagnosis_argv(f"{_full_run(loss)}/encoder.safetensors", HUMAN_FULL,
                                               _full_diagnosis(loss), DIAGNOSED_FULL_PER_TASK)],
            inputs=(f"{_full_run(loss)}/encoder.safetensors", catalog_file(HUMAN_FULL), catalog_file(DEMOS_100),
                    catalog_file(DEMOS_100_VAL)), minutes=5)
      for loss in FULL_LOSSES),
    *(_probe_diagnosis_stage(arm) for arm in DIAGNOSED_PROBE_ARMS),
)


__all__ = ["DEMOS_100_VAL", "DIAGNOSIS", "HUMAN", "HUMAN_VIDEOS_PER_TASK", "STAGES", "VIDEO_ARMS", "VIDEO_BATCH_TASKS",
           "VIDEO_ENCODER", "VIDEO_LR", "VIDEO_POLICY", "VIDEO_RUN", "VIDEO_STEPS"]
