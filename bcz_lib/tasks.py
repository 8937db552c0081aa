"""The task sentences of BC-Z: 100 for training, 28 held out (chapter 1; paper §4, App. B).

The registry holds exactly the paper's sentences, in the paper's order:

* the 21-task family (object set 1), ``table:traintasks`` (App. "Multi-Task
  Manipulation Training Tasks"), ordered by increasing mean demo length; the
  eight tasks marked with a star there form the 8-task subset of the HG-DAgger
  ablation (App. "Details on HG-DAgger Ablation"),
* the 79-task family (object set 2), ``table:remainingtrainsubtasks``,
* the 28 held-out tasks of ``table:holdouttasks`` (§6): the first 4 use only
  set-2 objects (``heldout_group="within-set-2"``), the other 24 mix the sets
  (``"mixed-sets"``).

Each sentence is parsed once, at import, into a :class:`Task` (skill, objects,
target, relation); the parser refuses any object name that is not in
:mod:`bcz_lib.sim.objects`, so a typo in the registry fails loudly.

``bcz tasks`` lists the registry; ``bcz tasks --json`` prints it as one JSON
object on its last line (:mod:`bcz_lib.commands.tasks`).
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass
from typing import Literal

from bcz_lib.object_sets import ALL_OBJECTS, OBJECT_SET_1, OBJECT_SET_2, TABLE_SURFACE

Family = Literal["21-task", "79-task", "heldout"]
Relation = Literal["in", "on", "over"]
HeldoutGroup = Literal["within-set-2", "mixed-sets"]

#: The families, in the paper's order.
FAMILIES: tuple[str, ...] = ("21-task", "79-task", "heldout")

#: Every skill of the registry. The paper's table:holdouttasks calls wiping
#: "pick-wipe" and dragging "pick-drag"; here they are ``wipe`` and ``drag``.
SKILLS: tuple[str, ...] = (
    "grasp",
    "pick-place",
    "push",
    "drag",
    "knock-over",
    "stand-upright",
    "wipe",
    "stack",
    "circle",
)


@dataclass(frozen=True)
class Task:
    """One task of the paper.

    ``objects``: the objects the task moves, in order (the grasped object or the
    wiping tool first; for ``stack`` every object of the stack). ``target``: the
    container, object or ``"table surface"`` it acts on, or ``None``.
    ``relation``: for pick-place, ``"in"``, ``"on"`` or ``"over"``.

    Added fields: ``eight_task`` marks the starred 8-task subset of
    ``table:traintasks``; ``demo_length`` / ``demo_length_std`` are that table's
    mean (std) number of states per expert demonstration at 10 Hz (21-task
    family only); ``heldout_group`` is ``"within-set-2"`` for the first 4
    held-out tasks and ``"mixed-sets"`` for the other 24 (``None`` for train).
    """

    sentence: str
    family: Family
    skill: str
    objects: tuple[str, ...]
    target: str | None = None
    relation: Relation | None = None
    eight_task: bool = False
    demo_length: int | None = None
    demo_length_std: int | None = None
    heldout_group: HeldoutGroup | None = None


class UnknownTaskError(KeyError):
    """A sentence that is none of the paper's 128 tasks; the message names the closest ones."""

    def __str__(self) -> str:  # KeyError would print the repr of the message
        return str(self.args[0]) if self.args else "unknown task"


# --------------------------------------------------------------------------- #
# The paper's tables, verbatim (LaTeX quotes stripped).
# --------------------------------------------------------------------------- #

#: table:traintasks: (sentence, demo length mean, std, starred 8-task subset).
_TABLE_TRAINTASKS: tuple[tuple[str, int, int, bool], ...] = (
    ("knock the eraser over", 54, 20, False),
    ("knock the bottle over", 61, 22, False),
    ("pick up the ceramic cup", 65, 25, True),
    ("pick up the ceramic bowl", 73, 32, False),
    ("push the ceramic bowl across the table", 89, 42, False),
    ("place the pepper in the ceramic bowl", 98, 30, False),
    ("place the ceramic cup in the ceramic bowl", 103, 26, False),
    ("place the white sponge in the ceramic bowl", 106, 32, True),
    ("place the bottle in the ceramic bowl", 110, 32, True),
    ("drag the pepper across the table", 115, 43, True),
    ("push the eraser across the table", 117, 50, True),
    ("place the eraser on the white sponge", 121, 37, True),
    ("place the pepper on the white sponge", 123, 44, False),
    ("place the pepper in the ceramic cup", 128, 44, True),
    ("place the ceramic cup over the eraser", 130, 38, False),
    ("place the white sponge in the ceramic cup", 131, 38, False),
    ("place the eraser in the ceramic cup", 135, 43, True),
    ("move the arm in a circular motion", 144, 69, False),
    ("drag the ceramic bowl in a circle", 164, 65, False),
    ("wipe the white sponge on the table", 177, 59, False),
    ("stand the bottle upright", 186, 55, False),
)

