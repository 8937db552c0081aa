"""``bcz eval``: closed-loop evaluation, success per task with std and Wilson interval (chapters 4 and 7; paper §6).

Loads a checkpoint (default: the shipped policy,
:func:`bcz_lib.evaluate.default_checkpoint`), picks the conditioning it was
trained with unless told otherwise (task vectors for video, a reworded command
for ``--paraphrase``, :mod:`bcz_lib.zeroshot`), runs
:func:`bcz_lib.evaluate.evaluate_policy`, prints the table, and with ``--out``
writes the full result, stamped with its provenance (:func:`bcz_lib.runs.stamp`)
and naming no machine paths. Exit status 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bcz_lib import runs
from bcz_lib.conditioning import CONDITIONINGS, TaskVectors, infer_conditioning
from bcz_lib.evaluate import (DEFAULT_CHECKPOINT, GRIPPER_MODES, default_checkpoint, evaluate_on_ray, evaluate_policy,
                              run_train_config)
from bcz_lib.pool import add_backend_arguments
from bcz_lib.tasks import Task, get_task, heldout_tasks, train_tasks


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz eval``."""
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help=f"policy .safetensors (default: the shipped data/{DEFAULT_CHECKPOINT})")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--tasks", nargs="+", metavar="SENTENCE", help="task sentences (see `bcz tasks`)")
    which.add_argument("--family", choices=("21-task", "79-task"), help="every task of a training family (the default: 21-task)")
    which.add_argument("--heldout", action="store_true", help="the 28 held-out tasks (table:holdouttasks)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per task (default 10)")
    parser.add_argument("--distractors", default="1", help="1, 4-5, or an int 0-5 (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--conditioning", choices=CONDITIONINGS, default=None,
                        help="default: what the checkpoint was trained with (video needs --task-vectors)")
    parser.add_argument("--task-vectors", type=Path, default=None,
                        help="video conditioning: task vectors of `bcz train-video vectors` (ch 6)")
    parser.add_argument("--paraphrase", choices=("close", "far"), default=None,
                        help="held-out tasks, language: the policy reads a reworded command (ch 7, "
                             "bcz_lib.zeroshot.PARAPHRASES) while the scene and success detector are the task's")
    parser.add_argument("--scene-seed", type=int, default=None,
                        help="every episode in this env seed's object layout (App. B's fixed-scene check)")
    parser.add_argument("--n-envs", type=int, default=4, help="environments batched into one forward pass")
    add_backend_arguments(parser)
    parser.add_argument("--workers", type=int, default=None,
                        help="--backend ray without --address: the local Ray instance's CPUs (default: all)")
    parser.add_argument("--gripper", choices=GRIPPER_MODES, default="probability",
                        help="execute the predicted closure as is (probability) or thresholded at 0.5 (binary)")
    parser.add_argument("--ensemble", type=int, default=None,
                        help="temporal ensembling: execute the mean of what the last K predicted trajectories say "
                             "about each step (default: the checkpoint's deployment setting, else 1: step 0 alone, "
                             "the paper's rule; chapter 4)")
    parser.add_argument("--image-size", type=int, default=None, help="camera image side (default: the policy's)")
    parser.add_argument("--max-steps", type=int, default=None, help="override the per-skill step limit")
    parser.add_argument("--record", type=int, default=0, help="episodes per task to record (filmstrip + meshcat)")
    parser.add_argument("--record-dir", type=Path, default=Path("build/eval"), help="where recordings go")
    parser.add_argument("--out", type=Path, default=None, help="write the full result (JSON) here")
    parser.add_argument("--json", action="store_true",
                        help='last line: one JSON object {sentence: {"success", "std", "episodes"}}')
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _selected_tasks(args: argparse.Namespace) -> list[Task]:
    if getattr(args, "tasks", None):
        return [get_task(s) for s in args.tasks]  # UnknownTaskError before any work
    if getattr(args, "heldout", False):
        return list(heldout_tasks())
    return list(train_tasks(getattr(args, "family", None) or "21-task"))


