"""Every chapter's exercises: the reference solution passes its check, the empty stub fails it
with a helpful message, and a plausible wrong answer fails too (the book's convention)."""

from __future__ import annotations

import pytest

from bcz_lib import catalog as catalogs
from bcz_lib import labels, policy, stats, success
from bcz_lib.collect import collect
from bcz_lib.exercises import ch0, ch1, ch2, ch3, ch4, ch7
from bcz_lib.sim import motion


def stub(*_args, **_kwargs):
    raise NotImplementedError


@pytest.mark.parametrize(
    "check, reference",
    [
        (ch0.check_success_rate, stats.success_rate),
        (ch0.check_episodes_behind, stats.episodes_behind),
        (ch1.check_knocked_over, success.knocked_over),
        (ch1.check_reach, lambda env, target: motion.move_to(env, target, 0.0)),
        (ch3.check_adaptive_horizons, labels.adaptive_horizons),
        (ch3.check_action_targets, labels.action_targets),
        (ch4.check_film, policy.film),
        (ch4.check_bc_loss, lambda o, t, m: policy.bc_loss(o, t, m)["loss"]),
        (ch3.check_still_fraction, labels.still_fraction),
        (ch4.check_first_per_task, ch4.first_ids),
        (ch7.check_policies_differ, stats.policies_differ),
    ],
    ids=["0.1 success rate", "0.2 episodes", "1.1 knock over", "1.2 reach", "3.1 horizons", "3.2 targets",
         "4.1 film", "4.2 bc loss", "3.4 still labels", "4.3 first per task", "7.2 policies differ"],
)
def test_reference_passes_and_stub_fails(check, reference):
    assert check(reference).passed
    grade = check(stub)
    assert not grade.passed and "not attempted" in grade.message


def test_wrong_label_and_subset_answers_are_caught():
    import numpy as np

    def diff_to_first(q, g, jt, gt):  # compares with the first state, not the next one
        return float(np.mean([np.linalg.norm(q[t + 1] - q[0]) <= jt for t in range(len(q) - 1)]))

    assert not ch3.check_still_fraction(diff_to_first).passed
    assert not ch4.check_first_per_task(lambda pairs, n: [i for i, _ in pairs][:n]).passed


def test_wrong_knock_over_is_caught():
    grade = ch1.check_knocked_over(lambda start, now: now.tilt > 1.0)
    assert not grade.passed and "start tilt" in grade.message


@pytest.fixture(scope="module")
def small_catalog(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    collect(["knock the bottle over", "pick up the ceramic cup"], 4, out, workers=1, expert="stand-in",
            image_size=32, seed=3, mislabel_rate=0.5, max_steps=6, progress=False)
    return catalogs.Catalog(out / "catalog.sqlite")


def test_sql_exercise(small_catalog):
    assert ch2.check_success_by_operator(small_catalog, ch2.SUCCESS_BY_OPERATOR_SQL).passed
    assert not ch2.check_success_by_operator(small_catalog, "\n-- your query here\n").passed
    assert "failed" in ch2.check_success_by_operator(small_catalog, "SELEC nonsense").message
    unordered = "SELECT operator, COUNT(*), AVG(success) FROM episodes WHERE kind='expert' GROUP BY operator ORDER BY operator DESC"
    assert not ch2.check_success_by_operator(small_catalog, unordered).passed


def test_mislabel_exercise(small_catalog):
    assert catalogs.mislabelled_episodes(small_catalog), "the fixture should contain mislabels"
    assert ch2.check_mislabelled(small_catalog, catalogs.mislabelled_episodes).passed
    assert "not attempted" in ch2.check_mislabelled(small_catalog, stub).message
    assert not ch2.check_mislabelled(small_catalog, lambda c: []).passed


def test_wrong_film_and_loss_are_caught():
    import torch

    assert not ch4.check_film(lambda h, gb: gb[:, : h.shape[1], None, None] * h).passed  # forgot the 1 + and beta
    unweighted = lambda o, t, m: sum(v for k, v in policy.bc_loss(o, t, m).items() if k != "loss")  # noqa: E731
    grade = ch4.check_bc_loss(unweighted)
    assert not grade.passed and "100 / 10 / 0.5" in grade.message
    assert torch.is_tensor(policy.bc_loss(*ch4.loss_cases()[0])["loss"])
