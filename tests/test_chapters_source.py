"""The chapters as source (book/NN_*.py, jupytext percent format), checked without running them.

A chapter must be valid Python (a markdown line without its ``# `` prefix is a syntax
error that only shows when the notebook is converted), and a module or function a
chapter imports or defines at top level must never be rebound later in it: re-running
an earlier cell in JupyterLab would then find the wrong object under that name.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

BOOK = Path(__file__).resolve().parent.parent / "book"
CHAPTERS = sorted(BOOK.glob("[0-9][0-9]_*.py"))


def _module_scope(tree: ast.Module):
    """Every node executed at module scope, in source order (not inside functions, classes, lambdas or comprehensions)."""
    stack = list(reversed(tree.body))
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda,
                             ast.ListComp, ast.SetComp, ast.DictComp, ast.GeneratorExp)):
            continue
        stack.extend(reversed(list(ast.iter_child_nodes(node))))


def _definitions(node: ast.AST) -> list[str]:
    """Names a statement binds to a module or a function (or class)."""
    if isinstance(node, ast.Import):
        return [a.asname or a.name.split(".")[0] for a in node.names]
    if isinstance(node, ast.ImportFrom):
        return [a.asname or a.name for a in node.names if a.name != "*"]
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
        return [node.name]
    return []


def _rebindings(node: ast.AST) -> list[str]:
    """Names a node binds to a value (assignment, loop, with, except, walrus, del)."""
    if isinstance(node, ast.Name) and isinstance(node.ctx, (ast.Store, ast.Del)):
        return [node.id]
    if isinstance(node, ast.ExceptHandler) and node.name:
        return [node.name]
    return []


def rebound_definitions(source: str) -> list[str]:
    """``"name (line d, rebound at line r)"`` for each imported or defined name rebound later."""
    defined: dict[str, int] = {}
    found = []
    for node in _module_scope(ast.parse(source)):
        for name in _rebindings(node):
            if name in defined:
                found.append(f"{name} (line {defined[name]}, rebound at line {node.lineno})")
        for name in _definitions(node):
            defined.setdefault(name, node.lineno)
    return found


@pytest.mark.parametrize("chapter", CHAPTERS, ids=lambda p: p.name)
def test_chapter_is_valid_python(chapter: Path):
    ast.parse(chapter.read_text(), filename=str(chapter))


@pytest.mark.parametrize("chapter", CHAPTERS, ids=lambda p: p.name)
def test_chapter_never_rebinds_a_module_or_function(chapter: Path):
    try:
        rebound = rebound_definitions(chapter.read_text())
    except SyntaxError:
        pytest.skip("not valid Python (test_chapter_is_valid_python fails)")
    assert not rebound, f"{chapter.name} rebinds names it imported or defined: {rebound}"


def test_the_check_sees_rebindings():
    source = (
        "import numpy as np\nfrom bcz_lib import replay\n\n\ndef cells(x):\n    cells = [x]\n    return cells\n\n\n"
        "for replay in range(2):\n    pass\nwith open('f') as np:\n    pass\nresult = [cells for cells in range(3)]\n"
    )
    assert rebound_definitions(source) == ["replay (line 2, rebound at line 10)", "np (line 1, rebound at line 12)"]
    assert rebound_definitions("from bcz_lib import artifacts\nfrom bcz_lib import artifacts\nx = 1\n") == []
