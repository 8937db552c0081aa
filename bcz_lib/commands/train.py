"""``bcz train`` and ``bcz bench loader``: train the FiLM policy; time its input pipeline (chapter 4; §5.3, App. D).

1. ``bcz train`` -- a :class:`~bcz_lib.train.TrainConfig` from ``--config
   FILE`` and the flags (flags win), then :func:`~bcz_lib.train.train`; or
   ``--resume RUN_DIR`` (:func:`~bcz_lib.train.resume`, which takes only the
   fields of :data:`~bcz_lib.train.RESUMABLE_OVERRIDES` from the flags). Exit
   status 2 on bad arguments or missing data, 130 when interrupted (a
   checkpoint is saved).
2. ``bcz bench loader`` (:func:`bench_loader`, chapter 3) -- samples/s of the
   training-set input pipeline of :mod:`bcz_lib.dataset` and train steps fed
   by it, against the same model on synthetic tensors (target >= 0.9).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import torch

from bcz_lib.conditioning import CONDITIONINGS
from bcz_lib.batches import Loader
from bcz_lib.dataset import DatasetError, TrainingSet
from bcz_lib.distributed import DEVICES
from bcz_lib.modes import IMAGE_SIZE
from bcz_lib.train import LR_SCHEDULES, RESUMABLE_OVERRIDES, TrainConfig, TrainError, resume, train

#: The side the loader bench's stand-in episodes are rendered at: larger than the policy's input, so every
#: batch pays the downsample and crop of its augmentation.
BENCH_RENDER_SIZE = 96


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz train`` (flags override ``--config``; ``--resume`` continues a run)."""
    d = TrainConfig()
    parser.add_argument("--config", default=None, help="JSON file with any TrainConfig fields (flags override it)")
    parser.add_argument("--resume", metavar="RUN_DIR", default=None, help="continue the run in RUN_DIR")
    parser.add_argument("--catalog", default=None, help=f"catalog .sqlite or its dir (default {d.catalog})")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--tasks", nargs="+", metavar="SENTENCE", default=None, help="task sentences")
    which.add_argument("--family", choices=("21-task", "79-task"), default=None, help="a task family")
    parser.add_argument("--conditioning", choices=CONDITIONINGS, default=None,
                        help=f"task embedding (default {d.conditioning}; video needs --task-vectors)")
    parser.add_argument("--task-vectors", default=None, help="task vectors file of `bcz train-video vectors` (ch 6)")
    parser.add_argument("--init-from", default=None, help="start from this policy checkpoint's weights (ch 5)")
    parser.add_argument("--labels", choices=("adaptive", "fixed"), default=None, help="adaptive (App. C) or fixed N")
    parser.add_argument("--n", type=int, default=None, help="N of --labels fixed (default 1)")
    parser.add_argument("--episodes-per-task", type=int, default=None,
                        help="train on only the first N episodes of each task (default: all)")
    parser.add_argument("--include-failures", action="store_true", help="train on failed episodes too")
    parser.add_argument("--failed-takeovers", action="store_true",
                        help="train on the take-overs of failed HG-DAgger episodes too, as `bcz dagger "
                             "--failed-takeovers` does (ch 5)")
    parser.add_argument("--balanced", action="store_true", default=None, help="task-balanced sampling")
    parser.add_argument("--takeover-share", type=float, default=None,
                        help="draw this share of every batch from HG-DAgger take-over states (ch 5; default: none)")
    for name, typ, help_text in (("width", int, "policy base channels"), ("image-size", int, "policy input pixels"),
                                 ("batch-size", int, "states per batch"), ("steps", int, "training steps"),
                                 ("lr", float, "Adam (peak) learning rate"), ("seed", int, "seed of everything"),
                                 ("warmup-steps", int, "linear warm-up steps of --lr-schedule cosine"),
                                 ("min-lr-fraction", float, "final rate of the cosine schedule, as a fraction of lr"),
                                 ("val-every", int, "validation loss every N steps (0 = never)"),
                                 ("val-fraction", float, "fraction of episodes per task for validation"),
                                 ("checkpoint-every", int, "checkpoint every N steps (0 = at the end)"),
                                 ("embedding-noise", float, "std of the noise on the task embedding"),
                                 ("threads", int, "torch threads"), ("prefetch", int, "batches prefetched")):
        default = getattr(d, name.replace("-", "_"))
        parser.add_argument(f"--{name}", type=typ, default=None, help=f"{help_text} (default {default})")
    parser.add_argument("--lr-schedule", choices=LR_SCHEDULES, default=None,
                        help=f"learning-rate schedule (default {d.lr_schedule})")
    parser.add_argument("--device", choices=DEVICES, default=None,
                        help="cpu (default) or cuda; under torchrun --nproc_per_node N each process trains on "
                             "1/N of every batch (bcz_lib.distributed)")
    parser.add_argument("--out", default=None, help="run folder (default runs/train-<time>)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object (last line)")


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    names = ("catalog", "tasks", "family", "conditioning", "labels", "n", "episodes_per_task", "balanced",
             "takeover_share", "width",
             "image_size", "batch_size", "steps", "lr", "lr_schedule", "warmup_steps", "min_lr_fraction", "seed",
             "val_every", "val_fraction", "checkpoint_every", "embedding_noise", "task_vectors", "init_from",
             "threads", "prefetch", "out", "device")
    out = {k: getattr(args, k) for k in names if getattr(args, k, None) is not None}
    if args.include_failures:
        out["success"] = None
    if args.failed_takeovers:
        out["failed_kinds"] = ["hgdagger"]
    if args.no_progress:
        out["progress"] = False
    return out


