"""Tests of chapter 7's zero-shot tools: paraphrases, the embedding geometry, failure analysis (§6.2, §7)."""

from __future__ import annotations

import numpy as np
import pytest

from bcz_lib import zeroshot
from bcz_lib.exercises import ch7
from bcz_lib.tasks import UnknownTaskError, get_task, heldout_tasks


def test_paraphrases_cover_the_heldout_tasks_and_are_new_sentences():
    assert set(zeroshot.PARAPHRASES) == {t.sentence for t in heldout_tasks()}
    for sentence, rewordings in zeroshot.PARAPHRASES.items():
        assert len(set(rewordings)) == 2 and sentence not in rewordings
        for r in rewordings:
            with pytest.raises(UnknownTaskError):
                get_task(r)


class FakeEncoder:
    def embed(self, sentences):
        return np.array([[len(s), s.count(" "), 1.0] for s in sentences], np.float32)


def test_paraphrase_embeddings_map_each_task_to_its_rewording():
    emb = zeroshot.paraphrase_embeddings(FakeEncoder(), which=1, tasks=["pick up apple"])
    far = zeroshot.PARAPHRASES["pick up apple"][1]
    np.testing.assert_array_equal(emb["pick up apple"], [len(far), far.count(" "), 1.0])
    assert len(zeroshot.paraphrase_embeddings(FakeEncoder())) == 28
    with pytest.raises(ValueError, match="which"):
        zeroshot.paraphrase_embeddings(FakeEncoder(), which=2)
    with pytest.raises(KeyError, match="no paraphrase"):
        zeroshot.paraphrase_embeddings(FakeEncoder(), tasks=["pick up the ceramic cup"])


def test_similarity_order_groups_families_then_skills():
    order = zeroshot.similarity_order()
    assert len(order) == 128 and len({t.sentence for t in order}) == 128
    keys = [(zeroshot.FAMILY_ORDER.index(t.family), t.skill) for t in order]
    assert keys == sorted(keys)
    assert [t.family for t in order[:21]] == ["21-task"] * 21 and order[-1].family == "heldout"


def test_cosine_similarity():
    e = np.array([[1.0, 0.0], [2.0, 0.0], [0.0, 3.0], [-1.0, 0.0]])
    s = zeroshot.cosine_similarity(e)
    np.testing.assert_allclose(s, s.T)
    np.testing.assert_allclose(np.diag(s), 1.0)
    assert s[0, 1] == pytest.approx(1.0) and s[0, 2] == pytest.approx(0.0) and s[0, 3] == pytest.approx(-1.0)
    with pytest.raises(ValueError, match="all zeros"):
        zeroshot.cosine_similarity(np.zeros((2, 3)))


def test_nearest_training_tasks_skip_heldout_and_itself():
    emb = {"pick up apple": np.array([1.0, 0.0]), "pick up the ceramic cup": np.array([0.9, 0.1]),
           "knock the bottle over": np.array([0.0, 1.0]), "pick up grapes": np.array([1.0, 0.0])}
    near = zeroshot.nearest_training_tasks(emb, "pick up apple", k=2)
    assert [s for s, _ in near] == ["pick up the ceramic cup", "knock the bottle over"]


def record(**kw):
    base = dict(task="place grapes in red bowl", success=False, unstable=False, ee_to_object=0.2,
                closest_ee_to_object=0.2, object_displacement=0.0, other_displacement=0.0)
    return {**base, **kw}


@pytest.mark.parametrize("kw, expected", [
    ({"success": True}, "success"),
    ({"unstable": True}, "unstable"),
    ({}, "never reached"),
    ({"closest_ee_to_object": 0.03}, "last-centimetre miss"),
    ({"other_displacement": 0.08}, "wrong object"),
    ({"object_displacement": 0.05, "other_displacement": 0.08}, "moved, not finished"),
    ({"task": "move the arm in a circular motion", "object_displacement": None}, "arm only"),
    ({"closest_ee_to_object": None, "ee_to_object": 0.02}, "last-centimetre miss"),
])
def test_classify_failure(kw, expected):
    assert zeroshot.classify_failure(record(**kw)) == expected


def test_failure_table_counts_per_skill():
    table = zeroshot.failure_table([record(), record(success=True), record(task="pick up apple")])
    assert table["pick-place"]["never reached"] == 1 and table["pick-place"]["success"] == 1
    assert table["grasp"]["never reached"] == 1 and set(table["grasp"]) == set(zeroshot.FAILURES)


def test_check_new_command_grades_a_rewording():
    from bcz_lib.language import SentenceEncoder

    enc = SentenceEncoder()
    assert ch7.check_new_command("put the grapes into the red bowl", "place grapes in red bowl", enc).passed
    assert not ch7.check_new_command("place grapes in red bowl", "place grapes in red bowl", enc).passed
    wrong = ch7.check_new_command("put the apple in the paper cup", "place grapes in red bowl", enc)
    assert not wrong.passed and "place apple in paper cup" in wrong.message
    assert "not attempted" in ch7.check_new_command("", "place grapes in red bowl", enc).message
