"""``bcz tasks``: the 100 training and 28 held-out task sentences as a table, or as JSON (chapter 1; paper §4, App. B).

The registry is :mod:`bcz_lib.tasks`; ``--json`` prints one object
``{"train": [...], "heldout": [...]}`` on the last line.
"""

from __future__ import annotations

import argparse
import json

from bcz_lib.tasks import FAMILIES, HELDOUT_TASKS, SKILLS, TRAIN_TASKS, Task, task_index


def _as_json(task: Task) -> dict[str, object]:
    return {
        "sentence": task.sentence,
        "family": task.family,
        "skill": task.skill,
        "objects": list(task.objects),
    }


def arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcz tasks``."""
    parser.add_argument(
        "--family",
        choices=FAMILIES,
        default=None,
        help="list only one family (default: all 128 tasks)",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help='print one JSON object {"train": [...], "heldout": [...]} as the last line',
    )


def main(args: argparse.Namespace) -> int:
    """``bcz tasks``: print the task registry as a table, or as JSON with ``--json``."""
    family = getattr(args, "family", None)
    train = [t for t in TRAIN_TASKS if family in (None, t.family)]
    heldout = [t for t in HELDOUT_TASKS if family in (None, t.family)]
    if getattr(args, "json", False):
        print(json.dumps({"train": [_as_json(t) for t in train], "heldout": [_as_json(t) for t in heldout]}))
        return 0
    rows = train + heldout
    width = max((len(t.sentence) for t in rows), default=8)
    skill_width = max(len(s) for s in SKILLS)
    header = f"{'#':>3}  {'sentence':<{width}}  {'family':<7}  {'skill':<{skill_width}}  objects -> target"
    print(header)
    print("-" * len(header))
    for task in rows:
        idx = str(task_index(task)) if task.family != "heldout" else "-"
        objects = ", ".join(task.objects) if task.objects else "(arm)"
        if task.target is not None:
            objects += f" -> {task.relation + ' ' if task.relation else ''}{task.target}"
        mark = " *" if task.eight_task else ""
        print(f"{idx:>3}  {task.sentence:<{width}}  {task.family:<7}  {task.skill:<{skill_width}}  {objects}{mark}")
    counts = {f: sum(t.family == f for t in rows) for f in FAMILIES}
    print(
        f"\n{len(rows)} tasks: {counts['21-task']} in the 21-task family, {counts['79-task']} in the "
        f"79-task family, {counts['heldout']} held out. * = 8-task subset (table:traintasks)."
    )
    return 0