def main(args: argparse.Namespace) -> int:
    """``bcz train``: exit 2 on bad arguments or missing data (the message says which command makes it)."""
    over = _overrides(args)
    try:
        if args.resume:
            res = resume(args.resume, **{k: v for k, v in over.items() if k in RESUMABLE_OVERRIDES})
            ignored = sorted(k for k in over if k not in RESUMABLE_OVERRIDES)
            if ignored:
                print(f"note: {ignored} are taken from the run's config.json when resuming", file=sys.stderr)
        else:
            config = (TrainConfig.from_file(args.config, **over) if args.config else TrainConfig(**over))
            res = train(config)
    except (DatasetError, TrainError, ValueError) as e:
        print(f"bcz train: error: {e}", file=sys.stderr)
        return 2
    if res.interrupted:
        return 130
    if int(os.environ.get("RANK", "0")) != 0:  # torchrun: process 0 reports for all
        return 0
    val = "n/a" if res.val_loss is None else f"{res.val_loss:.4f}"
    print(f"trained {res.step}/{res.steps} steps in {res.run_dir} ({res.samples_per_s:.1f} samples/s this "
          f"session): last loss {res.losses[-1] if res.losses else float('nan'):.4f}, validation loss {val}")
    print(f"policy: {res.policy_path}")
    if args.json:
        print(json.dumps({"run_dir": str(res.run_dir), "step": res.step, "loss": res.losses[-1] if res.losses else None,
                          "val_loss": res.val_loss, "policy": str(res.policy_path), "wall_s": res.wall_s,
                          "samples_per_s": round(res.samples_per_s, 2)}))
    return 0


# --------------------------------------------------------------------------- `bcz bench loader`
BENCH_TASKS = ("pick up the ceramic cup", "knock the bottle over", "place the pepper in the ceramic bowl")


def _bench_catalog(directory: str, image_size: int, episodes_per_task: int, max_steps: int) -> str:
    from bcz_lib.collect import collect

    collect(list(BENCH_TASKS), episodes_per_task, directory, expert="stand-in", image_size=image_size,
            max_steps=max_steps, progress=False, seed=0)
    return directory


