"""Results at a glance: each headline result of the book beside the paper's (README, chapter 0).

One table a reader sees before chapter 4, so they know where the reproduction
stands: what reproduces and what does not yet. Every "ours" cell is read from
the shipped result files in ``data/results/`` (:data:`HEADLINES` names the file
and how to read it), never typed; the paper's cells come from
:mod:`bcz_lib.paper`. :func:`glance_markdown` renders the table; the README
holds a copy between :data:`README_MARKERS`, and :func:`readme_is_current`
tells whether that copy is stale (``bcz info --glance --write-readme`` redraws it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bcz_lib import paper


@dataclass(frozen=True)
class Headline:
    """One row: what is measured, the paper's figure, and where ours is read from."""

    what: str
    paper: float
    result: str  # data/results/<result>.json
    read: Callable[[Any], tuple[int, int]]  # that file's parsed JSON -> our (successes, trials)
    chapter: int
    note: str = ""


def _episodes(doc: Any) -> tuple[int, int]:
    """An evaluation (``bcz eval``): successful episodes over all tasks, and episodes."""
    return sum(bool(e["success"]) for e in doc["episodes"]), len(doc["episodes"])


def _arm(arm: str) -> Callable[[Any], tuple[int, int]]:
    """One arm of ``bcz bench learn``."""
    return lambda doc: (int(doc[arm]["successes"]), int(doc[arm]["episodes"]))


def _videos(doc: Any) -> tuple[int, int]:
    """Video accuracy: held-out videos matched to their own task's sentence."""
    return round(doc["video_accuracy"] * doc["val_videos"]), int(doc["val_videos"])

HEADLINES: tuple[Headline, ...] = (
    Headline("App. B single-task check, fixed scene, 40 demos", paper.SIM_SINGLE_TASK["fixed scene, 37 demos"][0],
             "ch4_bench_learn_check", _arm("fixed"), 4,
             "plus DART and DAgger corrective labels; the paper: behaviour cloning, 37 demos"),
    Headline("App. B single-task check, random layouts, 40 demos",
             paper.SIM_SINGLE_TASK["randomised scenes, 40 demos"][0], "ch4_bench_learn_check",
             _arm("random"), 4, "plus DART and DAgger corrective labels"),
    Headline("App. B single-task check, random layouts, 40 demos, behaviour cloning alone",
             paper.SIM_SINGLE_TASK["randomised scenes, 40 demos"][0], "ch4_bench_learn_curve_random_bc_40",
             _arm("random"), 4, "the paper's protocol: plain demonstrations, no corrective labels"),
    Headline("21-task family, one-hot", paper.TRAIN_21_OVERALL["onehot"], "ch4_21task_record_onehot_check",
             _episodes, 5, "the policy of record (attempt 8 + 1 HG-DAgger iteration), temporal ensemble, a seed "
             "a helper chose; the paper's real robots"),
    Headline("21-task family, language", paper.TRAIN_21_OVERALL["language"], "ch4_21task_record_language_check",
             _episodes, 5, "the policy of record (attempt 8: scripted demos alone; its HG-DAgger iteration did no "
             "better), temporal ensemble, a seed a helper chose; the paper's real robots"),
    Headline("21-task family, video-conditioned", paper.TRAIN_21_OVERALL["video"], "ch6_21task_video", _episodes, 6),
    Headline("equal data, bottle task, 100 % expert", paper.ABLATION_HGDAGGER["1task", "expert"][0],
             "ch5_equal_data_1task_expert", _arm("random"), 5, "40 plain demos, bench learn's pixel recipe"),
    Headline("equal data, bottle task, 50 % expert + 50 % HG-DAgger", paper.ABLATION_HGDAGGER["1task", "hgdagger"][0],
             "ch5_equal_data_1task_hgdagger", _arm("random"), 5, "20 demos + 20 HG-DAgger episodes, the oracle's gate"),
    Headline("equal data, 8-task subset, 100 % expert", paper.ABLATION_HGDAGGER["8task", "expert"][0],
             "ch5_equal_data_8task_expert", _arm("random"), 5, "40 plain demos per task, one one-hot pixel policy"),
    Headline("equal data, 8-task subset, 50 % expert + 50 % HG-DAgger", paper.ABLATION_HGDAGGER["8task", "hgdagger"][0],
             "ch5_equal_data_8task_hgdagger", _arm("random"), 5, "20 demos + 20 HG-DAgger episodes per task"),
    Headline("video accuracy, BC-Z encoder", paper.VIDEO_BATCH["task"], "ch6_encoder_bcz",
             _videos, 6, "held-out videos of training tasks, 100 sentences"),
    Headline("zero-shot: 28 held-out tasks, language, 1 distractor", paper.HELDOUT_OVERALL["language_1"],
             "ch7_heldout_1", _episodes, 7),
    Headline("zero-shot: 28 held-out tasks, language, 4-5 distractors", paper.HELDOUT_OVERALL["language_4_5"],
             "ch7_heldout_4-5", _episodes, 7),
)


