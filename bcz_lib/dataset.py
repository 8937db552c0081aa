"""The training dataset: catalog query -> labelled states in memory (chapter 3; paper §5.2, App. C).

BC-Z trains on every state of the selected demonstrations, each labelled with
its adaptive state difference and the 10-step open-loop trajectory that follows
(paper §5.2, App. C; :mod:`bcz_lib.labels`). This module turns a catalog query
into exactly that, held in memory, and feeds it to the policy fast enough that
the training step, not the data, sets the pace.

Read top to bottom:

1. :meth:`TrainingSet.from_catalog` -- select episodes with a catalog query
   (tasks, kind, success label, split), read them, label every state
   (``labels="adaptive"`` or the ``"fixed"`` N ablation) and keep the states
   that have a label (of a shared-autonomy ``hgdagger`` episode, only the
   supervisor's intervention steps, chapter 5, unless the oracle labelled
   the episode: then the states it labelled, which in full DAgger are all). **Held-out tasks are refused**: naming one raises
   :class:`HeldoutTaskError`, and a selection that would contain one raises
   too, so zero-shot evaluation (§6) never sees a trained-on sentence.
2. The arrays of a :class:`TrainingSet`, one row per kept state::

       images          (F, H, W, 3) uint8   every kept frame, once (compact)
       image_index     (N,)  int64          row of `images` of each state
       task_slot       (N,)  int64          position in `sentences` (dataset-local)
       task_id         (N,)  int64          bcz_lib.tasks.task_index (0..99, one-hot id)
       trajectory      (N, 10, 7) float32   targets; step 0 = the current action
       mask            (N, 10) bool         False where the episode ran out
       episode, step   (N,)  int64          where the state came from

   :attr:`TrainingSet.sentences` lists the dataset's task sentences;
   ``sentences[task_slot[i]]`` is the sentence of state ``i``.
3. :meth:`TrainingSet.split` -- train / validation **by episode** (seeded,
   per task), so no validation state has a near-identical neighbour in
   training. Subsets share the image array (no copy).
4. The task embeddings are a ``(K, D)`` table, one row per sentence, that
   :func:`bcz_lib.conditioning.embedding_table` builds (one-hot ids, the frozen
   sentence encoder or video task vectors).
5. :class:`bcz_lib.batches.Loader` turns it into torch batches.

``bcz bench loader`` (:func:`bcz_lib.commands.train.bench_loader`) measures
the samples/s of this pipeline, and training steps/s fed by it against the same
model on in-memory synthetic tensors
(:func:`bcz_lib.throughput.synthetic_train_throughput`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal, Sequence

import numpy as np

from bcz_lib.augment import resize_frames
from bcz_lib.catalog_search import episode_filter
from bcz_lib.labels import TRAJECTORY_LENGTH, labels_for_episode
from bcz_lib.tasks import get_task, is_heldout, task_index, train_tasks

#: How to make demonstrations when a query finds none (said in every "no data" error).
COLLECT_HINT = ("make demonstrations with `bcz collect --tasks SENTENCE ... --episodes-per-task N --out DIR` "
                "(or `bcz collect --all-train ...`) and pass that DIR / its catalog.sqlite")


def episode_targets(episode: Any, labels: str, n: int, trajectory_length: int = TRAJECTORY_LENGTH) -> Any:
    """What one episode's states are trained towards (chapter 3; App. C): the oracle's stored labels when the
    episode has them (a DART demonstration, :mod:`bcz_lib.episodes`), else :func:`bcz_lib.labels.labels_for_episode`
    (``labels``, ``n``) from its commanded poses. An oracle-labelled shared-autonomy episode has labels where the
    oracle was asked (its take-overs in HG-DAgger, every state in full DAgger), whatever ``hgdagger_steps`` asks
    for. Either way: ``keep`` (T + 1,), ``trajectory`` (T + 1, L, 7) and
    ``trajectory_mask`` (T + 1, L), the final state (no future) never kept."""
    from types import SimpleNamespace

    if getattr(episode, "oracle_trajectory", None) is None:
        return labels_for_episode(episode, labels, n, trajectory_length=trajectory_length)
    if labels != "adaptive":
        raise DatasetError(f"episode {episode.metadata.get('task')!r} ({episode.metadata.get('operator')}) is labelled "
                           f"by the oracle (adaptive App. C labels, stored in the file); labels={labels!r} cannot "
                           "apply to it: use labels='adaptive', or a catalog of plain demonstrations for the ablation")
    traj = np.asarray(episode.oracle_trajectory, np.float32)
    mask = np.asarray(episode.oracle_mask, bool)
    if traj.shape[1] < trajectory_length:
        raise DatasetError(f"the episode's oracle labels are {traj.shape[1]} steps long, the policy predicts "
                           f"{trajectory_length}; collect it again")
    traj, mask = traj[:, :trajectory_length], mask[:, :trajectory_length]
    t = len(traj)
    trajectory = np.zeros((t + 1, trajectory_length, 7), np.float32)
    trajectory_mask = np.zeros((t + 1, trajectory_length), bool)
    trajectory[:t], trajectory_mask[:t] = np.where(mask[..., None], traj, 0.0), mask
    return SimpleNamespace(keep=trajectory_mask[:, 0].copy(), trajectory=trajectory, trajectory_mask=trajectory_mask)

class DatasetError(ValueError):
    """A training set that cannot be built: no catalog, nothing matches the query, bad arguments."""


class HeldoutTaskError(DatasetError):
    """A held-out task asked for, or found in, a training set (never allowed: §6 is zero-shot)."""


# --------------------------------------------------------------------------- 1. selecting episodes
def resolve_tasks(tasks: str | Sequence[str] | None) -> list[str] | None:
    """Task sentences from ``None`` (all training tasks in the catalog), a family name or sentences.

    ``"21-task"`` / ``"79-task"`` expand to the family; sentences are
    normalised by :func:`bcz_lib.tasks.get_task`. Held-out tasks raise
    :class:`HeldoutTaskError` naming every one of them.
    """
    if tasks is None:
        return None
    if isinstance(tasks, str):
        tasks = [t.sentence for t in train_tasks(tasks)] if tasks in ("21-task", "79-task") else [tasks]
    sentences = [get_task(t).sentence for t in tasks]
    heldout = [s for s in sentences if is_heldout(s)]
    if heldout:
        raise HeldoutTaskError(
            f"refusing to train on held-out task(s) {', '.join(repr(s) for s in heldout)}: the 28 held-out "
            f"tasks are for zero-shot evaluation only (paper §6); pick training tasks (`bcz tasks`)")
    return list(dict.fromkeys(sentences))


def _open_catalog(catalog: Any) -> tuple[Any, bool]:
    """A :class:`~bcz_lib.catalog.Catalog` from a path or an open catalog; (catalog, opened_here)."""
    from bcz_lib.catalog import Catalog

    if isinstance(catalog, Catalog):
        return catalog, False
    try:
        return Catalog(catalog, create=False), True
    except FileNotFoundError as e:
        raise DatasetError(f"{e.args[0] if e.args else e}; {COLLECT_HINT}") from None


def select_episodes(catalog: Any, *, tasks: str | Sequence[str] | None = None,
                    kind: str | Sequence[str] = ("expert", "hgdagger"), success: bool | None = True,
                    split: str | None = "train", per_task: int | None = None,
                    failed_kinds: Sequence[str] = ()) -> list[dict[str, Any]]:
    """Catalog rows (``id``, ``task``, ``path``, ...) of the episodes a training set uses, by id.

    ``success=None`` takes successes and failures; ``split=None`` any split;
    ``failed_kinds``: kinds whose failed episodes ``success=True`` takes too.
    ``per_task`` keeps the first so many matching episodes of each task (by
    id, so 40 demos are a subset of 200: the demo-count ablation of chapter 4,
    paper §6.3); a task with fewer raises :class:`DatasetError`.
    Raises :class:`HeldoutTaskError` if a held-out task is named or selected.
    """
    sentences = resolve_tasks(tasks)
    failed_kinds = [failed_kinds] if isinstance(failed_kinds, str) else list(failed_kinds)
    kept_failed = f", and failed ones of kind {failed_kinds}" if failed_kinds else ""
    where, params = episode_filter(kind, success=success, split=split, tasks=sentences, failed_kinds=failed_kinds)
    cat, opened = _open_catalog(catalog)
    try:
        rows = cat.query("SELECT id, task, family, kind, success, split, length, path FROM episodes WHERE "
                         + where + " ORDER BY id", params).dicts()
        for r in rows:
            r["abspath"] = str(cat.abspath(r["path"]))
        source = str(cat.path)
    finally:
        if opened:
            cat.close()
    heldout = sorted({r["task"] for r in rows if r["family"] == "heldout" or is_heldout(r["task"])})
    if heldout:
        raise HeldoutTaskError(
            f"the query selects episodes of held-out task(s) {', '.join(repr(s) for s in heldout)} "
            f"(split={split!r}); held-out tasks are never trained on (paper §6): use split='train'")
    if not rows:
        raise DatasetError(
            f"no episodes in {source} match tasks={sentences if sentences is not None else 'any'}, "
            f"kind={[kind] if isinstance(kind, str) else list(kind)}, "
            f"success={success}, split={split!r}"
            + (f" (only successful episodes are kept{kept_failed}: success=None, or `--include-failures`, "
               "takes failures too)" if success else "")
            + f"; {COLLECT_HINT}")
    if per_task is not None:
        rows = first_per_task(rows, int(per_task), source)
    return rows


def first_per_task(rows: list[dict[str, Any]], per_task: int, source: str = "the catalog") -> list[dict[str, Any]]:
    """The first ``per_task`` of ``rows`` (ordered by id) for each task; :class:`DatasetError` if a task has fewer."""
    if per_task < 1:
        raise DatasetError(f"episodes per task must be at least 1, got {per_task}")
    counts: dict[str, int] = {}
    kept = []
    for r in rows:
        if counts.get(r["task"], 0) < per_task:
            counts[r["task"]] = counts.get(r["task"], 0) + 1
            kept.append(r)
    short = {t: c for t, c in counts.items() if c < per_task}
    if short:
        raise DatasetError(f"{per_task} episodes per task were asked for, but {source} has only "
                           + ", ".join(f"{c} of {t!r}" for t, c in short.items())
                           + f"; collect more (`bcz collect --episodes-per-task {per_task} ...`) or ask for fewer")
    return kept


# --------------------------------------------------------------------------- 2. the training set
@dataclass
class TrainingSet:
    """Labelled states of selected demonstrations, in memory (chapter 3; paper §5.2, App. C).

    Build one with :meth:`from_catalog`; the arrays are described in the
    module docstring. ``episode_ids[e]`` is the catalog id of episode ``e``.
    """

    images: np.ndarray
    image_index: np.ndarray
    task_slot: np.ndarray
    task_id: np.ndarray
    trajectory: np.ndarray
    mask: np.ndarray
    episode: np.ndarray
    step: np.ndarray
    sentences: tuple[str, ...]
    episode_ids: np.ndarray
    episode_task_slot: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)
    episode_kind: tuple[str, ...] = ()  # the catalog kind of each episode ("expert", "hgdagger"); () unknown

    def __post_init__(self) -> None:
        # The zero-shot guarantee, checked on every training set however it was made.
        heldout = [s for s in self.sentences if is_heldout(s)]
        assert not heldout, f"held-out task(s) in a training set: {heldout}"
        n = len(self.image_index)
        for name in ("task_slot", "task_id", "trajectory", "mask", "episode", "step"):
            assert len(getattr(self, name)) == n, f"{name} has {len(getattr(self, name))} rows, expected {n}"

    # -- building
    @classmethod
    def from_catalog(cls, catalog: Any, *, tasks: str | Sequence[str] | None = None,
                     kind: str | Sequence[str] = ("expert", "hgdagger"), success: bool | None = True,
                     split: str | None = "train", labels: Literal["adaptive", "fixed"] = "adaptive", n: int = 1,
                     per_task: int | None = None, image_size: int | None = None, trajectory_length: int = TRAJECTORY_LENGTH,
                     progress: bool = False,
                     hgdagger_steps: Literal["interventions", "all"] = "interventions",
                     failed_kinds: Sequence[str] = ()) -> "TrainingSet":
        """Query the catalog, read the episodes, label and keep their states (chapter 3; §5.2, App. C).

        Parameters
        ----------
        catalog
            A :class:`~bcz_lib.catalog.Catalog`, its ``.sqlite`` file or its directory.
        tasks
            Sentences, a family (``"21-task"``, ``"79-task"``), or ``None`` for
            every training task the query finds. Held-out tasks raise
            :class:`HeldoutTaskError`.
        kind, success, split
            Catalog filters; ``success=None`` / ``split=None`` take everything.
            The catalog's (re-annotated) success label is the one used.
        failed_kinds
            Kinds whose failed episodes ``success=True`` keeps too (chapter 5:
            ``("hgdagger",)``, the take-overs of shared-autonomy episodes that
            failed are corrections all the same).
        labels, n
            ``"adaptive"`` horizons (App. C) or ``"fixed"`` with ``N = n`` (the ablation).
        per_task
            Keep only the first so many episodes of each task (see :func:`select_episodes`).
        image_size
            Store frames resized to this side (compact; e.g. the augmentation's
            :attr:`~bcz_lib.augment.AugmentConfig.resize_to`); ``None`` keeps the
            recorded size (episodes of different sizes then need one).
        hgdagger_steps
            Which states of an ``hgdagger`` episode (shared autonomy, chapter 5)
            are kept: ``"interventions"`` (default) only those where the
            supervisor held the clutch -- HG-DAgger aggregates the corrections,
            not the policy's own actions (paper §4) -- or ``"all"``. Expert
            episodes always keep every labelled state, and so does an episode
            the oracle labelled (:func:`episode_targets`): its labels already
            say which states were asked about (the take-overs in HG-DAgger,
            every state in full DAgger, ``supervisor="oracle-dagger"``).
        """
        from tqdm import tqdm

        from bcz_lib.episodes import read_episode

        if hgdagger_steps not in ("interventions", "all"):
            raise DatasetError(f"hgdagger_steps must be 'interventions' or 'all', got {hgdagger_steps!r}")
        rows = select_episodes(catalog, tasks=tasks, kind=kind, success=success, split=split, per_task=per_task,
                               failed_kinds=failed_kinds)
        sentences = tuple(dict.fromkeys(r["task"] for r in rows))
        slot_of = {s: i for i, s in enumerate(sentences)}
        # Frames go straight into one preallocated uint8 array (the catalog knows every episode's length,
        # an upper bound on its kept states), so loading never holds two copies of the images.
        capacity = sum(int(r["length"]) for r in rows)
        images_all: np.ndarray | None = None
        filled = 0
        traj, masks, eps, steps, ep_ids, ep_slots, ep_kinds, sides = [], [], [], [], [], [], [], []
        for e, row in enumerate(tqdm(rows, desc="load episodes", unit="ep", disable=not progress)):
            episode = read_episode(row["abspath"])
            targets = episode_targets(episode, labels, n, trajectory_length)
            kept = np.flatnonzero(targets.keep)  # the final state (no future) is never kept
            oracle_labelled = getattr(episode, "oracle_trajectory", None) is not None
            if row["kind"] == "hgdagger" and hgdagger_steps == "interventions" and not oracle_labelled:
                kept = kept[np.asarray(episode.interventions, bool)[kept]]  # the supervisor's steps only
            images = episode.images[kept]
            sides.append(int(images.shape[1]))
            if image_size is not None:
                images = resize_frames(images, int(image_size))
            if images_all is None:
                images_all = np.empty((capacity, *images.shape[1:]), np.uint8)
            elif images.shape[1:] != images_all.shape[1:]:
                raise DatasetError(f"episode {row['id']} has {images.shape[1]} px images, earlier ones "
                                   f"{images_all.shape[1]} px; pass image_size=S to store them at one size")
            if filled + len(kept) > capacity:
                raise DatasetError(f"episode {row['id']} holds more steps than the catalog says; run `bcz db check`")
            images_all[filled:filled + len(kept)] = images
            filled += len(kept)
            traj.append(targets.trajectory[kept])
            masks.append(targets.trajectory_mask[kept])
            eps.append(np.full(len(kept), e, np.int64))
            steps.append(kept.astype(np.int64))
            ep_ids.append(int(row["id"]))
            ep_slots.append(slot_of[row["task"]])
            ep_kinds.append(str(row["kind"]))
        n_states = filled
        if n_states == 0 or images_all is None:
            raise DatasetError(f"the {len(rows)} selected episode(s) have no labelled state (nothing moves in "
                               f"them); {COLLECT_HINT}")
        episode = np.concatenate(eps)
        task_slot = np.asarray(ep_slots, np.int64)[episode]
        task_ids = np.asarray([task_index(s) for s in sentences], np.int64)
        info = {"catalog_query": {"tasks": None if tasks is None else list(sentences), "kind": kind,
                                  "success": success, "split": split},
                "labels": labels, "n": n, "episodes": len(rows), "states": n_states,
                "render_size": int(np.bincount(sides).argmax())}  # the side most frames were rendered at
        return cls(images=images_all[:n_states], image_index=np.arange(n_states, dtype=np.int64),
                   task_slot=task_slot, task_id=task_ids[task_slot], trajectory=np.concatenate(traj),
                   mask=np.concatenate(masks), episode=episode, step=np.concatenate(steps), sentences=sentences,
                   episode_ids=np.asarray(ep_ids, np.int64), episode_task_slot=np.asarray(ep_slots, np.int64),
                   info=info, episode_kind=tuple(ep_kinds))

    # -- size and access
    def __len__(self) -> int:
        return len(self.image_index)

    @property
    def num_episodes(self) -> int:
        """Episodes with at least one state in this set."""
        return len(np.unique(self.episode))

    @property
    def image_shape(self) -> tuple[int, int, int]:
        return tuple(self.images.shape[1:])  # type: ignore[return-value]

    @property
    def nbytes(self) -> int:
        """Memory held by the arrays (images dominate)."""
        return sum(int(getattr(self, k).nbytes) for k in ("images", "image_index", "task_slot", "task_id",
                                                           "trajectory", "mask", "episode", "step"))

    def sentence(self, i: int) -> str:
        """The task sentence of state ``i``."""
        return self.sentences[int(self.task_slot[i])]

    def sample(self, i: int) -> dict[str, Any]:
        """State ``i`` as a dict (for looking at; batches come from :class:`Loader`)."""
        return {"image": self.images[self.image_index[i]], "task_id": int(self.task_id[i]),
                "sentence": self.sentence(i), "trajectory": self.trajectory[i], "mask": self.mask[i],
                "action": self.trajectory[i, 0], "episode_id": int(self.episode_ids[self.episode[i]]),
                "step": int(self.step[i])}

    def takeover_rows(self) -> np.ndarray:
        """The rows of states from HG-DAgger episodes (kind ``hgdagger``, chapter 5): the supervisor's take-overs,
        or every state of them when the set was built with ``hgdagger_steps="all"``."""
        if not self.episode_kind:
            raise DatasetError("this training set does not know its episodes' kinds; build it with "
                               "TrainingSet.from_catalog")
        return np.flatnonzero(np.asarray(self.episode_kind)[self.episode] == "hgdagger")

    def states_per_task(self) -> dict[str, int]:
        counts = np.bincount(self.task_slot, minlength=len(self.sentences))
        return {s: int(c) for s, c in zip(self.sentences, counts)}

    # -- subsets and the split
    def subset(self, rows: np.ndarray) -> "TrainingSet":
        """The states ``rows`` (indices or a boolean mask); images are shared, not copied."""
        rows = np.flatnonzero(rows) if np.asarray(rows).dtype == bool else np.asarray(rows, np.int64)
        return replace(self, image_index=self.image_index[rows], task_slot=self.task_slot[rows],
                       task_id=self.task_id[rows], trajectory=self.trajectory[rows], mask=self.mask[rows],
                       episode=self.episode[rows], step=self.step[rows], info={**self.info, "states": len(rows)})

    def split(self, val_fraction: float = 0.1, seed: int = 0) -> tuple["TrainingSet", "TrainingSet"]:
        """(train, validation) **by episode**, seeded, per task (chapter 3).

        Each task with at least two episodes gives ``max(1, round(val_fraction
        * episodes))`` of them to validation (always leaving one for
        training); a task with one episode stays in training. ``val_fraction=0``
        gives an empty validation set.
        """
        if not 0.0 <= val_fraction < 1.0:
            raise DatasetError(f"val_fraction must be in [0, 1), got {val_fraction}")
        rng = np.random.default_rng(seed)
        present = np.unique(self.episode)
        val_episodes: list[int] = []
        if val_fraction > 0:
            for slot in range(len(self.sentences)):
                eps = present[self.episode_task_slot[present] == slot]
                if len(eps) >= 2:
                    k = min(len(eps) - 1, max(1, round(val_fraction * len(eps))))
                    val_episodes += rng.choice(eps, size=k, replace=False).tolist()
        is_val = np.isin(self.episode, np.asarray(val_episodes, np.int64))
        return self.subset(~is_val), self.subset(is_val)


__all__ = ["COLLECT_HINT", "DatasetError", "HeldoutTaskError", "TrainingSet", "episode_targets",
           "first_per_task", "resolve_tasks", "select_episodes"]
