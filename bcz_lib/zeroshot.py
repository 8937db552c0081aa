"""Zero-shot generalisation: paraphrased commands, the task-embedding geometry, failure analysis (chapter 7; paper §6.2, §7).

BC-Z's headline claim is that a policy trained on 100 tasks performs 24 of 28
*held-out* tasks it never saw a demonstration of, conditioned only on the
sentence (§6.2, ``table:holdouttasks``). Three tools of chapter 7 live here:

1. :data:`PARAPHRASES` -- rewordings of every held-out command ("put the grapes
   into the red bowl" for "place grapes in red bowl"), one close and one far,
   so the chapter can ask what the frozen pretrained sentence encoder buys: a
   policy conditioned on its embedding should treat a close paraphrase like
   the original (§7: "the language model ... generalise to paraphrases").
   :func:`paraphrase_embeddings` turns them into the ``embeddings=`` mapping of
   :func:`bcz_lib.evaluate.evaluate_policy`, which then runs the *original*
   task's scene and success detector while the policy reads the paraphrase.
2. :func:`similarity_order` and :func:`cosine_similarity` -- the 128 task
   sentences ordered by family, then skill (the verb), then sentence, and the
   cosine-similarity matrix of their embeddings (the chapter's figure): held-out
   tasks sit next to the training tasks that share their verb or objects, which
   is what makes zero-shot transfer possible at all.
3. :func:`classify_failure` / :func:`failure_table` -- why a closed-loop episode
   failed, from its :class:`~bcz_lib.evaluate.EpisodeRecord`: it never reached
   the object, a last-centimetre miss (the paper's most common failure, §6.2),
   it moved the wrong object, or it moved the right one but did not finish.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from bcz_lib.conditioning import embedding_table
from bcz_lib.tasks import Task, all_tasks, get_task, heldout_tasks

#: Held-out command -> (a close rewording, a farther one). Written for the book,
#: not from the paper; none of them is a task sentence of the registry.
PARAPHRASES: dict[str, tuple[str, str]] = {
    "place sponge in tray": ("put the sponge into the tray", "drop the yellow scrubber onto the plate"),
    "place grapes in red bowl": ("put the grapes into the red bowl", "move the bunch of grapes to the crimson dish"),
    "place apple in paper cup": ("put the apple into the paper cup", "stick the fruit in the disposable cup"),
    "wipe tray with sponge": ("use the sponge to wipe the tray", "scrub the plate using the yellow scrubber"),
    "place banana in ceramic bowl": ("put the banana into the ceramic bowl", "drop the yellow fruit in the white dish"),
    "place bottle in red bowl": ("put the bottle into the red bowl", "set the flask inside the crimson dish"),
    "place grapes in ceramic bowl": ("put the grapes into the ceramic bowl", "move the bunch of grapes to the white dish"),
    "place bottle in table surface": ("put the bottle down on the table", "set the flask on the tabletop"),
    "place white sponge in purple bowl": ("put the white sponge into the purple bowl",
                                          "drop the pale scrubber in the violet dish"),
    "place white sponge in tray": ("put the white sponge into the tray", "drop the pale scrubber onto the plate"),
    "place apple in ceramic bowl": ("put the apple into the ceramic bowl", "drop the fruit in the white dish"),
    "place bottle in purple bowl": ("put the bottle into the purple bowl", "set the flask inside the violet dish"),
    "place banana in ceramic cup": ("put the banana into the ceramic cup", "stick the yellow fruit in the mug"),
    "place banana on white sponge": ("put the banana on top of the white sponge",
                                     "rest the yellow fruit on the pale scrubber"),
    "place metal cup in red bowl": ("put the metal cup into the red bowl", "set the steel mug inside the crimson dish"),
    "pick up grapes": ("lift the grapes", "grab the bunch of grapes off the table"),
    "pick up apple": ("lift the apple", "grab the fruit off the table"),
    "pick up towel": ("lift the towel", "grab the cloth off the table"),
    "pick up pepper": ("lift the pepper", "grab the vegetable off the table"),
    "pick up bottle": ("lift the bottle", "grab the flask off the table"),
    "pick up the red bowl": ("lift the red bowl", "grab the crimson dish off the table"),
    "drag grapes across the table": ("pull the grapes across the table", "slide the bunch of grapes over the tabletop"),
    "wipe table surface with banana": ("use the banana to wipe the table", "rub the tabletop with the yellow fruit"),
    "wipe tray with white sponge": ("use the white sponge to wipe the tray", "scrub the plate using the pale scrubber"),
    "wipe ceramic bowl with brush": ("use the brush to wipe the ceramic bowl", "sweep the white dish with the bristles"),
    "push purple bowl across the table": ("shove the purple bowl across the table",
                                          "slide the violet dish over the tabletop"),
    "push tray across the table": ("shove the tray across the table", "slide the plate over the tabletop"),
    "push red bowl across the table": ("shove the red bowl across the table", "slide the crimson dish over the tabletop"),
}

#: Family order of the similarity figure: the two training families, then the held-out tasks.
FAMILY_ORDER: tuple[str, ...] = ("21-task", "79-task", "heldout")

#: Failure categories of :func:`classify_failure`, in the order of the chapter's table.
FAILURES: tuple[str, ...] = ("success", "never reached", "last-centimetre miss", "wrong object",
                             "moved, not finished", "arm only", "unstable")

REACH_M = 0.06  # the grip came this close to the object centre: it "reached" it
MOVED_M = 0.01  # an object displaced this much was touched (resting objects drift < 1 mm)


def paraphrase_embeddings(encoder: Any, which: int = 0,
                          tasks: Iterable[str | Task] | None = None) -> dict[str, np.ndarray]:
    """``{held-out sentence: embedding of its paraphrase}`` for ``evaluate_policy(embeddings=...)``.

    ``which`` 0 is the close rewording, 1 the farther one; ``encoder`` is a
    :class:`~bcz_lib.language.SentenceEncoder` (anything with ``embed``).
    """
    if which not in (0, 1):
        raise ValueError(f"which is 0 (close paraphrase) or 1 (far paraphrase), got {which!r}")
    sentences = [get_task(t).sentence for t in (tasks if tasks is not None else heldout_tasks())]
    missing = [s for s in sentences if s not in PARAPHRASES]
    if missing:
        raise KeyError(f"no paraphrase of {missing}: PARAPHRASES covers the 28 held-out tasks")
    return dict(zip(sentences, embedding_table([PARAPHRASES[s][which] for s in sentences], "language", encoder)))


def similarity_order() -> list[Task]:
    """All 128 tasks ordered by family (21-task, 79-task, held-out), then skill, then sentence."""
    return sorted(all_tasks(), key=lambda t: (FAMILY_ORDER.index(t.family), t.skill, t.sentence))


def cosine_similarity(embeddings: np.ndarray) -> np.ndarray:
    """The ``(N, N)`` cosine-similarity matrix of ``(N, D)`` embeddings (rows need not be unit length)."""
    e = np.asarray(embeddings, np.float64)
    norms = np.linalg.norm(e, axis=1, keepdims=True)
    if np.any(norms == 0):
        raise ValueError("an embedding is all zeros: its cosine similarity is undefined")
    e = e / norms
    return np.clip(e @ e.T, -1.0, 1.0)


def nearest_training_tasks(embeddings: Mapping[str, np.ndarray], sentence: str, k: int = 3) -> list[tuple[str, float]]:
    """The ``k`` training tasks whose embeddings are most cosine-similar to ``sentence``'s."""
    train = [s for s in embeddings if get_task(s).family != "heldout" and s != sentence]
    sims = cosine_similarity(np.stack([embeddings[sentence], *[embeddings[s] for s in train]]))[0, 1:]
    best = np.argsort(-sims)[:k]
    return [(train[i], float(sims[i])) for i in best]