def verdict(successes: int, trials: int, paper_rate: float) -> str:
    """``"yes"`` (at or above the paper's figure), ``"within noise"`` (below it, but the paper's figure
    lies inside our Wilson 95 % interval) or ``"not yet"``."""
    from bcz_lib.stats import wilson_interval

    if successes >= paper_rate * trials:
        return "yes"
    return "within noise" if wilson_interval(successes, trials)[1] >= paper_rate else "not yet"


def glance_rows(headlines: tuple[Headline, ...] = HEADLINES) -> list[dict[str, Any]]:
    """Each headline with ``ours`` read from its result file (rate, successes, trials, Wilson interval)
    and its :func:`verdict`."""
    from bcz_lib.artifacts import load_result
    from bcz_lib.stats import wilson_interval

    rows = []
    for h in headlines:
        k, n = h.read(load_result(h.result))
        lo, hi = wilson_interval(k, n)
        rows.append({"what": h.what, "paper": h.paper, "ours": k / n, "successes": k, "trials": n,
                     "wilson_low": lo, "wilson_high": hi, "reproduced": verdict(k, n, h.paper),
                     "chapter": h.chapter, "result": f"data/results/{h.result}.json", "note": h.note})
    return rows


def glance_markdown(rows: list[dict[str, Any]] | None = None) -> str:
    """The table in Markdown: result, paper, ours with its interval and trials, the verdict, chapter, notes."""
    rows = glance_rows() if rows is None else rows
    lines = ["| result | paper | ours (95 % interval) | reproduced? | chapter | notes |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['what']} | {100 * r['paper']:.0f} % | {100 * r['ours']:.0f} % "
                     f"({100 * r['wilson_low']:.0f}-{100 * r['wilson_high']:.0f} %, {r['trials']}) "
                     f"| {r['reproduced']} | {r['chapter']} | {r['note']} |")
    return "\n".join(lines)


README_MARKERS = ("<!-- results at a glance: drawn by `bcz info --glance --write-readme` -->",
                  "<!-- end of results at a glance -->")


def readme_block(text: str) -> str:
    """The table between the README's :data:`README_MARKERS` (a clear error if they are missing)."""
    start, end = README_MARKERS
    if start not in text or end not in text:
        raise ValueError(f"the README has no results-at-a-glance block: add the lines {start!r} and {end!r}")
    return text.split(start, 1)[1].split(end, 1)[0].strip()


def readme_is_current(readme: str | Path) -> bool:
    """Whether the README's table is the one the shipped results draw now."""
    return readme_block(Path(readme).read_text()) == glance_markdown()


def write_readme(readme: str | Path) -> None:
    """Redraw the README's table from the shipped results (the rest of the file is kept)."""
    path = Path(readme)
    text = path.read_text()
    readme_block(text)  # the markers are there
    start, end = README_MARKERS
    head, rest = text.split(start, 1)
    tail = rest.split(end, 1)[1]
    path.write_text(f"{head}{start}\n{glance_markdown()}\n{end}{tail}")


__all__ = ["HEADLINES", "Headline", "README_MARKERS", "glance_markdown", "glance_rows", "readme_block",
           "readme_is_current", "write_readme"]
