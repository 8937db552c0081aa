"""``bcz reproduce``: regenerate what ``data/`` ships, stage by stage (chapters 4 and 7).

``--list`` prints the stages of :data:`bcz_lib.reproduce.STAGES` in the order
their inputs and outputs imply (:func:`bcz_lib.pipeline.order`), whether each
is done and what it writes; ``--list --json`` prints the whole graph
(:func:`bcz_lib.pipeline.graph`). Otherwise :func:`run_stage` runs every stage
not done (or those named with ``--stage``), in that order, each ``bcz`` command
line of a stage in this process, resuming an interrupted ``bcz train`` run. A
stage whose inputs will be missing is refused before anything runs, naming the
stage that makes them (:func:`bcz_lib.pipeline.blocked`).
"""

from __future__ import annotations

import argparse
import json
import shlex

from bcz_lib import commands
from bcz_lib.pipeline import blocked, graph, order, out_folder
from bcz_lib.reproduce import STAGES, Stage, done
from bcz_lib.runs import repo_root


def run_stage(stage: Stage, *, force: bool = False) -> bool:
    """Run ``stage`` unless its outputs exist (or ``force``); True if it ran. Refused if an input is missing."""
    if done(stage) and not force:
        print(f"[{stage.name}] done already: {', '.join(stage.outputs)}")
        return False
    problems = blocked([stage], STAGES)
    if problems:
        raise SystemExit("\n".join(problems))
    for argv in stage.commands():
        if argv[0] == "train":
            run_dir = out_folder(argv)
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
    parser.add_argument("--json", action="store_true",
                        help="with --list: print the graph as JSON (every stage's commands, inputs and outputs)")
    parser.add_argument("--stage", action="append", choices=[s.name for s in STAGES],
                        help="run only this stage (repeatable); default: every stage not done")
    parser.add_argument("--force", action="store_true", help="rerun the chosen stages even if their outputs exist")


def main(args: argparse.Namespace) -> int:
    """``bcz reproduce``: list or run stages."""
    if args.json and not args.list:
        raise SystemExit("bcz reproduce: --json goes with --list")
    if args.list and args.json:
        print(json.dumps(graph(STAGES), indent=1))
        return 0
    if args.list:
        for stage in order(STAGES):
            mark = "done" if done(stage) else "todo"
            print(f"{stage.name:<20} [{mark}] ~{stage.minutes} min  {stage.describe}")
            for path in stage.outputs:
                print(f"{'':<20}   writes {path}")
        return 0
    chosen = [s for s in order(STAGES) if not args.stage or s.name in args.stage]
    problems = blocked([s for s in chosen if args.force or not done(s)], STAGES)
    if problems:
        raise SystemExit("bcz reproduce: refused, nothing was run:\n" + "\n".join(problems))
    for stage in chosen:
        run_stage(stage, force=args.force)
    return 0