def classify_failure(record: Any) -> str:
    """One of :data:`FAILURES` for an :class:`~bcz_lib.evaluate.EpisodeRecord` (or its dict)."""
    r = record if isinstance(record, Mapping) else record.to_dict()
    if r["success"]:
        return "success"
    if r.get("unstable"):
        return "unstable"
    if r.get("object_displacement") is None:
        return "arm only"
    moved = r["object_displacement"] >= MOVED_M
    others = (r.get("other_displacement") or 0.0) >= 3 * MOVED_M
    if moved:
        return "moved, not finished"
    if others:
        return "wrong object"
    closest = r.get("closest_ee_to_object")
    closest = r["ee_to_object"] if closest is None else closest
    return "last-centimetre miss" if closest <= REACH_M else "never reached"


def failure_table(records: Sequence[Any]) -> dict[str, dict[str, int]]:
    """``{skill: {category: count}}`` over ``records`` (every category present, zeros included)."""
    out: dict[str, Counter] = {}
    for r in records:
        d = r if isinstance(r, Mapping) else r.to_dict()
        out.setdefault(get_task(d["task"]).skill, Counter())[classify_failure(d)] += 1
    return {skill: {c: int(counts.get(c, 0)) for c in FAILURES} for skill, counts in sorted(out.items())}


__all__ = ["FAILURES", "FAMILY_ORDER", "PARAPHRASES", "classify_failure", "cosine_similarity", "failure_table",
           "nearest_training_tasks", "paraphrase_embeddings", "similarity_order"]
