"""``bcz export``: write a collection in another project's format -- ``bcz export lerobot`` (chapter 2; §4, App. B).

``bcz export lerobot --catalog DIR --out DIR`` runs
:func:`bcz_lib.lerobot_export.export_lerobot`: every episode of the catalog as
a LeRobot dataset (parquet frames, AV1 videos of the head camera, metadata with
each episode's task sentence, the 7-D actions and the success labels), which
``lerobot.datasets.lerobot_dataset.LeRobotDataset(REPO_ID, root=DIR)`` loads.
It needs the optional extra ``pip install -e ".[lerobot]"`` (Python >= 3.12).
Exit status 2, with what to do, on a missing or empty catalog, a bad episode,
an occupied ``--out`` (``--force`` replaces only an earlier export) or a
missing ``lerobot``; ``--out`` is left as it was.
"""

from __future__ import annotations

import argparse
import sys

from bcz_lib.catalog import DEFAULT_NAME


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz export`` (format ``lerobot``)."""
    sub = parser.add_subparsers(dest="export_format", metavar="<format>")
    lr = sub.add_parser("lerobot", help="a LeRobot dataset (needs the `lerobot` extra, Python >= 3.12)",
                        description="Write every episode of a catalog as a LeRobot dataset.")
    lr.add_argument("--catalog", default="data/demos",
                    help=f"catalog file, or the dataset directory holding {DEFAULT_NAME} (default data/demos)")
    lr.add_argument("--out", required=True, help="directory to write the LeRobot dataset to (created)")
    lr.add_argument("--repo-id", default=None,
                    help="the dataset's LeRobot repo id (default bcz/<name of --out>); nothing is uploaded")
    lr.add_argument("--force", action="store_true",
                    help="replace a LeRobot dataset already at --out (any other non-empty directory is refused)")


def main(args: argparse.Namespace) -> int:
    """``bcz export lerobot``: exit 0 when written, 2 on bad input or a missing ``lerobot``."""
    if getattr(args, "export_format", None) != "lerobot":
        print("usage: bcz export lerobot --catalog DIR --out DIR [--repo-id ID] [--force]", file=sys.stderr)
        return 2
    from bcz_lib.lerobot_export import ExportError, LeRobotUnavailableError, export_lerobot

    try:
        report = export_lerobot(args.catalog, args.out, repo_id=args.repo_id, force=args.force)
    except (ExportError, LeRobotUnavailableError) as e:
        print(f"bcz export lerobot: error: {e}", file=sys.stderr)
        return 2
    print(report)
    print(f"load it with: LeRobotDataset({report.repo_id!r}, root={str(report.out)!r})")
    return 0
