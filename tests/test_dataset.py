"""Tests of the training dataset and its loader (chapter 3; paper §5.2, App. C).

Catalogs are tiny stand-in-expert collections (bcz_lib.collect.StandInExpert,
32 px, a dozen steps) built once per module in a temp dir; one of them also
holds 'heldout-eval' episodes of a held-out task, catalogued beside the
training episodes, to prove none of them can enter a training set.
"""

from __future__ import annotations

import os
import shutil

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from bcz_lib.policy import normalize_actions
from bcz_lib.augment import AugmentConfig  # noqa: E402
from bcz_lib.catalog import Catalog  # noqa: E402
from bcz_lib.collect import collect  # noqa: E402
from bcz_lib.conditioning import embedding_table  # noqa: E402
from bcz_lib.batches import Loader  # noqa: E402
from bcz_lib.dataset import DatasetError, HeldoutTaskError, TrainingSet, resolve_tasks  # noqa: E402
from bcz_lib.labels import labels_for_episode  # noqa: E402
from bcz_lib.tasks import heldout_tasks, is_heldout, task_index  # noqa: E402

T1, T2 = "pick up the ceramic cup", "knock the bottle over"
HELDOUT = heldout_tasks()[0].sentence
FAST = dict(expert="stand-in", max_steps=12, image_size=32, progress=False)


@pytest.fixture(scope="module")
def catalog_dir(tmp_path_factory):
    """3 + 3 training episodes of two tasks, plus 2 'heldout-eval' episodes of a held-out task, one catalog."""
    root = tmp_path_factory.mktemp("ds")
    out = root / "demos"
    collect([T1, T2], 3, out, seed=1, **FAST)
    side = root / "heldout"
    collect([HELDOUT], 2, side, seed=2, **FAST)
    (out / "heldout").mkdir()
    with Catalog(out) as cat:
        for p in sorted((side / "episodes").glob("*.npz")):
            shutil.copy(p, out / "heldout" / p.name)
            cat.add(out / "heldout" / p.name, split="heldout-eval")
        assert cat.query("SELECT COUNT(*) FROM episodes WHERE split = 'heldout-eval'")[0][0] == 2
    return out


@pytest.fixture(scope="module")
def data(catalog_dir):
    return TrainingSet.from_catalog(catalog_dir, success=None)  # stand-in episodes are failures


def test_states_images_and_targets_match_the_labels(catalog_dir, data):
    assert set(data.sentences) == {T1, T2} and data.num_episodes == 6
    assert data.images.dtype == np.uint8 and data.images.shape[1:] == (32, 32, 3)
    assert data.trajectory.shape == (len(data), 10, 7) and data.mask.shape == (len(data), 10)
    assert data.trajectory.dtype == np.float32 and data.mask.dtype == bool
    assert np.all(data.mask[:, 0])  # every kept state has its current action
    assert list(data.task_id[:1]) == [task_index(data.sentence(0))]
    with Catalog(catalog_dir) as cat:  # one state checked against labels_for_episode on the raw episode
        i = len(data) // 2
        s = data.sample(i)
        episode = cat.load(s["episode_id"])
        targets = labels_for_episode(episode)
        np.testing.assert_array_equal(s["image"], episode.images[s["step"]])
        np.testing.assert_array_equal(s["trajectory"], targets.trajectory[s["step"]])
        np.testing.assert_array_equal(s["mask"], targets.trajectory_mask[s["step"]])
        assert s["sentence"] == episode.metadata["task"]
        assert len(data) == sum(int(labels_for_episode(cat.load(int(e))).keep.sum()) for e in data.episode_ids)


def test_fixed_labels_and_resized_storage(catalog_dir, data):
    fixed = TrainingSet.from_catalog(catalog_dir, success=None, labels="fixed", n=3, image_size=40)
    assert fixed.images.shape[1:] == (40, 40, 3)
    assert len(fixed) < len(data)  # N = 3 leaves the last three states of each episode without a label
    assert fixed.info["labels"] == "fixed"


