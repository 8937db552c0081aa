"""Files the book ships under ``data/``, resolved without ever downloading.

Every artifact the chapters load (checkpoints, result tables, fixtures) lives in
the repository's ``data/`` folder and is regenerable by the pipeline. When a file
is missing, :func:`data_path` raises :class:`MissingArtifactError` naming the
command that regenerates it, instead of fetching anything from the network.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bcz_lib.runs import data_dir, repo_relative, repo_root  # noqa: F401  (re-exported: chapters and tests read them here)

#: Which command regenerates which part of ``data/`` (longest prefix wins).
REGENERATE: dict[str, str] = {
    "": "bcz reproduce",
}


class MissingArtifactError(FileNotFoundError):
    """A file under ``data/`` is missing; the message names how to regenerate it."""


def regenerate_command(relative: str) -> str:
    """The command that writes ``data/<relative>``: its ``bcz reproduce`` stage, or for an archived file
    (:data:`bcz_lib.pipeline.ARCHIVED`) the ``git checkout`` of the commit that shipped it."""
    from bcz_lib.pipeline import ARCHIVED, producers
    from bcz_lib.reproduce import STAGES

    path = f"data/{relative}"
    stage = producers(STAGES).get(path)
    if stage is not None:
        return f"bcz reproduce --stage {stage.name}"
    if path in ARCHIVED:
        return f"git checkout {ARCHIVED[path]} -- {path}"
    best = max((p for p in REGENERATE if relative.startswith(p)), key=len)
    return REGENERATE[best]


def data_path(relative: str, *, must_exist: bool = True) -> Path:
    """Absolute path of ``data/<relative>``; never downloads.

    Raises :class:`MissingArtifactError` when ``must_exist`` and the file is not
    there, naming the command that regenerates it.
    """
    rel = Path(relative)
    if rel.is_absolute() or ".." in rel.parts:
        raise ValueError(f"{relative!r} must be a path inside data/, like 'results/table.json'.")
    path = data_dir() / rel
    if must_exist and not path.exists():
        raise MissingArtifactError(
            f"data/{rel.as_posix()} is missing. It is not downloaded: regenerate it with "
            f"`{regenerate_command(rel.as_posix())}` (see README, 'Where results come from')."
        )
    return path


def load_result(name: str) -> Any:
    """``data/results/<name>.json``, parsed: a shipped result table (:func:`data_path` names its stage if missing)."""
    import json

    return json.loads(data_path(f"results/{name}.json").read_text())