#: table:remainingtrainsubtasks, both columns, top to bottom.
_TABLE_REMAINING: tuple[str, ...] = (
    "wipe purple bowl with sponge",
    "wipe red bowl with sponge",
    "wipe table surface with sponge",
    "wipe purple bowl with towel",
    "wipe red bowl with towel",
    "wipe tray with towel",
    "wipe table surface with towel",
    "wipe purple bowl with brush",
    "wipe red bowl with brush",
    "wipe tray with brush",
    "wipe table surface with brush",
    "wipe purple bowl with eraser",
    "wipe red bowl with eraser",
    "wipe tray with eraser",
    "wipe table surface with eraser",
    "place sponge in purple bowl",
    "place sponge in red bowl",
    "place sponge in table surface",
    "place sponge in metal cup",
    "place sponge in plastic cup",
    "place sponge in paper cup",
    "place towel in purple bowl",
    "place towel in red bowl",
    "place towel in tray",
    "place towel in table surface",
    "place towel in metal cup",
    "place towel in plastic cup",
    "place towel in paper cup",
    "place brush in purple bowl",
    "place brush in red bowl",
    "place brush in tray",
    "place brush in table surface",
    "place brush in metal cup",
    "place brush in plastic cup",
    "place brush in paper cup",
    "place eraser in purple bowl",
    "place eraser in red bowl",
    "place eraser in tray",
    "place eraser in table surface",
    "place eraser in metal cup",
    # second column
    "place eraser in plastic cup",
    "place eraser in paper cup",
    "place grapes in purple bowl",
    "place grapes in tray",
    "place grapes in table surface",
    "place grapes in metal cup",
    "place grapes in plastic cup",
    "place grapes in paper cup",
    "place banana in purple bowl",
    "place banana in red bowl",
    "place banana in tray",
    "place banana in table surface",
    "place banana in metal cup",
    "place banana in plastic cup",
    "place banana in paper cup",
    "place apple in purple bowl",
    "place apple in red bowl",
    "place apple in tray",
    "place apple in table surface",
    "place apple in metal cup",
    "place apple in plastic cup",
    "place pepper in purple bowl",
    "place pepper in red bowl",
    "place pepper in tray",
    "place pepper in table surface",
    "place pepper in metal cup",
    "place pepper in plastic cup",
    "place pepper in paper cup",
    "place fork in purple bowl",
    "place fork in red bowl",
    "place fork in tray",
    "place fork in table surface",
    "place fork in metal cup",
    "place fork in plastic cup",
    "place fork in paper cup",
    "stack cups on top of each other",
    "stack bowls on top of each other",
    "stack cups into tray",
    "stack bowls into tray",
)

#: table:holdouttasks, in table order: 4 within set 2, then 24 mixing the sets.
_TABLE_HOLDOUT_WITHIN: tuple[str, ...] = (
    "place sponge in tray",
    "place grapes in red bowl",
    "place apple in paper cup",
    "wipe tray with sponge",
)
_TABLE_HOLDOUT_MIXED: tuple[str, ...] = (
    "place banana in ceramic bowl",
    "place bottle in red bowl",
    "place grapes in ceramic bowl",
    "place bottle in table surface",
    "place white sponge in purple bowl",
    "place white sponge in tray",
    "place apple in ceramic bowl",
    "place bottle in purple bowl",
    "place banana in ceramic cup",
    "place banana on white sponge",
    "place metal cup in red bowl",
    "pick up grapes",
    "pick up apple",
    "pick up towel",
    "pick up pepper",
    "pick up bottle",
    "pick up the red bowl",
    "drag grapes across the table",
    "wipe table surface with banana",
    "wipe tray with white sponge",
    "wipe ceramic bowl with brush",
    "push purple bowl across the table",
    "push tray across the table",
    "push red bowl across the table",
)

