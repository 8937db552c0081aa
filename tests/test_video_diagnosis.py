"""The video-accuracy diagnosis of chapter 6 (paper §5.1, App. E): intervals, correlations, spreads, centroid and
averaged accuracy on toy embeddings whose answers are known, and the whole diagnosis from a tiny encoder."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bcz_lib import video_diagnosis as vd
from bcz_lib import video_encoder as ve
from bcz_lib.stats import wilson_interval

SENTENCES = ("knock the eraser over", "pick up the ceramic cup", "push the eraser across the table",
             "knock the bottle over")


def _table(k: int = 4, d: int = 8) -> np.ndarray:
    return np.eye(d)[:k]  # orthogonal sentence embeddings: every pair at cosine 0


def test_wilson_interval_known_values():
    low, high = wilson_interval(0, 100)
    assert low == 0.0 and high == pytest.approx(0.0370, abs=1e-4)
    low, high = wilson_interval(5, 10)
    assert (low, high) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    low, high = wilson_interval(16, 394)  # the shipped encoder's 4.1 %
    assert low < 16 / 394 < high and high - low < 0.05
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_accuracy_cell_counts_and_interval():
    cell = vd.accuracy_cell([True, False, False, True])
    assert cell["accuracy"] == 0.5 and cell["correct"] == 2 and cell["n"] == 4
    assert (cell["low"], cell["high"]) == wilson_interval(2, 4)
    assert vd.accuracy_cell([])["accuracy"] is None


def test_correlation_pearson_spearman_and_constant():
    x = np.arange(10.0)
    assert vd.correlation(x, 2 * x + 1)["pearson"] == pytest.approx(1.0)
    r = vd.correlation(x, x ** 3)  # monotone, not linear
    assert r["spearman"] == pytest.approx(1.0) and r["pearson"] < 0.95 and r["n"] == 10
    assert vd.correlation(x, -x)["spearman"] == pytest.approx(-1.0)
    assert vd.correlation(x, np.ones(10))["pearson"] is None
    ties = vd.correlation([1, 2, 2, 3], [1, 2, 2, 3])
    assert ties["spearman"] == pytest.approx(1.0)


def test_nearest_other_sentence_and_spread():
    table = np.array([[1.0, 0, 0], [0.8, 0.6, 0], [0, 0.6, 0.8]])
    cos, nearest = vd.nearest_other_sentence(2 * table)  # the scale of a row does not matter
    assert nearest.tolist() == [1, 0, 1] and cos == pytest.approx([0.8, 0.8, 0.36])
    spread = vd.pairwise_spread(table)
    assert spread["min_distance"] == pytest.approx(0.2) and spread["max_distance"] == pytest.approx(1.0)
    assert spread["mean_distance"] == pytest.approx((0.2 + 1.0 + 0.64) / 3)


def test_set_summary_on_perfect_and_shifted_embeddings():
    table = _table()
    truth = np.array([0, 1, 2, 3, 0, 1])
    perfect = vd.set_summary(table[truth], truth, table, SENTENCES)
    assert perfect["accuracy"]["accuracy"] == 1.0 and perfect["top5"]["accuracy"] == 1.0
    assert perfect["cos_own"] == pytest.approx(1.0) and perfect["margin"] == pytest.approx(1.0)
    # every video points at the next task's sentence: wrong, but the own sentence is second
    shifted = table[(truth + 1) % 4] + 0.5 * table[truth]
    res = vd.set_summary(shifted, truth, table, SENTENCES)
    assert res["accuracy"]["correct"] == 0 and res["median_rank"] == 1.0 and res["margin"] < 0
    # task 0 predicted as 1 ("pick up"), 3 ("knock the bottle") as 0 ("knock the eraser"): the skill is right for the latter
    assert res["skill"]["correct"] == 1


def test_centroid_accuracy_separates_tasks_the_sentences_miss():
    rng = np.random.default_rng(0)
    table = _table()
    centres = np.eye(8)[4:8]  # the video clusters lie away from every sentence
    truth = np.repeat(np.arange(4), 5)
    z_ref = centres[truth] + 0.05 * rng.normal(size=(20, 8))
    z = centres[truth] + 0.05 * rng.normal(size=(20, 8))
    assert vd.centroid_accuracy(z_ref, truth, z, truth)["accuracy"] == 1.0
    assert vd.set_summary(z, truth, table, SENTENCES)["accuracy"]["accuracy"] < 0.5
    only_two = vd.centroid_accuracy(z_ref[truth < 2], truth[truth < 2], z, truth)
    assert only_two["n"] == 10 and only_two["candidates"] == 2


def test_averaging_videos_cancels_their_noise():
    rng = np.random.default_rng(1)
    table = _table()
    truth = np.repeat(np.arange(4), 16)
    z = table[truth] + 1.2 * rng.normal(size=(64, 8))
    res = vd.averaged_accuracy(z, truth, table, ks=(1, 16, 32), seed=0)
    assert set(res) == {"1", "16"}  # no task has 32 videos
    assert res["1"]["n"] == 64 and res["16"]["n"] == 4
    assert res["16"]["accuracy"] == 1.0 > res["1"]["accuracy"]


def test_diagnose_embeddings_per_task_and_correlation():
    table = np.array([[1.0, 0, 0, 0], [0.9, np.sqrt(1 - 0.81), 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    truth = np.repeat(np.arange(4), 4)
    # tasks 0 and 1 (sentences at cosine 0.9) are always named task 0; tasks 2 and 3 are right
    z_train = table[np.where(truth == 1, 0, truth)]
    doc = vd.diagnose_embeddings({"human_train": (z_train, truth), "human_val": (z_train, truth)}, table, SENTENCES)
    assert doc["chance"] == 0.25 and doc["sets"]["human_train"]["accuracy"]["accuracy"] == 0.75
    rows = {r["sentence"]: r for r in doc["per_task"]}
    assert rows[SENTENCES[1]]["nearest_sentence"] == SENTENCES[0] and rows[SENTENCES[1]]["train_correct"] == 0
    assert rows[SENTENCES[2]]["train_n"] == 4 and rows[SENTENCES[2]]["val_correct"] == 4
    assert doc["correlation"]["val"]["pearson"] < 0  # the closer the sentence, the lower the accuracy
    assert doc["centroid"]["human_val"]["accuracy"] == 0.75  # tasks 0 and 1 share one embedding
    assert doc["spread"]["sentences"]["min_distance"] == pytest.approx(0.1)
    assert doc["by_closeness"][-1]["val"]["accuracy"] < doc["by_closeness"][0]["val"]["accuracy"]


def test_closeness_bins_only_the_tasks_that_have_videos():
    table = np.array([[1.0, 0, 0, 0], [0.9, np.sqrt(1 - 0.81), 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    truth = np.array([2, 2, 3, 3])  # videos of two of the four candidate tasks only (``--tasks``)
    doc = vd.diagnose_embeddings({"human_val": (table[truth], truth)}, table, SENTENCES)
    assert sum(b["tasks"] for b in doc["by_closeness"]) == 2 and doc["candidates"] == 4
    assert sum(b["val"]["n"] for b in doc["by_closeness"]) == 4


def test_diagnose_runs_a_tiny_encoder_on_video_sets():
    torch.manual_seed(0)
    encoder = ve.VideoEncoder(ve.VideoEncoderConfig(width=8, frame_size=16)).eval()
    rng = np.random.default_rng(0)

    def videos(split: str, per_task: int) -> ve.VideoSet:
        out = ve.VideoSet([], [], [], [], [], [])
        for t, sentence in enumerate(SENTENCES):
            for k in range(per_task):
                out.videos.append(rng.integers(0, 256, (12, 18, 18, 3), dtype=np.uint8))
                out.tasks.append(sentence)
                out.kinds.append("human")
                out.ids.append(10 * t + k)
                out.splits.append(split)
                out.rollouts.append(None)
        return out

    language = {s: v for s, v in zip(SENTENCES, np.random.default_rng(3).normal(size=(4, 384)))}
    doc = vd.diagnose(encoder, {"human_train": videos("train", 3), "human_val": videos("val", 2)}, language,
                      list(SENTENCES))
    assert doc["videos"] == {"human_train": 12, "human_val": 8} and doc["candidates"] == 4
    for name in ("human_train", "human_val"):
        assert 0 <= doc["sets"][name]["accuracy"]["accuracy"] <= 1
    b = doc["bottleneck"]
    assert b["set"] == "human_train" and b["units"] == 32 and len(b["active_share"]) == 32
    assert b["dead"] == sum(a == 0 for a in b["active_share"]) and all(0 <= a <= 1 for a in b["active_share"])
    with torch.no_grad():  # a bias that holds every unit below zero kills them all
        encoder.bottleneck.bias.fill_(-1e6)
    assert vd.bottleneck_activity(encoder, videos("train", 1))["dead"] == 32
    with pytest.raises(ValueError, match="outside the candidates"):
        vd.diagnose(encoder, {"human_val": videos("val", 1)}, language, list(SENTENCES[:2]))


def test_pick_place_parts_counts_object_and_target_apart():
    sentences = ["place apple in red bowl", "place apple in tray", "place pepper in red bowl",
                 "place pepper in purple bowl", "knock the bottle over"]
    truth = np.array([0, 0, 1, 2, 4])
    predicted = np.array([0, 2, 0, 3, 0])  # right; target only; object only; object only; not pick-and-place
    parts = vd.pick_place_parts(predicted, truth, sentences)
    assert parts["videos"] == 4  # the knock-over video does not count
    assert (parts["object"]["correct"], parts["object"]["n"]) == (3, 4)
    assert (parts["target"]["correct"], parts["target"]["n"]) == (2, 4)
    assert parts["object_chance"] == pytest.approx(0.5)  # apple 2/4, pepper 2/4
    assert parts["target_chance"] == pytest.approx((2 + 2 + 1 + 2) / 16)  # per video: red bowl 2/4, tray 1/4
    none = vd.pick_place_parts(np.array([4]), np.array([4]), sentences)
    assert none["videos"] == 0 and none["object"]["accuracy"] is None


def test_diagnosis_sets_take_the_first_human_training_videos_of_each_task(tmp_path):
    from bcz_lib.catalog import Catalog
    from bcz_lib.episodes import write_episode

    from test_episodes import make_episode

    with Catalog(tmp_path / "catalog.sqlite") as cat:
        for i, (task, split) in enumerate([(SENTENCES[0], "train")] * 3 + [(SENTENCES[1], "train")] * 2
                                          + [(SENTENCES[0], "val"), (SENTENCES[1], "val")]):
            path = write_episode(tmp_path / "episodes" / f"{i:03d}.npz",
                                 make_episode(t=5, task=task, kind="human", size=18, seed=i))
            cat.add(path, split=split)
    encoder = ve.VideoEncoder(ve.VideoEncoderConfig(width=8, frame_size=16))
    every = vd.load_diagnosis_sets(encoder, str(tmp_path))
    first = vd.load_diagnosis_sets(encoder, str(tmp_path), human_per_task=2)
    assert (len(every["human_train"]), len(every["human_val"])) == (5, 2) and set(every) == {"human_train", "human_val"}
    assert sorted(first["human_train"].ids) == [1, 2, 4, 5] and len(first["human_val"]) == 2  # ids: catalog order
    one = vd.load_diagnosis_sets(encoder, str(tmp_path), tasks=[SENTENCES[1]])  # an object probe's tasks only
    assert set(one["human_train"].tasks) == set(one["human_val"].tasks) == {SENTENCES[1]}
    assert (len(one["human_train"]), len(one["human_val"])) == (2, 1)