def bench_loader(catalog: str | None = None, *, width: int = 32, image_size: int = IMAGE_SIZE, batch: int = 32,
                 steps: int = 10, rounds: int = 3, render_size: int = BENCH_RENDER_SIZE, prefetch: int = 2,
                 threads: int | None = None, conditioning: str = "onehot",
                 include_failures: bool = False) -> dict[str, Any]:
    """Samples/s of the full input pipeline and of training fed by it, against synthetic tensors (chapter 3).

    (a) train steps on :class:`Loader` batches (gather + augmentation +
    embedding noise, prefetched in a thread) vs (b)
    :func:`bcz_lib.throughput.synthetic_train_throughput` for the same model and
    batch; ``ratio_to_synthetic = a / b`` (target >= 0.9). (a) and (b) are
    alternated ``rounds`` times and the best of each kept, so a neighbour's load
    on a shared machine distorts the ratio less. Without ``catalog`` a small
    stand-in-expert dataset is collected in a temp dir (3 tasks x 4 episodes,
    40 steps each). Frames are stored at the augmentation's
    :attr:`~bcz_lib.augment.AugmentConfig.resize_to`, as ``bcz train`` stores them.
    """
    import tempfile

    from bcz_lib.conditioning import embedding_table
    from bcz_lib.policy import Policy, PolicyConfig, bc_loss, set_threads
    from bcz_lib.throughput import synthetic_train_throughput

    n_threads = set_threads(threads)
    with tempfile.TemporaryDirectory(prefix="bcz-bench-loader-") as tmp:
        t0 = time.perf_counter()
        source = catalog or _bench_catalog(tmp, render_size, 4, 40)
        collect_s = time.perf_counter() - t0
        augment = PolicyConfig(width=width, image_size=image_size).augment_config()
        # as `bcz train` does: frames stored at the size the augmentation crops from
        data = TrainingSet.from_catalog(source, success=None if catalog is None or include_failures else True,
                                        image_size=augment.resize_to)
    table = embedding_table(data.sentences, conditioning)
    config = PolicyConfig(width=width, image_size=image_size, embedding_dim=table.shape[1])

    def pipeline_rate(n: int) -> float:  # the loader alone, no model
        with Loader(data, table, batch, augment=augment, prefetch=0) as loader:
            next(loader)
            t = time.perf_counter()
            for _ in range(n):
                next(loader)
            return batch * n / (time.perf_counter() - t)

    def fed_rate() -> float:  # train steps fed by the loader
        torch.manual_seed(0)
        model = Policy(config).train()
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        with Loader(data, table, batch, augment=augment, prefetch=prefetch) as loader:
            def step() -> None:
                b = next(loader)
                opt.zero_grad(set_to_none=True)
                bc_loss(model(b.images, b.embedding), b.targets, b.mask)["loss"].backward()
                opt.step()
            for _ in range(2):
                step()
            t = time.perf_counter()
            for _ in range(steps):
                step()
            return batch * steps / (time.perf_counter() - t)

    pipeline = pipeline_rate(max(steps, 10))
    fed, synthetic = [], []
    for _ in range(max(1, rounds)):
        synthetic.append(synthetic_train_throughput(config, batch, steps))
        fed.append(fed_rate())
    ratio = max(fed) / max(synthetic)
    return {"width": width, "image_size": image_size, "batch": batch, "steps": steps, "rounds": rounds,
            "threads": n_threads, "prefetch": prefetch, "stored_image_size": int(data.images.shape[1]),
            "states": len(data), "episodes": data.num_episodes, "dataset_mb": round(data.nbytes / 2**20, 2),
            "catalog": catalog or f"(temp: {len(BENCH_TASKS)} tasks x 4 stand-in episodes, {render_size} px, "
                                  f"collected in {collect_s:.1f} s)",
            "pipeline_samples_per_s": round(pipeline, 1), "train_fed_samples_per_s": round(max(fed), 1),
            "synthetic_samples_per_s": round(max(synthetic), 1), "fed_rounds": [round(x, 1) for x in fed],
            "synthetic_rounds": [round(x, 1) for x in synthetic], "ratio_to_synthetic": round(ratio, 3),
            "target": 0.9, "meets_target": ratio >= 0.9}


def bench_arguments(p: Any) -> None:
    """Arguments of ``bcz bench loader``."""
    p.add_argument("--catalog", default=None, help="catalog (.sqlite or its dir) to load; default: a small temp "
                                                   "stand-in-expert dataset")
    p.add_argument("--include-failures", action="store_true", help="with --catalog: failed episodes too")
    p.add_argument("--width", type=int, default=32, help="policy base channels (default 32)")
    p.add_argument("--image-size", type=int, default=IMAGE_SIZE, help=f"policy input pixels (default {IMAGE_SIZE})")
    p.add_argument("--render-size", type=int, default=BENCH_RENDER_SIZE,
                   help=f"camera pixels of the temp dataset (default {BENCH_RENDER_SIZE})")
    p.add_argument("--batch", type=int, default=32, help="batch size (default 32)")
    p.add_argument("--steps", type=int, default=10, help="timed train steps per measurement (default 10)")
    p.add_argument("--rounds", type=int, default=3, help="alternations of fed / synthetic (default 3)")
    p.add_argument("--prefetch", type=int, default=2, help="batches prefetched in a thread (0 = none)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default $BCZ_TORCH_THREADS or 2)")


def bench_main(args: Any) -> dict[str, Any]:
    """Run ``bcz bench loader`` and print a summary (the caller prints the JSON line)."""
    res = bench_loader(args.catalog, width=args.width, image_size=args.image_size, batch=args.batch,
                       steps=args.steps, rounds=args.rounds, render_size=args.render_size, prefetch=args.prefetch,
                       threads=args.threads, include_failures=args.include_failures)
    print(f"dataset: {res['states']} states of {res['episodes']} episodes at {res['stored_image_size']} px "
          f"({res['dataset_mb']} MiB); {res['catalog']}")
    print(f"input pipeline alone (gather + augment + noise): {res['pipeline_samples_per_s']:.0f} samples/s")
    print(f"train step fed by the loader: {res['train_fed_samples_per_s']:.1f} samples/s; on synthetic tensors: "
          f"{res['synthetic_samples_per_s']:.1f} samples/s (width {res['width']}, {res['image_size']} px, batch "
          f"{res['batch']}, {res['threads']} threads)")
    print(f"ratio to synthetic: {res['ratio_to_synthetic']:.3f} (target >= 0.9)")
    return res
