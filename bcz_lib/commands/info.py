"""``bcz info``: version, mode, and a check that offscreen rendering works (chapter 0).

Prints :func:`bcz_lib.info.describe` and the result of
:func:`bcz_lib.info.check_offscreen_rendering`; exit status 1 when the frame
comes out blank. ``bcz info --glance`` prints the book's results at a glance
instead (:mod:`bcz_lib.glance`), and with ``--write-readme`` redraws the README's copy.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict

from bcz_lib.info import check_offscreen_rendering, describe


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz info``."""
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    parser.add_argument("--glance", action="store_true",
                        help="print the results at a glance: each headline result beside the paper's, read from "
                             "data/results/")
    parser.add_argument("--write-readme", action="store_true",
                        help="with --glance: also redraw the README's table from the shipped results")


def main(args: argparse.Namespace) -> int:
    """``bcz info``: print the facts and the rendering check; exit 1 if rendering fails."""
    if args.glance:
        return _glance(args)
    check, _ = check_offscreen_rendering()
    facts = describe() | {f"render_{k}": str(v) for k, v in asdict(check).items()}
    for key, value in facts.items():
        print(f"{key:>22}: {value}")
    if args.json:
        print(json.dumps(facts))
    if not check.nonblank:
        print("Offscreen rendering produced a blank frame: see environment.md, 'Troubleshooting'.")
        return 1
    return 0


def _glance(args: argparse.Namespace) -> int:
    """``bcz info --glance [--write-readme]``: the results table, read from data/results/."""
    from bcz_lib.glance import glance_markdown, glance_rows, write_readme
    from bcz_lib.runs import repo_root

    rows = glance_rows()
    print(glance_markdown(rows))
    if args.write_readme:
        write_readme(repo_root() / "README.md")
        print("README.md: the results at a glance redrawn")
    if args.json:
        print(json.dumps(rows))
    return 0
