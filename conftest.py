"""Test harness: unit tests under tests/, and every chapter under book/ through nbval.

Chapters are jupytext percent ``.py`` files (no ``.ipynb`` is committed). Each
``book/NN_*.py`` is read with ``jupytext.read`` and handed to nbval's own
collector, in lax mode (outputs are not compared; the chapters' ``assert`` cells
are the checks). Nothing is written into ``book/``. The harness sets quick mode,
a non-interactive matplotlib backend and headless MuJoCo rendering before any
kernel starts, and prints how long each chapter took.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path
from unittest import mock

import pytest

os.environ["BCZ_QUICK"] = "1"
os.environ["MPLBACKEND"] = "Agg"
os.environ["MUJOCO_GL"] = "egl"
os.environ.setdefault("PYDEVD_DISABLE_FILE_VALIDATION", "1")

CHAPTER = re.compile(r"^\d\d_[a-z0-9_]+\.py$")
_durations: dict[str, float] = {}


def pytest_configure(config: pytest.Config) -> None:
    # Run chapters in this very interpreter's environment (the project's .venv).
    config.option.nbval_current_env = True
    if not config.option.nbval_cell_timeout or config.option.nbval_cell_timeout > 600:
        config.option.nbval_cell_timeout = 600


def _is_chapter(path: Path) -> bool:
    return path.parent.name == "book" and bool(CHAPTER.match(path.name))


def pytest_collect_file(file_path: Path, parent: pytest.Collector):
    # A chapter named on the command line reaches pytest_pycollect_makemodule instead.
    if _is_chapter(file_path) and not parent.session.isinitpath(file_path):
        return JupytextChapter.from_parent(parent, path=file_path)
    return None


@pytest.hookimpl(tryfirst=True)
def pytest_pycollect_makemodule(module_path: Path, parent: pytest.Collector):
    if _is_chapter(module_path):
        return JupytextChapter.from_parent(parent, path=module_path)
    return None


def _chapter_class():
    from nbval.plugin import IPyNbFile

    class _JupytextChapter(IPyNbFile):
        """One chapter: nbval's notebook collector fed by jupytext, lax mode."""

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.compare_outputs = False

        def collect(self):
            import jupytext
            import nbval.plugin

            notebook = jupytext.read(self.path)
            with mock.patch.object(nbval.plugin.nbformat, "read", lambda *a, **k: notebook):
                cells = list(super().collect())
            yield from cells

        def setup(self):
            self._started = time.perf_counter()
            super().setup()

        def teardown(self):
            super().teardown()
            _durations[self.path.name] = time.perf_counter() - getattr(self, "_started", time.perf_counter())

    return _JupytextChapter


JupytextChapter = _chapter_class()


def _book_files() -> set[str]:
    book = Path(__file__).resolve().parent / "book"
    return {str(p.relative_to(book)) for p in book.rglob("*") if "__pycache__" not in p.parts}


_BOOK_BEFORE = _book_files()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    # Chapters must not write into book/ (outputs go to build/ or a temp folder).
    written = sorted(_book_files() - _BOOK_BEFORE)
    if written and _durations:
        print(f"\nchapters wrote into book/: {written}; write outputs under build/ instead.")
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter) -> None:
    if _durations:
        terminalreporter.section("chapter durations (quick mode)")
        for name, seconds in sorted(_durations.items()):
            terminalreporter.write_line(f"{name:<40} {seconds:7.1f} s")
        terminalreporter.write_line(f"{'total':<40} {sum(_durations.values()):7.1f} s")
