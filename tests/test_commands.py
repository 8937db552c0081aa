"""The command line and the graders sit on top of the library (every chapter; issue 22).

Each ``bcz`` subcommand is one module of ``bcz_lib.commands`` with ``arguments``
and ``main``; each chapter's exercise graders are one module of
``bcz_lib.exercises``; and no topic module imports either, so the paper's
logic never depends on its command line or its exercises. Below them, the
library is in layers (:data:`LAYERS`: sim, tasks/success, experts/teleop,
episodes/catalog/collect, labels/dataset, conditioning/policy/train,
evaluate/dagger/video) and no module imports one above it, nor in a loop, not
even with each package read as one node. Each module is one concept, at most
:data:`MAX_MODULE_LINES` long, and the image size has one named default.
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


#: The library's layers, bottom first (issue 22): a module imports only modules of its own layer or below, at
#: the top or inside a function. ``sim.env`` is the simulator with a task and its detector, so it sits above
#: ``tasks`` and ``success``; they read the object names and the world state of the ground, nothing of ``sim``
#: (:func:`test_no_import_loop_between_packages`).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("runs", "modes", "info", "paper", "stats", "operators", "language", "augment", "camera_projection",
     "episodes", "pipeline", "viewer", "object_sets", "world_state", "temporal_ensemble"),  # the ground: provenance, settings, formats
    ("sim", "sim.state", "sim.objects", "sim.variation", "sim.scene", "sim.controller", "sim.motion", "sim.render"),
    ("tasks", "success", "relations", "circle_fit"),
    ("sim.env",),
    ("experts", "experts.base", "experts.grasping", "experts.pick_place", "experts.stack", "experts.pick",
     "experts.contact_base", "experts.sliding", "experts.tipping", "experts.wiping", "experts.circling",
     "experts.contact", "teleop"),
    ("catalog", "catalog_search", "pool", "lerobot_export"),
    ("labels", "dataset", "batches", "replay", "oracle"),
    ("conditioning", "policy", "throughput", "distributed", "train", "state_policy", "corrective", "zeroshot"),
    ("collect", "human_videos"),  # collection: the scripted experts, or the oracle with DART noise (corrective)
    ("rollout_recording", "evaluate", "gate", "supervisor", "gate_audit", "live_metric", "aggregate", "shared_autonomy", "dagger",
     "video_encoder", "video_training", "video_embeddings", "video_diagnosis", "view", "single_task", "recipes", "reproduce_dagger",
     "glance",
     "reproduce_video", "reproduce", "artifacts",
     "episode_pictures", "browse"),
    ("commands", "exercises", "site"),  # and the book on top (site: the executed book as a website)
)


def _layer_of(module: str) -> int | None:
    """The layer of ``bcz_lib.<module>`` (a module of ``commands`` or ``exercises`` is in its package's)."""
    short = module.removeprefix("bcz_lib.")
    for k, layer in enumerate(LAYERS):
        if short in layer or short.split(".")[0] in ("commands", "exercises") and short.split(".")[0] in layer:
            return k
    return None


def _library_imports() -> dict[str, set[str]]:
    """Every ``bcz_lib`` module and the ``bcz_lib`` modules it imports (the package itself left out)."""
    modules = {".".join(p.relative_to(LIB.parent).with_suffix("").parts).removesuffix(".__init__"): p
               for p in sorted(LIB.rglob("*.py"))}
    return {m: {n for n in _imported(p) if n in modules and n not in (m, "bcz_lib")} for m, p in modules.items()
            if m != "bcz_lib"}


def test_no_module_imports_one_above_it():
    graph = _library_imports()
    unplaced = sorted(m for m in graph if _layer_of(m) is None)
    assert not unplaced, f"place these modules in a layer of LAYERS: {unplaced}"
    upward = [f"{m} (layer {_layer_of(m)}) imports {n} (layer {_layer_of(n)})" for m, names in sorted(graph.items())
              for n in sorted(names) if _layer_of(n) > _layer_of(m)]
    assert not upward, upward


def _assert_no_loop(graph: dict[str, set[str]], what: str) -> None:
    """Raise naming the first loop of ``graph`` (node -> the nodes it imports), depth first in name order."""
    state: dict[str, str] = {}

    def visit(node: str, path: tuple[str, ...]) -> None:
        state[node] = "open"
        for name in sorted(graph.get(node, ())):
            if state.get(name) == "open":
                raise AssertionError(f"{what}: " + " -> ".join(path[path.index(name):] + (name,)))
            if name not in state:
                visit(name, path + (name,))
        state[node] = "closed"

    for node in sorted(graph):
        if node not in state:
            visit(node, (node,))


def test_no_import_loop():
    _assert_no_loop(_library_imports(), "import loop")


def _package(module: str) -> str:
    """The top-level piece of ``bcz_lib`` that ``module`` belongs to: ``bcz_lib.sim.env`` -> ``bcz_lib.sim``."""
    return ".".join(module.split(".")[:2])


def test_no_import_loop_between_packages():
    """Read with each package as one node (``sim``, ``experts``, ...), the imports have no loop either.

    A module of a package may stand above another package (``sim.env`` reads ``tasks`` and ``success``), but
    then nothing that package reads may import the first package back: the tasks and their detectors read
    only the ground (:mod:`bcz_lib.object_sets`, :mod:`bcz_lib.world_state`), never :mod:`bcz_lib.sim`.
    """
    graph: dict[str, set[str]] = {}
    for module, names in _library_imports().items():
        graph.setdefault(_package(module), set()).update(_package(n) for n in names if _package(n) != _package(module))
    _assert_no_loop(graph, "package import loop")


MAX_MODULE_LINES = 600  # issue 22: one concept a module


def test_no_module_is_over_600_lines():
    long = {str(p.relative_to(LIB.parent)): n for p in sorted(LIB.rglob("*.py"))
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, f"split these by concept: {long}"


def test_every_image_size_default_is_the_named_one():
    """No literal image side as a default (issue 22, item 3): a function's or a config's ``image_size`` /
    ``out_size`` and every ``--image-size`` flag default to a name (:data:`bcz_lib.modes.IMAGE_SIZE`, or a
    constant named for its role), never to a number."""
    literal = []
    for path in sorted(LIB.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            pairs = []
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                args = node.args.posonlyargs + node.args.args
                pairs += zip(args[len(args) - len(node.args.defaults):], node.args.defaults)
                pairs += [(a, d) for a, d in zip(node.args.kwonlyargs, node.args.kw_defaults) if d is not None]
                pairs = [(a.arg, d) for a, d in pairs]
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value is not None:
                pairs = [(node.target.id, node.value)]
            elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
                pairs = [(node.args[0].value, k.value) for k in node.keywords if k.arg == "default"]
            literal += [f"{path.relative_to(LIB.parent)}:{value.lineno} {name}" for name, value in pairs
                        if name in ("image_size", "out_size", "render_size", "--image-size", "--render-size")
                        and isinstance(value, ast.Constant) and isinstance(value.value, int)]
    assert not literal, literal


def test_browse_screenshots_use_the_browser_tests_driver():
    from bcz_lib.commands import browse

    driver = browse.browser_driver()  # tests/browser_driver.py of this checkout
    assert driver.SCREENSHOTS == ("search.png", "episode.png", "reannotate.png")
    assert callable(driver.chromium_driver) and callable(driver.take_screenshots)
