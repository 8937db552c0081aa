"""The shipped recipe that every later stage builds on: the 21- and 100-task policies (chapters 4, 7).

``bcz reproduce`` (:mod:`bcz_lib.reproduce`) regenerates ``data/`` from command
lines. Most of them start from the same recipe, written here once: where the
runs go (:data:`RUNS`), the demonstrations of the 21-task family and of all 100
training tasks, the ``bcz train`` command line of a policy
(:func:`train_argv`: balanced batches, a cosine schedule with warm-up, the
steps of its family) and where its run folder and its shipped checkpoint are,
the export of a finished run into ``data/`` (:func:`export_checkpoint`,
:func:`ship`), and the catalog a collection leaves (:func:`catalog_file`).
Chapter 5's HG-DAgger stages (:mod:`bcz_lib.reproduce_dagger`) and chapter 6's
video stages (:mod:`bcz_lib.reproduce_video`) read them too.
"""

from __future__ import annotations

import json
import shlex
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bcz_lib.pipeline import out_folder
from bcz_lib.runs import data_dir, repo_root

RUNS = "runs"
DEMOS_21 = f"{RUNS}/demos21x80"
DEMOS_PER_TASK_21 = 80
TRAIN_STEPS_21 = 12000
WARMUP_STEPS_21 = 500
DEMOS_100 = f"{RUNS}/demos100"
TRAIN_STEPS_100 = 20000
ONE_TASK = "place the bottle in the ceramic bowl"
DEMOS_21_MOST = f"{RUNS}/demos21x400"  # attempt 8: twice attempt 7's demos, continuing attempt 7's policy
DEMOS_21_DART = f"{RUNS}/demos21_dart"  # DART demonstrations of the 21 tasks, oracle-labelled (bcz collect --expert oracle)
DART_PER_TASK_21 = 40  # App. B's single-task check's 40, per task


def label_flags(fixed_n: int | None) -> tuple[str, ...]:
    """``bcz train``'s label flags: adaptive (none), or fixed ``N = fixed_n`` (chapter 3's ablation)."""
    return ("--labels", "fixed", "--n", str(fixed_n)) if fixed_n else ()


def train_argv(conditioning: str, chapter: int = 4, fixed_n: int | None = None,
                out: str | None = None, *, demos: str = DEMOS_21, steps: int = TRAIN_STEPS_21) -> tuple[str, ...]:
    """Chapter 4: the 21-task family; chapter 7: all 100 training tasks of ``runs/demos100``.

    ``fixed_n``: chapter 3's label ablation, the same 21-task recipe with fixed-N labels; ``out``: another run
    folder than :func:`run_dir`'s (the ablation's adaptive arm, retrained beside the shipped policy);
    ``demos``, ``steps``: chapter 4's attempt 7, the same recipe on more demonstrations for longer.
    """
    which = (("--catalog", f"{DEMOS_100}/catalog.sqlite") if chapter == 7 else
             ("--catalog", f"{demos}/catalog.sqlite", "--family", "21-task"))
    steps = TRAIN_STEPS_100 if chapter == 7 else steps
    labels = label_flags(fixed_n)
    return ("train", *which, "--conditioning", conditioning, *labels, "--balanced", "--steps", str(steps),
            "--lr-schedule", "cosine", "--warmup-steps", str(WARMUP_STEPS_21), "--val-every", "1000",
            "--checkpoint-every", "500", "--threads", "1", "--seed", "0",
            "--out", out or run_dir(conditioning, chapter, fixed_n), "--no-progress")


def run_dir(conditioning: str, chapter: int, fixed_n: int | None = None) -> str:
    return f"{RUNS}/ch{chapter}_{conditioning}" + (f"_n{fixed_n}" if fixed_n else "")


def dart_run(conditioning: str) -> str:
    """The run folder of the 21-task recipe trained on :data:`DEMOS_21_DART` (``train-21-<conditioning>-dart``)."""
    return f"{RUNS}/ch4_{conditioning}_dart"


def shipped_checkpoint(conditioning: str, chapter: int = 4) -> str:
    """The repo path of a shipped policy: ``data/checkpoints/policy[100]_<conditioning>.safetensors``."""
    return f"data/checkpoints/policy{'' if chapter == 4 else '100'}_{conditioning}.safetensors"


def attempt8_checkpoint(conditioning: str) -> str:
    """Chapter 4's best policy, attempt 8, as shipped: ``data/checkpoints/policy_<conditioning>_400demos.safetensors``.

    Chapter 4's first shipped policies (attempt 3, :func:`shipped_checkpoint`) stay beside it: chapters 3, 5
    and 7 start from them or compare with them.
    """
    return f"data/checkpoints/policy_{conditioning}_400demos.safetensors"


def export_checkpoint(source: str | Path, dest: str | Path, command: str | None,
                      deploy: dict[str, Any] | None = None) -> Path:
    """Copy a finished run's policy into ``data/`` as fp16, recording the command and run facts.

    ``source``: a run folder (its ``policy.safetensors`` and ``run.json``) or a policy file.
    ``command``: what made it (``None``: keep the one the policy already records, for a
    shipped checkpoint re-exported). ``deploy``: how the policy is run (``{"ensemble": 10}``),
    read back by :func:`bcz_lib.policy.deployed_ensemble` so ``bcz eval`` runs it that way by default.
    """
    from bcz_lib.policy import load_policy, save_policy

    source = Path(source)
    run_dir = source.parent if source.suffix == ".safetensors" else source
    loaded = load_policy(source if source.suffix == ".safetensors" else source / "policy.safetensors")
    run = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").exists() else {}
    extra = {**loaded.extra, "command": loaded.extra.get("command") if command is None else command,
             "commit": run.get("commit", loaded.extra.get("commit")), "wall_s": run.get("wall_s", loaded.extra.get("wall_s")),
             "dataset": run.get("dataset", loaded.extra.get("dataset")),
             **({"deploy": dict(deploy)} if deploy else {})}
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    return save_policy(dest, loaded.policy, loaded.config, extra, half=True)


def ship(train_argv: Callable[[], tuple[str, ...]], dest: str) -> Callable[[], None]:
    """A stage's ``after``: export the run that ``train_argv()`` writes (its ``--out``) to ``dest`` in ``data/``."""
    def run() -> None:
        argv = train_argv()
        export_checkpoint(repo_root() / out_folder(argv), data_dir() / Path(dest).relative_to("data"),
                          "bcz " + shlex.join(argv))

    return run


def catalog_file(folder: str) -> str:
    """The catalog of a collection folder (what ``--catalog`` reads)."""
    return f"{folder}/catalog.sqlite"


__all__ = ["DART_PER_TASK_21", "DEMOS_100", "DEMOS_21", "DEMOS_21_DART", "DEMOS_21_MOST", "DEMOS_PER_TASK_21",
           "ONE_TASK", "RUNS", "TRAIN_STEPS_100", "TRAIN_STEPS_21", "WARMUP_STEPS_21", "attempt8_checkpoint",
           "catalog_file", "dart_run", "export_checkpoint", "label_flags", "run_dir", "ship", "shipped_checkpoint",
           "train_argv"]