def test_heldout_tasks_never_enter_a_training_set(catalog_dir, data):
    assert not any(is_heldout(s) for s in data.sentences)  # the default query skips 'heldout-eval'
    with pytest.raises(HeldoutTaskError, match="held-out"):
        TrainingSet.from_catalog(catalog_dir, tasks=[T1, HELDOUT], success=None)
    with pytest.raises(HeldoutTaskError, match=HELDOUT):
        TrainingSet.from_catalog(catalog_dir, success=None, split="heldout-eval")
    with pytest.raises(HeldoutTaskError, match=HELDOUT):
        TrainingSet.from_catalog(catalog_dir, success=None, split=None)  # any split: the held-out rows are refused
    with pytest.raises(HeldoutTaskError):
        resolve_tasks(HELDOUT)
    with pytest.raises(ValueError, match="held-out"):  # a held-out task has no one-hot id
        embedding_table([T1, HELDOUT], "onehot")
    with pytest.raises(AssertionError, match="held-out"):  # even a hand-made set cannot hold one
        TrainingSet(**{**data.__dict__, "sentences": (T1, HELDOUT)})


def test_filters_and_clear_errors(catalog_dir, tmp_path):
    only = TrainingSet.from_catalog(catalog_dir, tasks=T1, success=None)
    assert only.sentences == (T1,) and only.num_episodes == 3
    with pytest.raises(DatasetError, match="bcz collect"):  # stand-in episodes all failed
        TrainingSet.from_catalog(catalog_dir)
    with pytest.raises(DatasetError, match="bcz collect"):
        TrainingSet.from_catalog(tmp_path / "nowhere")
    with pytest.raises(DatasetError, match="bcz collect"):
        TrainingSet.from_catalog(catalog_dir, kind="hgdagger", success=None)


def test_episodes_per_task_keeps_the_first_ones_and_refuses_too_few(catalog_dir):
    from bcz_lib.dataset import select_episodes

    every = select_episodes(catalog_dir, success=None)
    two = select_episodes(catalog_dir, success=None, per_task=2)
    assert [r["id"] for r in two] == [r["id"] for r in every if r["id"] in {x["id"] for x in two}]
    for t in (T1, T2):  # the first two of each task, by id: 2 demos are a subset of 3
        assert [r["id"] for r in two if r["task"] == t] == [r["id"] for r in every if r["task"] == t][:2]
    assert TrainingSet.from_catalog(catalog_dir, success=None, per_task=1).num_episodes == 2
    with pytest.raises(DatasetError, match="only 3 of"):
        select_episodes(catalog_dir, success=None, per_task=4)
    with pytest.raises(DatasetError, match="at least 1"):
        select_episodes(catalog_dir, success=None, per_task=0)


def test_split_is_by_episode_seeded_and_shares_images(data):
    train, val = data.split(0.34, seed=0)
    assert len(train) + len(val) == len(data)
    assert not set(train.episode) & set(val.episode)
    assert set(data.task_slot[val.image_index]) == {0, 1}  # every task contributes a validation episode
    again, _ = data.split(0.34, seed=0)
    np.testing.assert_array_equal(train.image_index, again.image_index)
    other, _ = data.split(0.34, seed=5)
    assert train.images is data.images and other.images is data.images
    assert len(data.split(0.0)[1]) == 0


class _StubEncoder:
    """A stand-in for SentenceEncoder (no model load in tests): a fixed random vector per sentence."""

    def embed(self, sentences):
        return np.stack([np.random.default_rng(abs(hash(s)) % 2**32).standard_normal(16).astype(np.float32)
                         for s in sentences])


def test_embedding_tables(data):
    onehot = embedding_table(data.sentences, "onehot")
    assert onehot.shape == (2, 100) and onehot[0, task_index(data.sentences[0])] == 1 and onehot.sum() == 2
    lang = embedding_table(data.sentences, "language", _StubEncoder())
    assert lang.shape == (2, 16) and lang.dtype == np.float32


