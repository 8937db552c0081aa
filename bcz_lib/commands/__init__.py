"""The ``bcz`` command line: one module per subcommand (every chapter's CLI lives behind this one entry).

``bcz NAME`` is the module ``bcz_lib.commands.NAME`` (a hyphen in ``NAME`` read
as an underscore: ``bcz train-video`` is :mod:`bcz_lib.commands.train_video`).
Each defines two functions, ``arguments(parser)`` (its options) and
``main(args) -> int`` (its exit status), and holds only the parsing and the
printing: what a command runs lives in the topic modules it imports (the
paper's logic), and no topic module imports a command. A command's module is
imported only when it runs, so ``bcz --help`` stays fast.

``python -m bcz_lib.commands ...`` is ``bcz ...`` without the console script.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from bcz_lib.runs import invocation

#: (subcommand, module, one-line help), in chapter order.
COMMANDS: list[tuple[str, str, str]] = [
    ("info", "bcz_lib.commands.info", "version, mode, and a check that offscreen rendering works (ch 0)"),
    ("tasks", "bcz_lib.commands.tasks", "list the 100 training and 28 held-out task sentences (ch 1)"),
    ("view", "bcz_lib.commands.view", "write a task's camera views and a meshcat page (ch 1)"),
    ("bench", "bcz_lib.commands.bench",
     "benchmarks that print figures: env, stability, experts, collect, loader, train, infer"),
    ("collect", "bcz_lib.commands.collect", "collect expert demonstrations, resumable and parallel (ch 2)"),
    ("db", "bcz_lib.commands.db", "query, relabel, undo and check the episode catalog (ch 2)"),
    ("browse", "bcz_lib.commands.browse",
     "the episode browser: SQL search, watch and re-annotate episodes in a web page (ch 2)"),
    ("export", "bcz_lib.commands.export",
     "write a collection as a LeRobot dataset: `bcz export lerobot` (needs the lerobot extra) (ch 2)"),
    ("human-videos", "bcz_lib.commands.human_videos",
     "record human videos: a floating hand, 5x faster, many viewpoints (ch 6)"),
    ("train-video", "bcz_lib.commands.train_video",
     "video encoder (ch 6): train it, compute task vectors, measure video accuracy"),
    ("train", "bcz_lib.commands.train", "train the FiLM ResNet-18 policy; resumable (`--resume RUN_DIR`) (ch 4)"),
    ("eval", "bcz_lib.commands.eval",
     "closed-loop evaluation: success per task with std and Wilson interval (ch 4, 7)"),
    ("dagger", "bcz_lib.commands.dagger",
     "shared autonomy and HG-DAgger: the policy drives, a supervisor takes over, retrain (ch 5)"),
    ("reproduce", "bcz_lib.commands.reproduce",
     "regenerate data/ stage by stage: demos, training, evaluation (--list)"),
]


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; only ``command``'s module is imported (for its options), so
    ``bcz --help`` does not pay for torch."""
    parser = argparse.ArgumentParser(
        prog="bcz",
        description="BC-Z in simulation: the book's command line. "
        "Run `bcz <command> --help` for a command's options.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="<command>")
    for name, module, help_text in COMMANDS:
        sub = subparsers.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(_module=module)
        if name == command:
            importlib.import_module(module).arguments(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bcz`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command)
    args = parser.parse_args(argv)
    args._argv = argv  # the command line as given, for the result files' provenance (bcz_lib.runs.command_line)
    if not getattr(args, "_module", None):
        parser.print_help()
        return 0
    from bcz_lib.artifacts import MissingArtifactError
    from bcz_lib.catalog import NotACatalogError
    from bcz_lib.tasks import UnknownTaskError

    try:
        with invocation(argv):  # what bcz_lib.runs.stamp records as the command
            return int(importlib.import_module(args._module).main(args) or 0)
    except BrokenPipeError:  # `bcz tasks | head`: the reader has seen enough
        sys.stderr.close()
        return 0
    except (UnknownTaskError, MissingArtifactError, NotACatalogError) as error:  # bad input: say what and how to fix it
        print(f"bcz {args.command}: error: {error.args[0] if error.args else error}", file=sys.stderr)
        return 2
