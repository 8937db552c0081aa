"""Task embeddings: the frozen sentence encoder, its cache, one-hot ids, training noise (chapter 4; paper §5.2)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bcz_lib.conditioning import one_hot
from bcz_lib.language import EMBEDDING_DIM, SentenceEncoder, noisy

SENTENCES = ["place the bottle in the ceramic bowl", "put the bottle into the ceramic bowl",
             "what a lovely sunny afternoon", "knock the bottle over"]


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("sentence-cache")


@pytest.fixture(scope="module")
def encoder(cache_dir):
    return SentenceEncoder(cache_dir=cache_dir)


def test_embeddings_are_unit_384d_and_sensible(encoder):
    v = encoder.embed(SENTENCES)
    assert v.shape == (4, EMBEDDING_DIM) and v.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-5)
    sim = v @ v.T
    assert sim[0, 1] > 0.9  # a paraphrase
    assert sim[0, 1] > sim[0, 3] > sim[0, 2]  # same objects, other task > unrelated sentence
    assert sim[0, 2] < 0.3


def test_cache_hit_skips_the_model(encoder, cache_dir):
    encoder.embed(SENTENCES)
    calls = encoder.model_calls
    again = encoder.embed(SENTENCES[::-1])
    assert encoder.model_calls == calls  # second call: no forward pass
    np.testing.assert_array_equal(again[0], encoder.embed(SENTENCES[3])[0])
    # a fresh encoder on the same folder reads the .npz and never loads the model
    fresh = SentenceEncoder(cache_dir=cache_dir)
    np.testing.assert_array_equal(fresh.embed(SENTENCES), encoder.embed(SENTENCES))
    assert fresh.model_calls == 0 and fresh._model is None
    # an unseen sentence is embedded on the fly and cached
    new = "pick up the ceramic cup"
    assert not encoder.cached(new)
    encoder.embed([new, SENTENCES[0]])
    assert encoder.model_calls == calls + 1 and encoder.cached(new)
    assert SentenceEncoder(cache_dir=cache_dir).cached(new)


def test_memory_only_cache_writes_nothing(tmp_path, encoder, monkeypatch):
    monkeypatch.setenv("BCZ_CACHE_DIR", str(tmp_path))
    mem = SentenceEncoder(cache_dir=False)
    mem._tokenizer, mem._model = encoder._tokenizer, encoder._model  # share the loaded model
    mem.embed("a sentence")
    assert list(tmp_path.iterdir()) == []


def test_one_hot():
    v = one_hot(3)
    assert v.shape == (100,) and v.dtype == np.float32 and v[3] == 1 and v.sum() == 1
    m = one_hot([0, 99], n=100)
    assert m.shape == (2, 100) and m[1, 99] == 1
    with pytest.raises(ValueError):
        one_hot(100)


def test_noisy_embedding():
    z = torch.zeros(2000, 384)
    a = noisy(z, 0.1, torch.Generator().manual_seed(0))
    assert a.dtype == torch.float32 and a.shape == z.shape
    assert a.std().item() == pytest.approx(0.1, rel=0.02)
    assert torch.equal(a, noisy(z, 0.1, torch.Generator().manual_seed(0)))
    assert torch.equal(noisy(np.ones((2, 3), np.float32), 0.0), torch.ones(2, 3))
