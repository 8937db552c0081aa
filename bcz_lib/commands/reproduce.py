"""``bcz reproduce``: regenerate what ``data/`` ships, stage by stage (chapters 4 and 7).

``--list`` prints the stages of :data:`bcz_lib.reproduce.STAGES`, whether each
is done and what it writes; otherwise :func:`run_stage` runs every stage not
done (or those named with ``--stage``), each ``bcz`` command line of a stage in
this process, resuming an interrupted ``bcz train`` run.
"""

from __future__ import annotations

import argparse
import shlex

from bcz_lib import commands
from bcz_lib.reproduce import STAGES, Stage, done
from bcz_lib.runs import repo_root


def run_stage(stage: Stage, *, force: bool = False) -> bool:
    """Run ``stage`` unless its outputs exist (or ``force``); True if it ran."""
    if done(stage) and not force:
        print(f"[{stage.name}] done already: {', '.join(stage.outputs)}")
        return False
    for argv in stage.commands():
        if argv[0] == "train":
            run_dir = argv[argv.index("--out") + 1]
            if (repo_root() / run_dir / "policy.safetensors").exists():
                print(f"[{stage.name}] {run_dir} finished already")
                continue
            if (repo_root() / run_dir / "checkpoint.json").exists():
                argv = ("train", "--resume", run_dir)  # an interrupted run continues
        print(f"[{stage.name}] bcz {shlex.join(argv)}")
        status = commands.main(list(argv))
        if status:
            raise SystemExit(f"[{stage.name}] failed with exit status {status}; rerun `bcz reproduce --stage {stage.name}`")
    if stage.after is not None:
        stage.after()
    return True


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz reproduce``."""
    parser.add_argument("--list", action="store_true", help="list the stages, their outputs and whether they are done")
    parser.add_argument("--stage", action="append", choices=[s.name for s in STAGES],
                        help="run only this stage (repeatable); default: every stage not done")
    parser.add_argument("--force", action="store_true", help="rerun the chosen stages even if their outputs exist")


def main(args: argparse.Namespace) -> int:
    """``bcz reproduce``: list or run stages."""
    if args.list:
        for stage in STAGES:
            mark = "done" if done(stage) else "todo"
            print(f"{stage.name:<20} [{mark}] ~{stage.minutes} min  {stage.describe}")
            for path in stage.outputs:
                print(f"{'':<20}   writes {path}")
        return 0
    chosen = [s for s in STAGES if not args.stage or s.name in args.stage]
    for stage in chosen:
        run_stage(stage, force=args.force)
    return 0
