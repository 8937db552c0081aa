"""Chapter 7's exercise graders: a new command for a held-out task, and whether two policies differ (paper §6.2, §7).

Exercise 7.1 passes a reader's own wording of a held-out task when the
sentence encoder reads it as that task (:func:`bcz_lib.zeroshot.cosine_similarity`
over the 128 task sentences); exercise 7.2 grades a reader's
``policies_differ`` against :func:`bcz_lib.stats.policies_differ`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bcz_lib.exercises import Grade, grade
from bcz_lib.stats import policies_differ
from bcz_lib.tasks import all_tasks, get_task
from bcz_lib.zeroshot import cosine_similarity


def check_new_command(sentence: str, task: str, encoder: Any) -> Grade:
    """Grade a reader's own wording of a held-out ``task`` (chapter 7 exercise 1).

    Passes when ``sentence`` is none of the 128 task sentences (a new command) and
    its embedding is closer to ``task``'s than to any other task's: then the
    policy, which only ever reads the embedding, is being asked for that task.
    """
    name = "a new command for a held-out task"
    if not isinstance(sentence, str) or not sentence.strip():
        return Grade(name, False, "not attempted yet: set `my_command` to a sentence of your own.")
    target = get_task(task).sentence
    sentences = [t.sentence for t in all_tasks()]
    if " ".join(sentence.lower().split()) in sentences:
        return Grade(name, False, f"{sentence!r} is one of the 128 task sentences; reword it.")
    vectors = np.asarray(encoder.embed([sentence, *sentences]), np.float64)
    sims = cosine_similarity(vectors)[0, 1:]
    nearest = sentences[int(np.argmax(sims))]
    if nearest != target:
        return Grade(name, False, f"the encoder reads {sentence!r} as {nearest!r} (cosine {sims.max():.2f}), "
                                  f"not {target!r} ({sims[sentences.index(target)]:.2f}); keep its objects and verb.")
    return Grade(name, True, f"{sentence!r} is closest to {target!r} (cosine {sims.max():.2f}).")


_DIFFER_CASES = [(21, 210, 8, 210), (30, 100, 26, 100), (0, 10, 0, 10), (9, 10, 3, 10), (40, 280, 30, 280),
                 (55, 280, 30, 280), (10, 10, 10, 10)]


def check_policies_differ(answer) -> Grade:  # noqa: ANN001 - any callable
    """Grade a reader's ``policies_differ(k1, n1, k2, n2) -> bool`` at the 5% level (ch 7 exercise 2)."""
    return grade(
        "do two policies differ?", answer, policies_differ, _DIFFER_CASES,
        hint="pool the two rates, p = (k1 + k2) / (n1 + n2); z = (p1 - p2) / sqrt(p (1 - p) (1/n1 + 1/n2)); "
             "they differ when the two-sided p-value erfc(|z| / sqrt 2) is below 0.05.",
    )


__all__ = ["check_new_command", "check_policies_differ"]
