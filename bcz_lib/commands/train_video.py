"""``bcz train-video``: train the video encoder, compute task vectors, measure video accuracy (chapter 6; App. E).

Actions over :mod:`bcz_lib.video_encoder`:

* ``encoder`` -- :func:`~bcz_lib.video_training.train_video_encoder` (a rerun
  with the same ``--out`` resumes);
* ``vectors`` -- :func:`~bcz_lib.video_embeddings.compute_task_vectors`: the mean
  embedding of N videos per task, written as a
  :class:`~bcz_lib.conditioning.TaskVectors` file;
* ``accuracy`` -- :func:`~bcz_lib.video_embeddings.video_accuracy` over held-out
  videos of training tasks (``table:video-batch``);
* ``diagnose`` -- :func:`~bcz_lib.video_diagnosis.diagnose`: that accuracy taken
  apart (training vs held-out videos, human vs robot, per task against how
  close its sentence is to the others, videos averaged), with Wilson intervals.

The policy on the vectors is ``bcz train --conditioning video --task-vectors FILE``.
"""

from __future__ import annotations

import argparse
import json
import sys

from bcz_lib.runs import stamp
from bcz_lib.video_embeddings import compute_task_vectors, video_accuracy
from bcz_lib.video_encoder import VideoSet, load_video_encoder
from bcz_lib.video_training import BATCH_MODES, LOSSES, VideoTrainConfig, train_video_encoder


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz train-video`` (actions: encoder, vectors, accuracy, diagnose)."""
    sub = parser.add_subparsers(dest="video_command", metavar="<action>")
    d = VideoTrainConfig()
    e = sub.add_parser("encoder", help="train the video encoder (App. E); a rerun with the same --out resumes")
    e.add_argument("--robot-catalog", default=d.robot_catalog, help=f"robot demos (default {d.robot_catalog})")
    e.add_argument("--human-catalog", default=d.human_catalog, help=f"human videos (default {d.human_catalog})")
    e.add_argument("--tasks", nargs="+", metavar="SENTENCE", default=None, help="default: every task with videos")
    e.add_argument("--loss", choices=LOSSES, default=d.loss, help="bcz (BC + language), language (no BC), "
                                                                 "tecnet (BC + contrastive), bc; beyond the paper, "
                                                                 "sentence-softmax (the own sentence the nearest)")
    e.add_argument("--batch-mode", choices=BATCH_MODES, default=d.batch_mode,
                   help="task (pairs per task), 50-50, uniform (the last two with --loss language)")
    for flag, typ in (("batch-tasks", int), ("steps", int), ("lr", float), ("width", int), ("frame-size", int),
                      ("max-frames", int), ("policy-width", int), ("image-size", int), ("seed", int),
                      ("eval-every", int), ("checkpoint-every", int), ("threads", int)):
        e.add_argument(f"--{flag}", type=typ, default=getattr(d, flag.replace("-", "_")))
    e.add_argument("--human-per-task", type=int, default=None,
                   help="train on only the first N human videos of each task (default: all; chapter 6's data probe)")
    e.add_argument("--until-step", type=int, default=None,
                   help="stop at this step (checkpoint + encoder_step<N>.safetensors); rerun without it to finish")
    e.add_argument("--out", default=None, help="run folder (default runs/video-<time>)")
    e.add_argument("--no-progress", action="store_true")
    v = sub.add_parser("vectors", help="task vectors: the mean embedding of N videos per task (App. D, E)")
    v.add_argument("--encoder", required=True, help="encoder.safetensors of a `bcz train-video encoder` run")
    v.add_argument("--catalog", default="data/human", help="videos (default data/human)")
    v.add_argument("--split", default=None, help="train / val / heldout-eval (default: train for training tasks, "
                                                 "heldout-eval for --heldout)")
    which = v.add_mutually_exclusive_group()
    which.add_argument("--tasks", nargs="+", metavar="SENTENCE", default=None)
    which.add_argument("--heldout", action="store_true", help="the 28 held-out tasks")
    v.add_argument("--per-task", type=int, default=10, help="videos averaged per task (paper: 10)")
    v.add_argument("--seed", type=int, default=0)
    v.add_argument("--out", required=True, help="the .npz to write (TaskVectors)")
    a = sub.add_parser("accuracy", help="video accuracy over held-out videos of training tasks (table:video-batch)")
    a.add_argument("--encoder", required=True)
    a.add_argument("--catalog", default="data/human")
    a.add_argument("--split", default="val")
    a.add_argument("--json", action="store_true")
    g = sub.add_parser("diagnose", help="why the video accuracy is what it is: train vs held-out, human vs robot, "
                                        "per task vs sentence closeness (chapter 6)")
    g.add_argument("--encoder", required=True)
    g.add_argument("--human-catalog", default="data/human", help="human videos, splits train and val")
    g.add_argument("--robot-catalog", default=None, help="robot demos trained on (split train); omit to leave out")
    g.add_argument("--robot-val-catalog", default=None, help="held-out robot demos of training tasks (split val)")
    g.add_argument("--robot-per-task", type=int, default=4, help="robot training demos per task (default 4)")
    g.add_argument("--human-per-task", type=int, default=None,
                   help="human training videos per task, the first by catalog id (default all)")
    g.add_argument("--tasks", nargs="+", metavar="SENTENCE", default=None,
                   help="only these tasks' videos (default every training task's); still named among all 100")
    g.add_argument("--seed", type=int, default=0, help="the grouping of videos for averaged accuracy")
    g.add_argument("--threads", type=int, default=1)
    g.add_argument("--out", default=None, help="the result JSON to write (stamped with its provenance)")


def main(args: argparse.Namespace) -> int:
    """``bcz train-video``: exit 2 on bad arguments or missing data."""
    action = getattr(args, "video_command", None)
    if action is None:
        print("usage: bcz train-video {encoder,vectors,accuracy,diagnose} ... (see --help)", file=sys.stderr)
        return 2
    try:
        if action == "encoder":
            cfg = VideoTrainConfig(robot_catalog=args.robot_catalog, human_catalog=args.human_catalog,
                                   tasks=args.tasks, loss=args.loss, batch_mode=args.batch_mode,
                                   batch_tasks=args.batch_tasks, steps=args.steps, lr=args.lr, width=args.width,
                                   frame_size=args.frame_size, max_frames=args.max_frames,
                                   policy_width=args.policy_width, image_size=args.image_size, seed=args.seed,
                                   eval_every=args.eval_every, checkpoint_every=args.checkpoint_every,
                                   human_per_task=args.human_per_task, threads=args.threads, out=args.out,
                                   progress=not args.no_progress, until_step=args.until_step)
            res = train_video_encoder(cfg)
            if res.snapshot is not None:
                print(f"stopped at step {res.step} of {cfg.steps} in {res.run_dir}: the same command without "
                      f"--until-step resumes there\nencoder so far: {res.snapshot}")
                return 0
            print(f"trained {res.step} steps in {res.run_dir} ({res.wall_s:.0f} s this session): last loss "
                  f"{res.losses[-1] if res.losses else float('nan'):.4f}, video accuracy {res.accuracy}")
            print(f"encoder: {res.encoder_path}")
            return 0
        if action == "vectors":
            from bcz_lib.tasks import heldout_tasks

            encoder, _ = load_video_encoder(args.encoder)
            tasks = [t.sentence for t in heldout_tasks()] if args.heldout else args.tasks
            split = args.split or ("heldout-eval" if args.heldout else "train")
            videos = VideoSet.from_catalog(args.catalog, kind="human", tasks=tasks, split=split,
                                           frame_size=encoder.config.resize_to, progress=True)
            if not len(videos):
                print(f"error: no successful human videos in {args.catalog} (split {split}); record them with "
                      f"`bcz human-videos`", file=sys.stderr)
                return 2
            vectors = compute_task_vectors(encoder, videos, per_task=args.per_task, seed=args.seed)
            vectors.info.update(stamp({"encoder": str(args.encoder), "catalog": str(args.catalog), "split": split}))
            path = vectors.save(args.out)
            print(f"{len(vectors)} task vectors ({min(vectors.info['videos'].values())}-"
                  f"{max(vectors.info['videos'].values())} videos each) -> {path}")
            return 0
        if action == "accuracy":
            encoder, _ = load_video_encoder(args.encoder)
            videos = VideoSet.from_catalog(args.catalog, kind="human", split=args.split,
                                           frame_size=encoder.config.resize_to)
            from bcz_lib.tasks import is_heldout

            videos = videos.subset([i for i, t in enumerate(videos.tasks) if not is_heldout(t)])
            res = video_accuracy(encoder, videos)
            print(f"video accuracy {res['accuracy']:.3f} over {res['videos']} videos of {len(res['per_task'])} tasks")
            if args.json:
                print(json.dumps({k: v for k, v in res.items() if k != "predicted"}))
            return 0
        if action == "diagnose":
            return _diagnose(args)
        raise ValueError(f"unknown action {action!r}; the policy on task vectors is "
                         f"`bcz train --conditioning video --task-vectors FILE`")
    except (ValueError, KeyError, FileNotFoundError) as e:
        print(f"bcz train-video {action}: error: {e.args[0] if e.args else e}", file=sys.stderr)
        return 2


def _diagnose(args: argparse.Namespace) -> int:
    """``bcz train-video diagnose``: :func:`~bcz_lib.video_diagnosis.diagnose` on the catalogs' videos; print, write."""
    from bcz_lib.policy import set_threads
    from bcz_lib.runs import repo_relative, write_json
    from bcz_lib.video_diagnosis import SETS, diagnose, load_diagnosis_sets

    set_threads(args.threads)
    encoder, extra = load_video_encoder(args.encoder)
    sets = load_diagnosis_sets(encoder, args.human_catalog, args.robot_catalog, args.robot_val_catalog,
                               robot_per_task=args.robot_per_task, human_per_task=args.human_per_task,
                               tasks=args.tasks, progress=True)
    if not len(sets["human_val"]):
        raise ValueError(f"no held-out human videos of training tasks in {args.human_catalog} (split val)")
    doc = diagnose(encoder, {k: v for k, v in sets.items() if len(v)}, seed=args.seed)
    print(f"chance {100 * doc['chance']:.0f}% (1 in {doc['candidates']} sentences)")
    for name in (n for n in SETS if n in doc["sets"]):
        c = doc["sets"][name]["accuracy"]
        print(f"{name:<12} {100 * c['accuracy']:5.1f}% [{100 * c['low']:.1f}, {100 * c['high']:.1f}] "
              f"({c['correct']}/{c['n']})")
    for split, r in doc["correlation"].items():
        print(f"per-task {split} accuracy vs nearest-sentence cosine: Pearson {r['pearson']}, Spearman "
              f"{r['spearman']} over {r['n']} tasks")
    if args.out:
        doc = {**doc, "encoder": str(args.encoder), "encoder_step": extra.get("step"),
               "encoder_commit": extra.get("commit"), "human_catalog": str(args.human_catalog),
               "robot_catalog": args.robot_catalog, "robot_val_catalog": args.robot_val_catalog,
               "robot_per_task": args.robot_per_task, "human_per_task": args.human_per_task, "only_tasks": args.tasks,
               "seed": args.seed}
        print(f"-> {write_json(args.out, stamp(repo_relative(doc)))}")
    return 0
