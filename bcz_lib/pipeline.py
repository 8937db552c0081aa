"""The pipeline as data: stages, the files they read and write, and the order that follows (chapters 4-7; README "Where results come from").

Every file the book ships under ``data/`` is made by a *stage* of ``bcz
reproduce`` (:mod:`bcz_lib.reproduce` declares them) or is an *archived*
measurement of an earlier edition (:data:`ARCHIVED`, with the commit that
made it). A stage (:class:`Stage`) declares

* its ``commands``: the ``bcz`` command lines it runs, in order;
* its ``inputs``: the files those commands read that another stage makes
  (a demonstration catalog, a policy, task vectors);
* its ``outputs``: the files that make it *done* (what it ships, or the run
  it leaves in ``runs/``), and its ``leaves``: other files under ``runs/``
  that later stages read but that do not decide whether it is done (the
  policies of HG-DAgger's iterations, a contrastive encoder).

Nothing else carries the dependencies: :func:`order` sorts the stages so that
every stage comes after the stages that make its inputs (declaration order
breaks ties), and :func:`blocked` names, before anything runs, the stage that
makes each input a stage would miss. :func:`graph` is the whole table as JSON
(``bcz reproduce --list --json``).
"""

from __future__ import annotations

import shlex
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from bcz_lib.runs import repo_root


@dataclass(frozen=True)
class Stage:
    """One step of the pipeline: ``bcz`` command lines, the files they read and the files they leave."""

    name: str
    describe: str
    outputs: tuple[str, ...]  # repo-relative paths; all present = done
    commands: Callable[[], list[tuple[str, ...]]]  # the argv of each ``bcz`` sub-command, in order
    after: Callable[[], None] | None = None  # e.g. export a trained checkpoint into data/
    minutes: int = 0  # measured on the book's 2-core machine
    inputs: tuple[str, ...] = ()  # repo-relative files the commands read, made by other stages
    leaves: tuple[str, ...] = ()  # more files it writes (under runs/) that later stages read

    @property
    def makes(self) -> tuple[str, ...]:
        """Every file this stage writes that the graph knows of: its outputs, then its leaves."""
        return self.outputs + self.leaves


#: Files in ``data/`` that no stage makes: measurements of earlier attempts, kept as the chapters cite
#: them, each with the commit that shipped it (``git log --diff-filter=A -- <path>``).
ARCHIVED: dict[str, str] = {
    "data/results/ch4_attempts/1_40demos_4k_constant_measured_language.json": "eb36bf5",
    "data/results/ch4_attempts/1_40demos_4k_constant_measured_onehot.json": "eb36bf5",
    "data/results/ch4_attempts/2_80demos_18k_cosine_measured_language.json": "eb36bf5",
    "data/results/ch4_attempts/2_80demos_18k_cosine_measured_onehot.json": "eb36bf5",
    "data/results/ch4_attempts/4_binary_gripper_language.json": "c9c0995",
    "data/results/ch4_attempts/4_binary_gripper_onehot.json": "c9c0995",
    "data/results/ch4_attempts/5_commanded_pose_adaptive_language.json": "3c2eba0",
    "data/results/ch4_attempts/6_commanded_pose_n1_language.json": "3c2eba0",
    # the pixel arms before the fixed arm's training episodes started jittered as its test episodes do
    "data/results/ch4_bench_learn_pixels.json": "3b1f406",
    "data/results/ch4_bench_learn_fixed_beta_decay.json": "c071661",
    "data/results/ch6_attempts/encoder_bcz_attempt1.json": "2739c18",
    "data/results/diagnostics/single_task_cup_onehot_4k.json": "21597fc",
    "data/results/experts_4-5.json": "9f83c0d",
}

#: Prose about ``data/``, written by hand (neither made by a stage nor a measurement).
NOTES: tuple[str, ...] = ("data/README.md",)


