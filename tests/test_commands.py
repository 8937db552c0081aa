"""The command line and the graders sit on top of the library (every chapter; issue 22).

Each ``bcz`` subcommand is one module of ``bcz_lib.commands`` with ``arguments``
and ``main``; each chapter's exercise graders are one module of
``bcz_lib.exercises``; and no topic module imports either, so the paper's
logic never depends on its command line or its exercises.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

from bcz_lib import commands

LIB = Path(commands.__file__).resolve().parents[1]
TOP = ("bcz_lib.commands", "bcz_lib.exercises")


def _imported(path: Path) -> set[str]:
    """Every module ``path`` imports, at the top or inside a function."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


@pytest.mark.parametrize("name, module", [(n, m) for n, m, _ in commands.COMMANDS])
def test_each_subcommand_is_one_module_with_arguments_and_main(name, module):
    assert module == "bcz_lib.commands." + name.replace("-", "_")
    loaded = importlib.import_module(module)
    assert callable(loaded.arguments) and callable(loaded.main)
    assert f"``bcz {name}" in loaded.__doc__.splitlines()[0]


def test_every_chapter_has_its_graders():
    for n in range(8):
        graders = [g for g in dir(importlib.import_module(f"bcz_lib.exercises.ch{n}")) if g.startswith("check_")]
        assert graders, f"bcz_lib.exercises.ch{n} has no check_* grader"


def test_no_topic_module_imports_the_commands_or_the_exercises():
    offenders = []
    for path in sorted(LIB.rglob("*.py")):
        module = ".".join(path.relative_to(LIB.parent).with_suffix("").parts).removesuffix(".__init__")
        if module.startswith(TOP):
            continue
        offenders += [f"{module} imports {name}" for name in sorted(_imported(path)) if name.startswith(TOP)]
    assert not offenders, offenders


def test_browse_screenshots_use_the_browser_tests_driver():
    from bcz_lib.commands import browse

    driver = browse.browser_driver()  # tests/browser_driver.py of this checkout
    assert driver.SCREENSHOTS == ("search.png", "episode.png", "reannotate.png")
    assert callable(driver.chromium_driver) and callable(driver.take_screenshots)