def test_loader_batches_are_tensors_and_a_function_of_seed_and_step(data):
    table = embedding_table(data.sentences, "onehot")
    aug = AugmentConfig(out_size=32)
    with Loader(data, table, 8, augment=aug, seed=3, prefetch=2) as loader:
        stream = [next(loader) for _ in range(3)]
    b = stream[0]
    assert b.images.shape == (8, 3, 32, 32) and b.images.dtype == torch.float32
    assert b.targets.shape == (8, 10, 7) and b.mask.shape == (8, 10) and b.mask.dtype == torch.bool
    assert b.embedding.shape == (8, 100) and b.task_id.dtype == torch.long
    np.testing.assert_array_equal(b.targets.numpy(), normalize_actions(data.trajectory[b.index.numpy()]))  # policy units
    np.testing.assert_array_equal(b.task_id.numpy(), data.task_id[b.index.numpy()])
    clean = table[data.task_slot[b.index.numpy()]]
    assert 0.05 < float((b.embedding - torch.from_numpy(clean)).std()) < 0.2  # N(0, 0.1) noise
    resumed = Loader(data, table, 8, augment=aug, seed=3, start=2, prefetch=0)  # a run resumed at step 2
    c = next(resumed)
    for name in ("images", "embedding", "targets", "mask", "index"):
        assert torch.equal(getattr(c, name), getattr(stream[2], name)), name
    assert not torch.equal(Loader(data, table, 8, augment=aug, seed=4).batch(0).index, b.index)
    ev = Loader(data, table, 8, augment=aug, train=False, prefetch=0)
    assert torch.equal(ev.batch(0).embedding, torch.from_numpy(table[data.task_slot[ev.indices(0)]]))  # no noise
    seen = torch.cat([x.index for x in ev.sequential()])
    assert torch.equal(seen, torch.arange(len(data)))


def test_takeover_share_fills_that_share_of_every_batch_from_takeover_states(data):
    from dataclasses import replace

    assert data.episode_kind == ("expert",) * data.num_episodes  # from_catalog records each episode's kind
    table = embedding_table(data.sentences, "onehot")
    with pytest.raises(DatasetError, match="both take-over states"):
        Loader(data, table, 16, takeover_share=0.25, prefetch=0)  # no HG-DAgger episode at all
    with pytest.raises(DatasetError, match="does not know its episodes' kinds"):
        Loader(replace(data, episode_kind=()), table, 16, takeover_share=0.25, prefetch=0)
    mixed = replace(data, episode_kind=("hgdagger",) + data.episode_kind[1:])  # episode 0 becomes a take-over
    takeovers = np.flatnonzero(data.episode == 0)
    np.testing.assert_array_equal(mixed.takeover_rows(), takeovers)
    loader = Loader(mixed, table, 16, seed=2, takeover_share=0.25, balanced=True, prefetch=0)
    for step in range(5):
        rows = loader.indices(step)
        assert len(rows) == 16 and np.isin(rows, takeovers).sum() == 4  # round(0.25 * 16), the rest elsewhere
        np.testing.assert_array_equal(rows, loader.indices(step))
    from bcz_lib.batches import _batch_seed

    plain = Loader(mixed, table, 16, seed=2, prefetch=0)  # no share: the uniform draw it always was
    np.testing.assert_array_equal(plain.indices(3),
                                  np.random.default_rng(_batch_seed(2, 3)).integers(0, len(mixed), size=16))
    with pytest.raises(DatasetError, match=r"takeover_share must be in \(0, 1\)"):
        Loader(mixed, table, 16, takeover_share=1.0, prefetch=0)
    with pytest.raises(DatasetError, match="is 0 states"):  # round(0.01 * 16) would leave no take-over
        Loader(mixed, table, 16, takeover_share=0.01, prefetch=0)


def test_task_balanced_sampling(catalog_dir):
    data = TrainingSet.from_catalog(catalog_dir, success=None)
    keep = (data.task_slot == 0) | (np.arange(len(data)) % 6 == 0)  # task 1 down to about 1/6 of its states
    skewed = data.subset(keep)
    table = embedding_table(skewed.sentences, "onehot")
    rows = [Loader(skewed, table, 256, seed=s, balanced=b).indices(0) for b in (False, True) for s in (0, 1)]
    frac = [float(np.mean(skewed.task_slot[r] == 1)) for r in rows]
    assert frac[0] < 0.3 and frac[1] < 0.3  # uniform over states: the rare task is rare
    assert 0.4 < frac[2] < 0.6 and 0.4 < frac[3] < 0.6  # balanced: half the batch