class PipelineError(ValueError):
    """The declared graph is inconsistent (a file made twice, a cycle), or a stage cannot run yet."""


def out_folder(argv: Sequence[str]) -> str:
    """The run folder a stage's ``bcz`` command writes: the value of its ``--out``."""
    return argv[argv.index("--out") + 1]


def exists(path: str) -> bool:
    """Whether the repo-relative ``path`` is there."""
    return (repo_root() / path).exists()


def done(stage: Stage) -> bool:
    """True when every output of ``stage`` exists."""
    return all(exists(path) for path in stage.outputs)


def producers(stages: Iterable[Stage]) -> dict[str, Stage]:
    """The stage that makes each file; :class:`PipelineError` if two stages make the same one."""
    made: dict[str, Stage] = {}
    for stage in stages:
        for path in stage.makes:
            if path in made and made[path].name != stage.name:
                raise PipelineError(f"{path} is made by two stages: {made[path].name} and {stage.name}")
            made[path] = stage
    return made


def order(stages: Sequence[Stage]) -> list[Stage]:
    """``stages`` sorted so that each comes after the stages making its inputs (declaration order breaks ties).

    Inputs that no stage in ``stages`` makes do not constrain the order. A
    cycle raises :class:`PipelineError`.
    """
    made = producers(stages)
    position = {s.name: i for i, s in enumerate(stages)}
    needs = {s.name: {made[p].name for p in s.inputs if p in made} - {s.name} for s in stages}
    placed: list[Stage] = []
    seen: set[str] = set()
    while len(placed) < len(stages):
        ready = [s for s in stages if s.name not in seen and needs[s.name] <= seen]
        if not ready:
            stuck = sorted((s.name for s in stages if s.name not in seen), key=position.get)
            raise PipelineError(f"the stages {', '.join(stuck)} wait on each other (a cycle of inputs)")
        first = min(ready, key=lambda s: position[s.name])
        placed.append(first)
        seen.add(first.name)
    return placed


def blocked(plan: Sequence[Stage], stages: Sequence[Stage], *,
            present: Callable[[str], bool] | None = None) -> list[str]:
    """Why stages of ``plan`` (run in that order) cannot run: one line per input that will be missing.

    An input is there if ``present`` (default :func:`exists`) says so or an earlier stage of the plan
    makes it; otherwise the line names the stage of ``stages`` that makes it
    (to run first, or to rerun with ``--force`` when it is done but the file
    is gone).
    """
    present = present or exists
    made = producers(stages)
    coming: set[str] = set()
    problems = []
    for stage in plan:
        for path in stage.inputs:
            if path in coming or present(path):
                continue
            maker = made.get(path)
            if maker is None:
                how = "no stage makes it"
            elif done(maker):
                how = (f"it is made by stage {maker.name} (done, but this file is gone: "
                       f"`bcz reproduce --stage {maker.name} --force`)")
            else:
                how = f"it is made by stage {maker.name} (`bcz reproduce --stage {maker.name}` first)"
            problems.append(f"[{stage.name}] needs {path}; {how}")
        coming.update(stage.makes)
    return problems


def graph(stages: Sequence[Stage]) -> dict[str, Any]:
    """The pipeline as JSON: every stage in :func:`order` with its commands, inputs and outputs, and the archive."""
    made = producers(stages)
    return {
        "stages": [{"name": s.name, "describe": s.describe, "minutes": s.minutes, "done": done(s),
                    "commands": ["bcz " + shlex.join(argv) for argv in s.commands()], "inputs": list(s.inputs),
                    "outputs": list(s.outputs), "leaves": list(s.leaves),
                    "needs": sorted({made[p].name for p in s.inputs if p in made})}
                   for s in order(stages)],
        "archived": dict(ARCHIVED),
        "notes": list(NOTES),
    }


__all__ = ["ARCHIVED", "NOTES", "PipelineError", "Stage", "blocked", "done", "exists", "graph", "order", "out_folder",
           "producers"]