_CUPS: tuple[str, ...] = ("metal cup", "plastic cup", "paper cup")
_BOWLS: tuple[str, ...] = ("purple bowl", "red bowl")

#: Sentences whose meaning is fixed rather than parsed: (skill, objects, target).
_SPECIAL: dict[str, tuple[str, tuple[str, ...], str | None]] = {
    "stack cups on top of each other": ("stack", _CUPS, None),
    "stack bowls on top of each other": ("stack", _BOWLS, None),
    "stack cups into tray": ("stack", _CUPS, "tray"),
    "stack bowls into tray": ("stack", _BOWLS, "tray"),
    "move the arm in a circular motion": ("circle", (), None),
    "wipe the white sponge on the table": ("wipe", ("white sponge",), TABLE_SURFACE),
}

_THE = r"(?:the )?"
_PATTERNS: tuple[tuple[re.Pattern[str], str], ...] = (
    (re.compile(rf"^knock {_THE}(?P<obj>.+) over$"), "knock-over"),
    (re.compile(rf"^stand {_THE}(?P<obj>.+) upright$"), "stand-upright"),
    (re.compile(rf"^pick up {_THE}(?P<obj>.+)$"), "grasp"),
    (re.compile(rf"^push {_THE}(?P<obj>.+) across the table$"), "push"),
    (re.compile(rf"^drag {_THE}(?P<obj>.+) across the table$"), "drag"),
    (re.compile(rf"^drag {_THE}(?P<obj>.+) in a circle$"), "circle"),
    (re.compile(rf"^place {_THE}(?P<obj>.+?) (?P<rel>in|on|over) {_THE}(?P<target>.+)$"), "pick-place"),
    (re.compile(rf"^wipe {_THE}(?P<target>.+) with {_THE}(?P<obj>.+)$"), "wipe"),
)


def _check_object(name: str, sentence: str, *, allow_surface: bool = False) -> str:
    if name in ALL_OBJECTS or (allow_surface and name == TABLE_SURFACE):
        return name
    raise ValueError(f"task {sentence!r}: {name!r} is not an object of bcz_lib.sim.objects")


def _parse(sentence: str, family: Family, **extra: object) -> Task:
    """Turn one of the paper's sentences into a :class:`Task` (skill, objects, target)."""
    if sentence in _SPECIAL:
        skill, objects, target = _SPECIAL[sentence]
        for name in objects:
            _check_object(name, sentence)
        if target is not None:
            _check_object(target, sentence, allow_surface=True)
        return Task(sentence, family, skill, objects, target, None, **extra)  # type: ignore[arg-type]
    for pattern, skill in _PATTERNS:
        match = pattern.match(sentence)
        if match is None:
            continue
        groups = match.groupdict()
        obj = _check_object(groups["obj"], sentence)
        target = groups.get("target")
        if target is not None:
            target = _check_object(target, sentence, allow_surface=True)
        relation = groups.get("rel")
        return Task(sentence, family, skill, (obj,), target, relation, **extra)  # type: ignore[arg-type]
    raise ValueError(f"task {sentence!r} matches no known sentence pattern")


def _build() -> tuple[tuple[Task, ...], tuple[Task, ...]]:
    train: list[Task] = []
    for sentence, length, std, star in _TABLE_TRAINTASKS:
        train.append(
            _parse(sentence, "21-task", eight_task=star, demo_length=length, demo_length_std=std)
        )
    train.extend(_parse(s, "79-task") for s in _TABLE_REMAINING)
    heldout = [_parse(s, "heldout", heldout_group="within-set-2") for s in _TABLE_HOLDOUT_WITHIN]
    heldout.extend(_parse(s, "heldout", heldout_group="mixed-sets") for s in _TABLE_HOLDOUT_MIXED)
    return tuple(train), tuple(heldout)


#: The 100 training tasks: 21-task family then 79-task family, in the paper's order.
TRAIN_TASKS: tuple[Task, ...]
#: The 28 held-out tasks of table:holdouttasks, in table order.
HELDOUT_TASKS: tuple[Task, ...]
TRAIN_TASKS, HELDOUT_TASKS = _build()

