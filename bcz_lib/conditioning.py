"""What a task embedding is: a one-hot id, a sentence or a video task vector (chapters 4 and 6; paper §5.1-5.2, §6, App. E).

BC-Z's policy reads the task only through an embedding ``z``, which FiLM turns
into per-block scales and shifts (§5.3). The paper compares three ways to make
``z`` (``table:traintasks``, ``table:holdouttasks``):

* ``"onehot"`` -- a one-hot id over the 100 training tasks (the ablation of §6):
  :func:`one_hot` of :func:`bcz_lib.tasks.task_index`, :data:`ONEHOT_SIZE` wide.
  Held-out tasks have no id, so one-hot conditioning cannot even be asked about
  them.
* ``"language"`` -- the frozen pretrained sentence encoder of the command
  (§5.2; :class:`bcz_lib.language.SentenceEncoder`, 384-d).
* ``"video"`` -- a task vector: the L2-normalised mean video-encoder embedding
  of 10 videos of the task (App. E, ``taskToVec``). :class:`TaskVectors` holds
  them and owns their ``.npz`` file format; :func:`bcz_lib.video_embeddings.compute_task_vectors`
  makes them (chapter 6).

Read top to bottom:

1. :data:`CONDITIONINGS` and :func:`check_conditioning` -- the allowed values,
   checked in one place with an error that names them; :func:`infer_conditioning`
   reads a checkpoint's.
2. :func:`one_hot` -- the one-hot rows.
3. :class:`TaskVectors` -- sentence -> frozen vector, saved and loaded.
4. :func:`embedding_table` -- the ``(K, D)`` embeddings of ``K`` sentences under
   a conditioning: the one builder that training (:mod:`bcz_lib.train`),
   evaluation (:mod:`bcz_lib.evaluate`), HG-DAgger (:mod:`bcz_lib.dagger`) and
   the paraphrase study (:mod:`bcz_lib.zeroshot`) all call.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, Protocol, cast

import numpy as np

from bcz_lib.tasks import get_task, task_index

Conditioning = Literal["language", "onehot", "video"]
#: The allowed conditionings, in the order the CLI lists them.
CONDITIONINGS: tuple[Conditioning, ...] = ("language", "onehot", "video")
#: One-hot ids cover the 100 training tasks (:func:`bcz_lib.tasks.task_index`).
ONEHOT_SIZE = 100
#: The ``format`` recorded in a task-vector file.
VECTORS_FORMAT = "bcz-task-vectors/1"


class Encoder(Protocol):
    """Anything with ``embed(sentences) -> (N, D)``: a SentenceEncoder, :class:`TaskVectors`."""

    def embed(self, sentences: Sequence[str]) -> np.ndarray: ...


#: Where embeddings come from: an :class:`Encoder`, a callable ``sentences -> (N, D)``,
#: or a mapping ``sentence -> (D,)``.
EmbeddingSource = Encoder | Callable[[Sequence[str]], np.ndarray] | Mapping[str, np.ndarray]


# --------------------------------------------------------------------------- 1. the allowed values
def check_conditioning(conditioning: object) -> Conditioning:
    """``conditioning`` itself if it is one of :data:`CONDITIONINGS`; else a ``ValueError`` naming them."""
    if conditioning not in CONDITIONINGS:
        allowed = ", ".join(repr(c) for c in CONDITIONINGS)
        raise ValueError(f"conditioning must be one of {allowed}, got {conditioning!r}")
    return cast(Conditioning, conditioning)


def infer_conditioning(config: Any, extra: Mapping[str, Any]) -> Conditioning:
    """The conditioning a checkpoint was trained with: ``extra["conditioning"]``, else from its embedding size."""
    stated = extra.get("conditioning") if isinstance(extra, Mapping) else None
    if stated in CONDITIONINGS:
        return cast(Conditioning, stated)
    return "onehot" if getattr(config, "embedding_dim", None) == ONEHOT_SIZE else "language"


# --------------------------------------------------------------------------- 2. one-hot ids
def one_hot(task_index: int | Sequence[int] | np.ndarray, n: int = ONEHOT_SIZE) -> np.ndarray:
    """One-hot task conditioning: ``(n,)`` float32 for one index, ``(N, n)`` for several (paper §6, one-hot rows)."""
    idx = np.asarray(task_index)
    if not np.issubdtype(idx.dtype, np.integer):
        raise TypeError(f"task_index must be integer(s), got dtype {idx.dtype}")
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"task_index must lie in [0, {n}), got {task_index!r}")
    return np.eye(n, dtype=np.float32)[idx]


# --------------------------------------------------------------------------- 3. task vectors
class TaskVectors(dict):
    """Task sentence -> ``(D,)`` float32 unit vector (BC-Z's ``taskToVec``, App. E second pseudocode).

    A mapping, and an encoder (:meth:`embed`), so it is the ``source`` of
    :func:`embedding_table` under ``"video"`` conditioning: training on these
    frozen vectors (with the loader's N(0, 0.1) noise) and evaluating with them
    (``bcz eval --task-vectors``). ``info`` says how they were made.
    """

    def __init__(self, vectors: Mapping[str, np.ndarray] | None = None, info: dict[str, Any] | None = None) -> None:
        super().__init__({k: np.asarray(v, np.float32).ravel() for k, v in (vectors or {}).items()})
        self.info = dict(info or {})

    @property
    def dim(self) -> int:
        return len(next(iter(self.values()))) if self else 0

    def embed(self, sentences: str | Sequence[str]) -> np.ndarray:
        """``(N, D)`` vectors of ``sentences`` (a ``KeyError`` names a task without one)."""
        sentences = [sentences] if isinstance(sentences, str) else list(sentences)
        missing = [s for s in sentences if s not in self]
        if missing:
            raise KeyError(f"no task vector for {missing[0]!r} ({len(missing)} missing); compute them with "
                           f"`bcz train-video vectors` over videos of these tasks")
        return np.stack([self[s] for s in sentences]).astype(np.float32) if sentences else np.zeros((0, self.dim),
                                                                                                     np.float32)

    __call__ = embed

    def save(self, path: str | os.PathLike) -> Path:
        """Write an ``.npz`` (``sentences``, ``vectors``, ``info`` JSON with :data:`VECTORS_FORMAT`), atomically."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        keys = list(self)
        tmp = path.with_name(f"{path.stem}.tmp{os.getpid()}.npz")
        np.savez(tmp, sentences=np.array(keys, dtype=str), vectors=np.stack([self[k] for k in keys]),
                 info=np.array(json.dumps({"format": VECTORS_FORMAT, **self.info})))
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "TaskVectors":
        with np.load(Path(path), allow_pickle=False) as f:
            info = json.loads(str(f["info"]))
            if info.get("format") != VECTORS_FORMAT:
                raise ValueError(f"{path} is not a task-vector file (format {info.get('format')!r})")
            return cls(dict(zip((str(s) for s in f["sentences"]), f["vectors"])), info)


# --------------------------------------------------------------------------- 4. the table
def embedding_table(sentences: Sequence[str], conditioning: str, source: EmbeddingSource | None = None) -> np.ndarray:
    """The ``(K, D)`` float32 task embeddings of ``sentences`` under ``conditioning`` (row k = sentence k).

    ``source`` overrides where they come from (see :data:`EmbeddingSource`); by
    default ``"onehot"`` is :func:`one_hot` of the task ids, ``"language"`` a
    fresh :class:`~bcz_lib.language.SentenceEncoder` (pass one to reuse its
    cache), and ``"video"`` has no default: it needs :class:`TaskVectors`.
    Held-out sentences are refused under ``"onehot"`` (they have no id).
    """
    conditioning = check_conditioning(conditioning)
    sentences = list(sentences)
    if conditioning == "onehot":
        held = [s for s in sentences if get_task(s).family == "heldout"]
        if held:
            raise ValueError(f"one-hot conditioning has no id for held-out tasks ({held[0]!r}, ...): "
                             "evaluate held-out tasks with language or video conditioning")
    if source is None:
        if conditioning == "onehot":
            return one_hot(np.asarray([task_index(s) for s in sentences], np.int64))
        if conditioning == "video":
            raise ValueError("video conditioning needs embeddings: the task vectors of each task (chapter 6; "
                             "a bcz_lib.conditioning.TaskVectors from `bcz train-video vectors`), "
                             "or a mapping sentence -> vector, or a callable")
        from bcz_lib.language import SentenceEncoder

        source = SentenceEncoder()
    if hasattr(source, "embed"):
        vectors = source.embed(sentences)
    elif isinstance(source, Mapping):
        missing = [s for s in sentences if s not in source]
        if missing:
            raise KeyError(f"no {conditioning} embedding for {missing[0]!r}")
        vectors = [np.asarray(source[s], np.float32).ravel() for s in sentences] or np.zeros((0, 0), np.float32)
    else:
        vectors = source(sentences)
    table = np.asarray(vectors, np.float32)
    return table if table.ndim == 2 else table.reshape(len(sentences), -1)


__all__ = ["CONDITIONINGS", "ONEHOT_SIZE", "VECTORS_FORMAT", "Conditioning", "EmbeddingSource", "Encoder",
           "TaskVectors", "check_conditioning", "embedding_table", "infer_conditioning", "one_hot"]
