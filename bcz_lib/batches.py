"""Batches of a training set: the loader that feeds the policy (chapter 3/4; paper App. D).

:class:`Loader` turns a :class:`bcz_lib.dataset.TrainingSet` into torch
batches: indices drawn uniformly over states, or **task-balanced** (a task
uniformly, then one of its states), optionally with a fixed **share of
HG-DAgger take-over states** in every batch (chapter 5); uint8 images gathered
by one fancy index and augmented on the whole batch
(:func:`bcz_lib.augment.augment_batch`); embeddings looked up in the table,
plus N(0, 0.1) noise during training (App. D). Batch ``k`` is a pure function
of ``(seed, k)``, so a resumed run sees exactly the batches an uninterrupted
one would, and a background thread can prefetch safely.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np
import torch

from bcz_lib.dataset import COLLECT_HINT, DatasetError, TrainingSet
from bcz_lib.labels import normalize_actions


@dataclass
class Batch:
    """One training batch, all torch tensors (``B`` states).

    ``images`` float ``(B, 3, S, S)`` in [0, 1], augmented; ``embedding``
    ``(B, D)`` (noisy in training); ``targets`` ``(B, L, 7)``; ``mask``
    ``(B, L)`` bool; ``task_id`` ``(B,)`` long (one-hot id); ``index`` ``(B,)``
    the states' rows in the dataset; ``step`` the batch number.
    """

    images: torch.Tensor
    embedding: torch.Tensor
    targets: torch.Tensor
    mask: torch.Tensor
    task_id: torch.Tensor
    index: torch.Tensor
    step: int = 0


def _batch_seed(seed: int, step: int) -> int:
    """A 63-bit seed for batch ``step`` of a run seeded ``seed`` (independent streams per batch)."""
    return int(np.random.SeedSequence([int(seed), int(step)]).generate_state(2, np.uint64)[0] >> np.uint64(1))


class Loader:
    """Batches of a :class:`TrainingSet` for training or evaluation (chapter 3/4; paper App. D).

    Parameters
    ----------
    dataset, embeddings
        The states and the ``(K, D)`` table of :func:`bcz_lib.conditioning.embedding_table` (row = ``task_slot``).
    batch_size
        States per batch.
    augment
        :class:`~bcz_lib.augment.AugmentConfig` (its ``out_size`` is the policy's image size).
    seed, start
        Batch ``k`` (``k = start, start + 1, ...``) draws every random number
        from ``(seed, k)`` alone: indices, crop offsets, photometric jitter and
        embedding noise. Resuming at ``start = k`` reproduces the run.
    balanced
        Task-balanced sampling: a task uniformly, then one of its states
        uniformly; otherwise states uniformly (both with replacement).
    train
        False: no random crop/jitter (centre crop) and no embedding noise.
    noise_std
        Std of the Gaussian noise on the embedding in training (App. D: 0.1).
    takeover_share
        ``None``: every state by the rule above. A share ``p`` in (0, 1): ``round(p * batch_size)``
        states of each batch drawn uniformly from the take-over states (:meth:`TrainingSet.takeover_rows`),
        the rest by the rule above from the other states (chapter 5: a few hundred take-overs would
        otherwise be drowned by thousands of demonstrations).
    prefetch
        Batches assembled ahead in a background thread (0: in the caller's thread).

    Iterating yields :class:`Batch` forever (training draws with replacement);
    :meth:`batch` makes any one batch directly; :meth:`close` stops the thread.
    """

    def __init__(self, dataset: TrainingSet, embeddings: np.ndarray, batch_size: int = 32, *,
                 augment: Any = None, seed: int = 0, start: int = 0, balanced: bool = False, train: bool = True,
                 noise_std: float = 0.1, takeover_share: float | None = None, prefetch: int = 2) -> None:
        from bcz_lib.augment import AugmentConfig

        if len(dataset) == 0:
            raise DatasetError(f"cannot draw batches from an empty dataset; {COLLECT_HINT}")
        if len(embeddings) != len(dataset.sentences):
            raise DatasetError(f"embedding table has {len(embeddings)} rows for {len(dataset.sentences)} tasks")
        self.dataset = dataset
        self.images = torch.from_numpy(dataset.images)  # shared memory, uint8 (F, H, W, 3)
        self.image_index = torch.from_numpy(dataset.image_index)
        # targets in the policy's units (per-step limits), see labels.ACTION_SCALE
        self.targets = torch.from_numpy(normalize_actions(dataset.trajectory))
        self.masks = torch.from_numpy(dataset.mask)
        self.task_slot = torch.from_numpy(dataset.task_slot)
        self.task_id = torch.from_numpy(dataset.task_id)
        self.table = torch.as_tensor(np.asarray(embeddings, np.float32))
        self.batch_size = int(batch_size)
        self.augment = augment if augment is not None else AugmentConfig(out_size=dataset.images.shape[1])
        self.seed, self.next_step = int(seed), int(start)
        self.balanced, self.train, self.noise_std = bool(balanced), bool(train), float(noise_std)
        self.takeover_share = None if takeover_share is None else float(takeover_share)
        self._takeovers = np.zeros(0, np.int64)
        self._takeovers_per_batch = 0
        others = np.arange(len(dataset), dtype=np.int64)
        if self.takeover_share is not None:
            if not 0.0 < self.takeover_share < 1.0:
                raise DatasetError(f"takeover_share must be in (0, 1), got {takeover_share}")
            k = self._takeovers_per_batch = int(round(self.takeover_share * self.batch_size))
            if not 0 < k < self.batch_size:
                raise DatasetError(f"takeover_share {takeover_share} of a batch of {self.batch_size} is {k} states; "
                                   f"pick a share that leaves both parts of the batch non-empty")
            self._takeovers = dataset.takeover_rows()
            others = np.setdiff1d(others, self._takeovers)
            if len(self._takeovers) == 0 or len(others) == 0:
                raise DatasetError(f"takeover_share needs both take-over states ({len(self._takeovers)}) and "
                                   f"other states ({len(others)}); aggregate HG-DAgger episodes with demos")
        self._others = others
        # Task-balanced sampling: the other states grouped by task (stable), with each task's start and count.
        self._by_task = others[np.argsort(dataset.task_slot[others], kind="stable")]
        counts = np.bincount(dataset.task_slot[others], minlength=len(dataset.sentences))
        self._present = np.flatnonzero(counts)
        self._task_count = counts[self._present]
        self._task_start = np.concatenate([[0], np.cumsum(counts)])[self._present]
        self.prefetch = int(prefetch)
        self._queue: queue.Queue | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- one batch
    def indices(self, step: int) -> np.ndarray:
        """The state rows of batch ``step`` (a pure function of the seed and ``step``)."""
        rng = np.random.default_rng(_batch_seed(self.seed, step))
        b = self.batch_size
        if self.takeover_share is None:
            return self._draw(rng, b)
        k = self._takeovers_per_batch
        return np.concatenate([self._draw(rng, b - k), self._takeovers[rng.integers(0, len(self._takeovers), size=k)]])

    def _draw(self, rng: np.random.Generator, b: int) -> np.ndarray:
        """``b`` rows of the non-take-over states (all states without a take-over share), uniform or balanced."""
        if not self.balanced:
            return self._others[rng.integers(0, len(self._others), size=b)]
        task = rng.integers(0, len(self._present), size=b)  # a task uniformly ...
        offset = (rng.random(b) * self._task_count[task]).astype(np.int64)  # ... then one of its states
        return self._by_task[self._task_start[task] + offset]

    def make(self, rows: np.ndarray, *, step: int = 0, generator: torch.Generator | None = None) -> Batch:
        """Assemble the batch of dataset rows ``rows`` (augmentation and noise from ``generator``)."""
        from bcz_lib.augment import augment_batch
        from bcz_lib.language import noisy

        idx = torch.as_tensor(rows, dtype=torch.long)
        raw = self.images.index_select(0, self.image_index.index_select(0, idx))  # (B, H, W, 3) uint8
        images = augment_batch(raw, self.augment, train=self.train, generator=generator)
        slot = self.task_slot.index_select(0, idx)
        z = self.table.index_select(0, slot)
        if self.train and self.noise_std > 0:
            z = noisy(z, self.noise_std, generator=generator)
        return Batch(images=images, embedding=z, targets=self.targets.index_select(0, idx),
                     mask=self.masks.index_select(0, idx), task_id=self.task_id.index_select(0, idx), index=idx,
                     step=int(step))

    def batch(self, step: int) -> Batch:
        """Batch number ``step`` of this loader's seed (identical whenever it is made)."""
        generator = torch.Generator().manual_seed(_batch_seed(self.seed, step) ^ 0x5EED)
        return self.make(self.indices(step), step=step, generator=generator)

    def sequential(self, limit: int | None = None) -> Iterator[Batch]:
        """Each state once (at most ``limit`` of them, evenly spaced), in order: validation batches.

        No prefetch; random only if the loader was made with ``train=True``.
        """
        n = len(self.dataset)
        rows = np.arange(n) if limit is None or limit >= n else np.unique(np.linspace(0, n - 1, int(limit)).round())
        rows = rows.astype(np.int64)
        for k, lo in enumerate(range(0, len(rows), self.batch_size)):
            generator = torch.Generator().manual_seed(_batch_seed(self.seed, k))
            yield self.make(rows[lo:lo + self.batch_size], step=k, generator=generator)

    # -- the stream, optionally prefetched
    def _work(self) -> None:
        step = self.next_step
        try:
            while not self._stop.is_set():
                item: Any = self.batch(step)
                step += 1
                while not self._stop.is_set():
                    try:
                        self._queue.put(item, timeout=0.1)  # type: ignore[union-attr]
                        break
                    except queue.Full:
                        continue
        except BaseException as e:  # noqa: BLE001 - handed to the consumer
            self._queue.put(e)  # type: ignore[union-attr]

    def __iter__(self) -> "Loader":
        return self

    def __next__(self) -> Batch:
        if self.prefetch <= 0:
            b = self.batch(self.next_step)
        else:
            if self._thread is None:
                self._queue = queue.Queue(maxsize=self.prefetch)
                self._thread = threading.Thread(target=self._work, name="bcz-loader", daemon=True)
                self._thread.start()
            b = self._queue.get()  # type: ignore[union-attr]
            if isinstance(b, BaseException):
                raise b
        self.next_step += 1
        return b

    def close(self) -> None:
        """Stop the prefetch thread (if any)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None

    def __enter__(self) -> "Loader":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass


__all__ = ["Batch", "Loader"]