_BY_SENTENCE: dict[str, Task] = {t.sentence: t for t in TRAIN_TASKS + HELDOUT_TASKS}
_TRAIN_INDEX: dict[str, int] = {t.sentence: i for i, t in enumerate(TRAIN_TASKS)}
assert len(TRAIN_TASKS) == 100 and len(HELDOUT_TASKS) == 28 and len(_BY_SENTENCE) == 128

_QUOTES = "'\"`\u2018\u2019\u201c\u201d"


def _normalise(sentence: str) -> str:
    return sentence.strip().strip(_QUOTES).strip().lower()


# --------------------------------------------------------------------------- #
# Public API
# --------------------------------------------------------------------------- #


def get_task(sentence: str | Task) -> Task:
    """The :class:`Task` of one of the paper's 128 sentences (ch 1; §4, App. B).

    Tolerates surrounding whitespace, letter case and quote characters (the
    paper's LaTeX quotes, typographic quotes); nothing else. An unknown sentence
    raises :class:`UnknownTaskError` (a ``KeyError``) naming the 3 closest tasks.
    """
    if isinstance(sentence, Task):
        return sentence
    key = _normalise(sentence)
    task = _BY_SENTENCE.get(key)
    if task is not None:
        return task
    close = difflib.get_close_matches(key, list(_BY_SENTENCE), n=3, cutoff=0.0)
    suggestions = ", ".join(repr(c) for c in close)
    raise UnknownTaskError(
        f"unknown task {sentence!r}; closest known tasks: {suggestions}. "
        "Run `bcz tasks` to list all 128 task sentences."
    )


def all_tasks() -> tuple[Task, ...]:
    """All 128 tasks: the 100 training tasks, then the 28 held-out ones (§4, App. B)."""
    return TRAIN_TASKS + HELDOUT_TASKS


def train_tasks(family: Family | None = None) -> tuple[Task, ...]:
    """The 100 training tasks, or one family: ``"21-task"`` (21) or ``"79-task"`` (79)."""
    if family is None:
        return TRAIN_TASKS
    if family not in ("21-task", "79-task"):
        raise ValueError(f"training family must be '21-task' or '79-task', not {family!r}")
    return tuple(t for t in TRAIN_TASKS if t.family == family)


def heldout_tasks() -> tuple[Task, ...]:
    """The 28 held-out tasks of table:holdouttasks (§6), in table order."""
    return HELDOUT_TASKS


def is_heldout(sentence: str | Task) -> bool:
    """True for the 28 held-out tasks (no demonstrations during training)."""
    return get_task(sentence).family == "heldout"


def scene_objects(task: str | Task) -> tuple[str, ...]:
    """The objects a task needs in the scene: its objects, plus its target when that is an object."""
    task = get_task(task)
    names = list(task.objects)
    if task.target is not None and task.target != TABLE_SURFACE:
        names.append(task.target)
    return tuple(dict.fromkeys(names))


def object_set(task: str | Task) -> tuple[str, ...]:
    """The object set a task's scene draws from (App. B).

    Set 1 for the 21-task family; set 2 for the 79-task family and the 4
    within-set-2 held-out tasks; the union of both for the 24 mixed held-out tasks.
    """
    task = get_task(task)
    if task.family == "21-task":
        return OBJECT_SET_1
    if task.family == "79-task" or task.heldout_group == "within-set-2":
        return OBJECT_SET_2
    return ALL_OBJECTS


def distractor_pool(task: str | Task) -> tuple[str, ...]:
    """The objects a scene may add as distractors: :func:`object_set` minus the task's own objects."""
    task = get_task(task)
    own = set(scene_objects(task))
    return tuple(name for name in object_set(task) if name not in own)


def task_index(sentence: str | Task) -> int:
    """A stable integer id in ``range(100)`` over the training tasks (one-hot conditioning, §6).

    The index is the task's position in :data:`TRAIN_TASKS` (paper order).
    Held-out tasks have no one-hot id: they raise ``ValueError``.
    """
    task = get_task(sentence)
    if task.family == "heldout":
        raise ValueError(
            f"{task.sentence!r} is a held-out task: it has no one-hot index "
            "(one-hot conditioning covers only the 100 training tasks)"
        )
    return _TRAIN_INDEX[task.sentence]
