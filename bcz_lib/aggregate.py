"""The aggregated dataset of an HG-DAgger run: expert episodes plus the take-overs (chapter 5; paper §4, App. K).

HG-DAgger aggregates the supervisor's corrections with the existing data and
retrains on the whole (§4). ``bcz train --catalog`` reads one catalog, so an
HG-DAgger run owns a dataset directory ``<out>/dataset`` whose catalog holds
the expert episodes (:func:`prepare_dataset`: hard links to the source
catalog's files, or copies, under ``expert/``) and the HG-DAgger episodes
(under ``hgdagger/iter_kk/``, collected by :mod:`bcz_lib.shared_autonomy`).
The source catalog is never modified, so a later ``bcz train`` on it is
unchanged. Here too: the run's tasks (:func:`resolve_tasks`, ``--family
8-task`` being App. K's starred subset), the source catalog's collection
defaults, and the episode counts per kind (:func:`dataset_counts`).
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bcz_lib.runs import now, write_json

#: Where the run's own dataset (expert links + HG-DAgger episodes) lives, inside ``--out``.
DATASET_DIR = "dataset"
EXPERT_DIR = "expert"
DAGGER_DIR = "hgdagger"

#: ``--family 8-task``: the starred subset of table:traintasks (App. K).
FAMILIES: tuple[str, ...] = ("21-task", "79-task", "8-task")


class DaggerError(ValueError):
    """Arguments or data that cannot start (or resume) an HG-DAgger run; the message names the fix."""


def open_source_catalog(catalog: str | os.PathLike) -> Any:
    """The expert data's :class:`~bcz_lib.catalog.Catalog` (read), or :class:`DaggerError` naming the fix."""
    from bcz_lib.catalog import Catalog, NotACatalogError
    from bcz_lib.dataset import COLLECT_HINT

    try:
        cat = Catalog(catalog, create=False)
        cat.query("SELECT COUNT(*) FROM episodes")
    except FileNotFoundError as e:
        raise DaggerError(f"{e.args[0] if e.args else e}; {COLLECT_HINT}") from None
    except (sqlite3.DatabaseError, RuntimeError, NotACatalogError) as e:
        raise DaggerError(f"catalog {str(catalog)!r} is not a readable episode catalog ({e}). Check it with "
                          f"`bcz db --catalog {catalog} check`, or re-collect the demonstrations with `bcz collect "
                          f"--out DIR` and pass --catalog DIR") from None
    return cat


def resolve_tasks(tasks: Sequence[str] | None = None, family: str | None = None) -> list[str]:
    """Task sentences from ``tasks`` or a family (``"21-task"``, ``"79-task"``, ``"8-task"``); training tasks only."""
    from bcz_lib.dataset import resolve_tasks as training_tasks
    from bcz_lib.tasks import train_tasks

    if tasks and family:
        raise DaggerError("give --tasks or --family, not both")
    if family == "8-task":
        return [t.sentence for t in train_tasks("21-task") if t.eight_task]
    if family is not None:
        if family not in FAMILIES:
            raise DaggerError(f"family must be one of {FAMILIES}, got {family!r}")
        return [t.sentence for t in train_tasks(family)]  # type: ignore[arg-type]
    if not tasks:
        raise DaggerError("no tasks: pass --tasks SENTENCE ... or --family 21-task|79-task|8-task")
    return list(training_tasks(list(tasks)) or [])  # UnknownTaskError / HeldoutTaskError for bad sentences


def _link_or_copy(src: Path, dst: Path) -> None:
    """Hard-link ``src`` to ``dst`` (same file system), else copy it atomically."""
    if dst.exists():
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
        shutil.copyfile(src, tmp)
        os.replace(tmp, dst)


def prepare_dataset(source: str | os.PathLike, dest: str | os.PathLike, tasks: Sequence[str], *,
                    expert_episodes: int | None = None) -> dict[str, Any]:
    """The run's own dataset: ``dest/catalog.sqlite`` with the source's expert episodes of ``tasks``.

    ``expert_episodes``: at most this many per task (the first by id; the
    equal-data ablation's 50%); ``None`` = all. Files are hard-linked (no
    space used) or copied into ``dest/expert/``, re-annotated labels are
    carried over, and the source is never written. Idempotent: a finished
    dataset (``dest/dataset.json``) is reused, an interrupted one completed.
    """
    from bcz_lib.catalog import Catalog

    dest = Path(dest)
    marker = dest / "dataset.json"
    if marker.exists():
        return json.loads(marker.read_text())
    src = open_source_catalog(source)
    try:
        marks = ", ".join("?" * len(tasks))
        rows = src.query(f"SELECT id, task, success, split, path FROM episodes WHERE kind = 'expert' AND split = "
                         f"'train' AND task IN ({marks}) ORDER BY id", list(tasks)).dicts()
        chosen: list[dict[str, Any]] = []
        per_task: Counter[str] = Counter()
        for r in rows:
            if expert_episodes is None or per_task[r["task"]] < int(expert_episodes):
                per_task[r["task"]] += 1
                r["abspath"] = src.abspath(r["path"])
                chosen.append(r)
        source_path = str(src.path)
    finally:
        src.close()
    missing = [t for t in tasks if per_task[t] == 0]
    if missing:
        from bcz_lib.dataset import COLLECT_HINT

        raise DaggerError(f"the catalog {source_path} has no expert episodes (split 'train') of "
                          f"{', '.join(repr(t) for t in missing)}; {COLLECT_HINT}")
    cat = Catalog(dest)
    try:
        done = cat.paths()
        todo = []
        for r in chosen:
            target = dest / EXPERT_DIR / f"{int(r['id']):06d}.npz"
            _link_or_copy(Path(r["abspath"]), target)
            if target.relative_to(dest).as_posix() not in done:
                todo.append((target, r))
        ids = cat.add_many([(target, r["split"]) for target, r in todo])  # one transaction
        for episode_id, (_, r) in zip(ids, todo):
            if bool(cat.get(episode_id)["success"]) != bool(r["success"]):  # the source's re-annotation counts
                cat.relabel(episode_id, bool(r["success"]))
    finally:
        cat.close()
    info = {"source": source_path, "expert_episodes_per_task": dict(per_task), "expert_episodes": len(chosen),
            "limit_per_task": expert_episodes, "created_at": now()}
    write_json(marker, info, sort_keys=True)
    return info


def catalog_defaults(catalog: str | os.PathLike) -> dict[str, Any]:
    """``distractors`` and ``image_size`` the source demonstrations were collected with (``collect.json``), if known."""
    p = Path(catalog)
    d = p if p.is_dir() else p.parent
    try:
        manifest = json.loads((d / "collect.json").read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return {k: manifest[k] for k in ("distractors", "image_size") if k in manifest}


def dataset_counts(dataset: str | os.PathLike) -> dict[str, int]:
    """Episodes per kind in the run's dataset (and the successful ones training uses)."""
    from bcz_lib.catalog import Catalog

    with Catalog(dataset, create=False) as cat:
        rows = cat.query("SELECT kind, COUNT(*), SUM(success) FROM episodes GROUP BY kind")
    out: dict[str, int] = {}
    for kind, n, ok in rows:
        out[kind] = int(n)
        out[f"{kind}_successful"] = int(ok or 0)
    return out


__all__ = ["DAGGER_DIR", "DATASET_DIR", "DaggerError", "EXPERT_DIR", "FAMILIES", "catalog_defaults",
           "dataset_counts", "open_source_catalog", "prepare_dataset", "resolve_tasks"]
