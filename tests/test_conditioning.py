"""bcz_lib.conditioning: the allowed values, one-hot rows, task vectors and the one embedding-table builder."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from bcz_lib import conditioning
from bcz_lib.conditioning import (CONDITIONINGS, ONEHOT_SIZE, TaskVectors, check_conditioning, embedding_table,
                                  infer_conditioning, one_hot)
from bcz_lib.tasks import heldout_tasks, task_index, train_tasks

TASKS = [t.sentence for t in train_tasks()[:3]]
HELDOUT = heldout_tasks()[0].sentence


class StubEncoder:
    """A sentence encoder that records what it was asked (8-d, deterministic)."""

    def __init__(self) -> None:
        self.calls: list[list[str]] = []

    def embed(self, sentences):
        self.calls.append(list(sentences))
        return np.stack([np.full(8, len(s), np.float32) for s in sentences])


def test_check_conditioning_names_the_allowed_values():
    assert CONDITIONINGS == ("language", "onehot", "video")
    for value in CONDITIONINGS:
        assert check_conditioning(value) == value
    with pytest.raises(ValueError, match="'language', 'onehot', 'video', got 'one-hot'"):
        check_conditioning("one-hot")
    with pytest.raises(ValueError, match="conditioning must be one of"):
        embedding_table(TASKS, "sentence")


def test_onehot_table():
    table = embedding_table(TASKS, "onehot")
    assert table.shape == (3, ONEHOT_SIZE) == (3, 100) and table.dtype == np.float32
    assert [int(np.argmax(row)) for row in table] == [task_index(s) for s in TASKS] and table.sum() == 3
    np.testing.assert_array_equal(one_hot(task_index(TASKS[1])), table[1])
    with pytest.raises(ValueError, match="held-out"):
        embedding_table([TASKS[0], HELDOUT], "onehot")


def test_language_table_uses_the_sentence_encoder(monkeypatch):
    import bcz_lib.language

    stub = StubEncoder()
    monkeypatch.setattr(bcz_lib.language, "SentenceEncoder", lambda: stub)
    table = embedding_table(TASKS + [HELDOUT], "language")  # held-out sentences have a language embedding
    assert stub.calls == [TASKS + [HELDOUT]]
    assert table.shape == (4, 8) and table.dtype == np.float32 and table[0, 0] == len(TASKS[0])
    mine = StubEncoder()
    np.testing.assert_array_equal(embedding_table(TASKS, "language", mine), table[:3])  # a given encoder is used
    assert mine.calls == [TASKS] and len(stub.calls) == 1


def test_video_needs_task_vectors(tmp_path):
    with pytest.raises(ValueError, match="video conditioning needs embeddings.*TaskVectors"):
        embedding_table(TASKS, "video")
    rng = np.random.default_rng(0)
    vectors = TaskVectors({s: rng.standard_normal(5) for s in TASKS}, {"per_task": 10})
    table = embedding_table(TASKS[::-1], "video", vectors)
    assert table.shape == (3, 5) and np.allclose(table[0], vectors[TASKS[-1]])
    with pytest.raises(KeyError, match="no task vector"):
        embedding_table([HELDOUT], "video", vectors)
    loaded = TaskVectors.load(vectors.save(tmp_path / "vectors.npz"))
    assert loaded.dim == 5 and loaded.info["per_task"] == 10 and loaded.info["format"] == conditioning.VECTORS_FORMAT
    assert all(np.allclose(loaded[s], vectors[s]) for s in TASKS)
    np.savez(tmp_path / "other.npz", sentences=np.array(TASKS), vectors=np.zeros((3, 5)),
             info=np.array('{"format": "x"}'))
    with pytest.raises(ValueError, match="not a task-vector file"):
        TaskVectors.load(tmp_path / "other.npz")


def test_mapping_and_callable_sources():
    mapping = {s: np.full((1, 4), i, np.float32) for i, s in enumerate(TASKS)}
    assert embedding_table(TASKS, "video", mapping).shape == (3, 4)
    with pytest.raises(KeyError, match="no video embedding"):
        embedding_table([HELDOUT], "video", mapping)
    table = embedding_table(TASKS, "language", lambda sentences: np.ones((len(sentences), 6)))
    assert table.shape == (3, 6) and table.dtype == np.float32


def test_infer_conditioning():
    class Config:
        embedding_dim = 100

    assert infer_conditioning(Config(), {}) == "onehot"
    assert infer_conditioning(Config(), {"conditioning": "video"}) == "video"
    Config.embedding_dim = 384
    assert infer_conditioning(Config(), {"conditioning": "unknown"}) == "language"


def test_conditioning_sits_below_training_and_video():
    """Importing the embeddings' owner loads none of the modules that use it (no import loop)."""
    code = ("import sys, bcz_lib.conditioning, bcz_lib.train; "
            "print(' '.join(m for m in ('bcz_lib.video_encoder', 'bcz_lib.evaluate', 'bcz_lib.dagger') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == ""