def main(args: argparse.Namespace) -> int:
    """``bcz eval``: evaluate a checkpoint, print the table (and JSON), write the result file."""
    from bcz_lib.sim.env import parse_distractors

    tasks = _selected_tasks(args)
    distractors: int | str = int(args.distractors) if str(args.distractors).isdigit() else args.distractors
    try:
        parse_distractors(distractors)
    except ValueError as err:
        print(f"bcz eval: error: {err}", file=sys.stderr)
        return 2
    checkpoint = args.checkpoint if args.checkpoint is not None else default_checkpoint()

    from bcz_lib.policy import CheckpointError, deployed_ensemble, load_policy, set_threads

    try:
        loaded = load_policy(checkpoint)
        ensemble = deployed_ensemble(loaded.extra) if args.ensemble is None else int(args.ensemble)
    except CheckpointError as err:
        print(f"bcz eval: error: {err}", file=sys.stderr)
        return 2
    set_threads()
    if args.ensemble is None and ensemble > 1:
        print(f"temporal ensemble of {ensemble}: {checkpoint}'s deployment setting (--ensemble 1 for step 0 alone)")
    conditioning = args.conditioning or infer_conditioning(loaded.config, loaded.extra)
    embeddings = None
    if args.task_vectors is not None:
        if not args.task_vectors.exists():
            print(f"bcz eval: error: no task vectors file {str(args.task_vectors)!r}; make it with "
                  f"`bcz train-video vectors`", file=sys.stderr)
            return 2
        embeddings, conditioning = TaskVectors.load(args.task_vectors), "video"
    if args.paraphrase is not None:
        from bcz_lib.language import SentenceEncoder
        from bcz_lib.zeroshot import PARAPHRASES, paraphrase_embeddings

        unknown = [t for t in tasks if (t if isinstance(t, str) else t.sentence) not in PARAPHRASES]
        if conditioning != "language" or unknown:
            print("bcz eval: error: --paraphrase needs a language-conditioned policy and held-out tasks "
                  f"(use --heldout); {len(unknown)} selected tasks have no paraphrase", file=sys.stderr)
            return 2
        embeddings = paraphrase_embeddings(SentenceEncoder(), ("close", "far").index(args.paraphrase), tasks)
    try:
        kw = dict(episodes=args.episodes, distractors=distractors, seed=args.seed, conditioning=conditioning,
                  embeddings=embeddings, image_size=args.image_size, n_envs=args.n_envs, record=args.record,
                  max_steps=args.max_steps, progress=not args.no_progress, gripper=args.gripper,
                  scene_seed=args.scene_seed, ensemble=ensemble)
        if args.backend == "ray":  # one Ray task per task sentence, the same episodes
            result = evaluate_on_ray(checkpoint, tasks, address=args.address, workers=args.workers, **kw)
        else:
            result = evaluate_policy(loaded.policy, tasks, **kw)
    except ValueError as err:  # e.g. one-hot conditioning on held-out tasks, wrong embedding size
        print(f"bcz eval: error: {err}", file=sys.stderr)
        return 2
    print(result.table())
    print(f"\n{result.env_steps} env steps in {result.wall_time_s:.1f} s ({result.steps_per_s:.0f} steps/s, "
          f"{args.n_envs} envs); checkpoint {checkpoint}")
    for rec in result.recordings:
        for path in rec.write(args.record_dir):
            print(path)
    if args.out is not None:
        doc = {**result.to_dict(), "checkpoint": str(checkpoint), "seed": int(args.seed)}
        doc["config"]["checkpoint_extra"] = loaded.extra
        doc["config"]["train_config"] = run_train_config(checkpoint)
        if args.paraphrase is not None:
            from bcz_lib.zeroshot import PARAPHRASES

            which = ("close", "far").index(args.paraphrase)
            doc["paraphrase"] = {"which": args.paraphrase,
                                 "commands": {t.sentence: PARAPHRASES[t.sentence][which] for t in tasks}}
        runs.write_json(args.out, runs.repo_relative(runs.stamp(doc)))  # result files name no machine paths
        print(f"wrote {args.out}")
    if args.json:
        print(json.dumps(result.summary()))
    return 0
