"""Provenance of every result file: the checkout, the commit, the command, atomic JSON, one stamp (README "Where results come from").

Every number the book shows comes from a file that says what produced it. This
module is that convention, written once:

1. :func:`repo_root`, :func:`data_dir` and :func:`repo_relative` -- the
   checkout, its ``data/`` folder, and paths into its ``runs/`` or ``data/``
   rewritten relative to it (a shipped file names no machine).
2. :func:`git_commit` -- ``(commit, dirty)`` of the checkout.
3. :func:`command_line` -- the ``bcz ...`` command that is running
   (:func:`bcz_lib.commands.main` declares it with :func:`invocation`).
4. :func:`now` -- a UTC timestamp, to the second.
5. :func:`write_json` -- an atomic write: a temp file in the same folder, then
   ``os.replace``, so a reader never sees half a file.
6. :func:`stamp` -- the provenance fields every result carries
   (:data:`PROVENANCE`): ``commit``, ``dirty``, ``command`` and ``written_at``.
7. :func:`config_from_dict` -- a config dataclass read back from a file
   (a checkpoint's header), refusing fields it does not know.

Nothing here imports the rest of ``bcz_lib``: any module may use it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import subprocess
import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

#: The fields :func:`stamp` adds to a result.
PROVENANCE: tuple[str, ...] = ("commit", "dirty", "command", "written_at")

_invocation: list[str] | None = None  # the argv of the `bcz` command running in this process, if any
_started_at: tuple[str, bool] | None = None  # git_commit() when that command started


# --------------------------------------------------------------------------- 1. the checkout
def repo_root() -> Path:
    """The repository root (the folder holding ``bcz_lib/`` and ``data/``)."""
    return Path(__file__).resolve().parent.parent


def data_dir() -> Path:
    """The ``data/`` folder the book ships; ``BCZ_DATA`` overrides it (tests use a temp dir)."""
    override = os.environ.get("BCZ_DATA")
    return Path(override) if override else repo_root() / "data"


def repo_relative(value: Any) -> Any:
    """``value`` with every absolute path into ``runs/`` or ``data/`` rewritten repo-relative (shipped files name no machine)."""
    if isinstance(value, dict):
        return {k: repo_relative(v) for k, v in value.items()}
    if isinstance(value, list):
        return [repo_relative(v) for v in value]
    if isinstance(value, str) and value.startswith("/"):
        hits = [(value.find(f"/{top}/"), top) for top in ("runs", "data") if f"/{top}/" in value]
        if hits:
            at, top = min(hits)
            return value[at + 1:]
    return value


# --------------------------------------------------------------------------- 2. the commit
def git_commit() -> tuple[str, bool]:
    """``(git rev-parse HEAD, working tree dirty)`` of the source checkout, or ``("unknown", False)``."""
    root = repo_root()
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                                    capture_output=True, text=True, timeout=10).stdout.strip())
        return commit or "unknown", dirty
    except (OSError, subprocess.SubprocessError):
        return "unknown", False


# --------------------------------------------------------------------------- 3. the command
@contextmanager
def invocation(argv: Sequence[str]) -> Iterator[None]:
    """While the ``bcz`` command ``argv`` runs, :func:`command_line` (and so :func:`stamp`) names it,
    and :func:`stamp` records the commit the checkout was at when it *started* (a run of an hour
    stamps the code it ran, not a commit made while it ran)."""
    global _invocation, _started_at
    previous = _invocation, _started_at
    _invocation, _started_at = list(argv), git_commit()
    try:
        yield
    finally:
        _invocation, _started_at = previous


def command_line(args: argparse.Namespace | None = None) -> str | None:
    """The ``bcz ...`` command line that produced ``args``, or without ``args`` the one running now.

    ``None`` when no ``bcz`` command runs (a chapter calling the library directly).
    """
    if args is not None:
        argv = getattr(args, "_argv", None) or sys.argv[1:]
    elif _invocation is not None:
        argv = _invocation
    else:
        return None
    return "bcz " + shlex.join(argv)


# --------------------------------------------------------------------------- 4-5. time and files
def now() -> str:
    """The current UTC time, ISO 8601 to the second (``2026-12-18T09:30:00+00:00``)."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def write_json(path: str | os.PathLike, obj: Any, *, indent: int = 1, sort_keys: bool = False) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (a temp file beside it, then ``os.replace``); make its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=indent, sort_keys=sort_keys) + "\n")
    os.replace(tmp, path)
    return path


# --------------------------------------------------------------------------- 6. the stamp
def run_commit() -> tuple[str, bool]:
    """``(commit, dirty)`` of the code this ``bcz`` command runs: :func:`git_commit` when it started
    (:func:`invocation`), or now outside one. A result written at the end of a long run names the code
    it ran, not a commit made while it ran."""
    return _started_at if _started_at is not None else git_commit()


def stamp(result: Mapping[str, Any]) -> dict[str, Any]:
    """``result`` with the provenance fields of :data:`PROVENANCE` (a new dict; ``result`` is not changed).

    ``commit`` and ``dirty`` (:func:`git_commit`, taken when the running ``bcz``
    command started, else now) and ``command`` (:func:`command_line`) are this
    process's unless ``result`` already states them (a resumed document keeps
    those it was started with); ``written_at`` is always now.
    """
    commit, dirty = run_commit()
    given = {"commit": commit, "dirty": dirty, "command": command_line()}
    return {**result, **{k: v for k, v in given.items() if result.get(k) is None}, "written_at": now()}


# --------------------------------------------------------------------------- 7. configs read back
def write_result(args: argparse.Namespace, result: Mapping[str, Any]) -> Path | None:
    """Write ``result``, stamped with its command line and commit (:func:`stamp`), to ``args.out`` if set."""
    if not getattr(args, "out", None):
        return None
    return write_json(args.out, stamp({**result, "command": command_line(args)}))


def truncate_metrics(run_dir: str | os.PathLike, step: int) -> None:
    """Drop the rows of a run's ``metrics.jsonl`` after ``step``: those written after the checkpoint a resumed run
    starts from (``bcz train``, ``bcz train-video encoder``), which it will write again."""
    path = Path(run_dir) / "metrics.jsonl"
    if path.exists():
        keep = [line for line in path.read_text().splitlines() if line.strip() and json.loads(line)["step"] <= step]
        tmp = path.with_name("metrics.jsonl.tmp")
        tmp.write_text("".join(line + "\n" for line in keep))
        os.replace(tmp, path)


def config_from_dict(cls: type, d: Mapping[str, Any]) -> Any:
    """The dataclass ``cls`` built from ``d`` as a file recorded it (a checkpoint's config); an unknown field is an error."""
    unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields {sorted(unknown)}")
    return cls(**d)


__all__ = ["PROVENANCE", "command_line", "config_from_dict", "git_commit", "invocation", "now", "repo_relative",
           "repo_root", "run_commit", "stamp", "truncate_metrics", "write_json"]
