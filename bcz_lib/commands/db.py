"""``bcz db``: query, relabel, undo and check the episode catalog (chapter 2; paper App. G).

Sub-commands over :class:`bcz_lib.catalog.Catalog`: ``query`` (one read-only
SQL statement, printed as a table or ``--json``), ``relabel ID --success 0|1``
(undoable), ``undo`` (the most recent edit) and ``check`` (catalog and episode
files agree; exit status 1 when they do not).
"""

from __future__ import annotations

import argparse
import sqlite3
import sys

from bcz_lib.catalog import DEFAULT_NAME, Catalog, ReadOnlyQueryError


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz db`` (sub-commands query, relabel, undo, check)."""
    parser.add_argument("--catalog", default="data/demos",
                        help=f"catalog file, or the dataset directory holding {DEFAULT_NAME} (default data/demos)")
    sub = parser.add_subparsers(dest="db_command", metavar="<action>")
    q = sub.add_parser("query", help="run one read-only SQL statement and print a table")
    q.add_argument("sql", help='e.g. "SELECT task, AVG(success), COUNT(*) FROM episodes GROUP BY task"')
    q.add_argument("--json", action="store_true", help="print the rows as one JSON list of objects")
    r = sub.add_parser("relabel", help="re-annotate an episode's success label (App. G), undoable")
    r.add_argument("id", type=int, help="episode id")
    r.add_argument("--success", type=int, choices=(0, 1), required=True)
    sub.add_parser("undo", help="revert the most recent relabel / edit")
    sub.add_parser("check", help="verify that catalog and episode files agree (exit 1 on problems)")


def main(args: argparse.Namespace) -> int:
    """``bcz db``: query / relabel / undo / check the episode catalog."""
    action = getattr(args, "db_command", None)
    if action is None:
        print("usage: bcz db [--catalog PATH] {query,relabel,undo,check} ...", file=sys.stderr)
        return 2
    try:
        cat = Catalog(args.catalog, create=False)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    with cat:
        if action == "query":
            try:
                rows = cat.query(args.sql)
            except ReadOnlyQueryError as e:
                print(f"refused: {e}", file=sys.stderr)
                return 2
            except sqlite3.Error as e:
                print(f"SQL error: {e}", file=sys.stderr)
                return 2
            if args.json:
                import json

                print(json.dumps(rows.dicts()))
            else:
                print(rows.table())
            return 0
        if action == "relabel":
            try:
                before = cat.get(args.id)["success"]
                edit_id = cat.relabel(args.id, args.success)
            except KeyError as e:
                print(f"error: {e.args[0]}", file=sys.stderr)
                return 2
            print(f"episode {args.id}: success {before} -> {args.success} (edit {edit_id}; `bcz db undo` reverts it)")
            return 0
        if action == "undo":
            done = cat.undo_last_edit()
            if done is None:
                print("nothing to undo")
            else:
                print(f"undid edit {done['edit_id']}: episode {done['episode_id']} {done['field']} "
                      f"{done['was']!r} -> {done['restored']!r}")
            return 0
        report = cat.check()
        print(report)
        return 0 if report.ok else 1
