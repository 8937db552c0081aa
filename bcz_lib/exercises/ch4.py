"""Chapter 4's exercise graders: a FiLM layer, the weighted BC loss, the first demos of each task (paper §5.3, App. D).

Exercise 4.1 grades a reader's ``film`` against :func:`bcz_lib.policy.film`,
4.2 their loss against :func:`bcz_lib.policy.bc_loss`, and 4.3 their
``first_per_task`` against :func:`bcz_lib.dataset.first_per_task` (through
:func:`first_ids`, its form on ``(id, task)`` pairs).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from bcz_lib.dataset import first_per_task
from bcz_lib.exercises import Grade, grade
from bcz_lib.policy import bc_loss, film


def _film_cases() -> list[tuple[torch.Tensor, torch.Tensor]]:
    g = torch.Generator().manual_seed(4)
    cases = [(torch.randn(2, 3, 4, 4, generator=g), torch.zeros(2, 6))]  # gamma = beta = 0: identity
    cases += [(torch.randn(b, c, 3, 5, generator=g), torch.randn(b, 2 * c, generator=g)) for b, c in ((1, 2), (3, 4))]
    return cases


def check_film(answer: Any) -> Grade:
    """Grade a reader's ``film(h, gamma_beta)`` (chapter 4 exercise 4.1) against :func:`film`.

    ``h`` is ``(B, C, H, W)``, ``gamma_beta`` is ``(B, 2C)`` with gamma first.
    """
    return grade("a FiLM layer", lambda h, gb: answer(h, gb).detach().numpy(), lambda h, gb: film(h, gb).numpy(),
                 _film_cases(), atol=1e-5,
                 describe=lambda h, gb: f"(h of shape {tuple(h.shape)}, gamma_beta of shape {tuple(gb.shape)})",
                 hint="split gamma_beta into gamma (first C) and beta (last C), reshape each to (B, C, 1, 1), "
                      "and return (1 + gamma) * h + beta.")


def loss_cases() -> list[tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]]:
    g = torch.Generator().manual_seed(5)
    cases = []
    for b, length in ((2, 3), (4, 10)):
        outputs = {"xyz": torch.randn(b, 10, 3, generator=g) * 2, "axis_angle": torch.randn(b, 10, 3, generator=g),
                   "gripper": torch.randn(b, 10, 1, generator=g)}
        targets = torch.cat([torch.randn(b, length, 6, generator=g), torch.rand(b, length, 1, generator=g)], -1)
        mask = torch.rand(b, length, generator=g) > 0.3
        mask[:, 0] = True
        cases.append((outputs, targets, mask))
    return cases


def check_bc_loss(answer: Any) -> Grade:
    """Grade a reader's ``loss(outputs, targets, mask) -> scalar`` (chapter 4 exercise 4.2) against :func:`bc_loss`."""
    return grade("the weighted BC loss", lambda o, t, m: float(answer(o, t, m)), lambda o, t, m: float(bc_loss(o, t, m)["loss"]),
                 loss_cases(), atol=1e-4,
                 describe=lambda o, t, m: f"(a batch of {t.shape[0]} with {t.shape[1]} trajectory steps, "
                                          f"{int(m.sum())} unmasked)",
                 hint="Huber (delta 1) averaged over the 3 xyz and the 3 axis-angle components, BCE-with-logits "
                      "on the gripper, each averaged over unmasked (sample, step) pairs, weighted 100 / 10 / 0.5.")


def first_ids(pairs: Sequence[tuple[int, str]], n: int) -> list[int]:
    """:func:`~bcz_lib.dataset.first_per_task` on ``(id, task)`` pairs: the ids kept, in order (the exercise's reference)."""
    return [r["id"] for r in first_per_task([{"id": i, "task": t} for i, t in sorted(pairs)], n)]


def check_first_per_task(answer: Any) -> Grade:
    """Chapter 4's demo-count exercise: grade a reader's ``first_per_task(pairs, n) -> ids``.

    ``pairs`` are ``(episode id, task)`` in id order; the answer keeps the
    first ``n`` ids of every task, in id order, so that 40 demos are a subset
    of 200 (the ablation then varies only the count).
    """
    rng = np.random.default_rng(4)
    cases: list[tuple[Any, ...]] = [([(0, "a"), (1, "b"), (2, "a"), (3, "a")], 1),
                                    ([(0, "a"), (1, "b"), (2, "a"), (3, "b")], 2),
                                    ([(5, "a"), (7, "a"), (9, "a")], 3)]
    for n in (2, 5, 10):  # shuffled episodes, every task with a few more than n
        tasks = rng.permutation(np.repeat(["cup", "bowl", "bottle"], [n + 1, n + 3, n + 6]))
        cases.append(([(i, str(t)) for i, t in enumerate(tasks)], n))
    return grade("first_per_task", answer, first_ids, cases,
                 hint="walk the pairs in order, counting per task, and keep an id while its task's count is below n.")


__all__ = ["check_bc_loss", "check_film", "check_first_per_task", "first_ids", "loss_cases"]
