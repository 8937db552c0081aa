"""``bcz info``: version, mode, and a check that offscreen rendering works (chapter 0).

Prints :func:`bcz_lib.info.describe` and the result of
:func:`bcz_lib.info.check_offscreen_rendering`; exit status 1 when the frame
comes out blank.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict

from bcz_lib.info import check_offscreen_rendering, describe


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz info``."""
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def main(args: argparse.Namespace) -> int:
    """``bcz info``: print the facts and the rendering check; exit 1 if rendering fails."""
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
