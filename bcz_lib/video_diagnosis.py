"""Where a video encoder goes wrong: its video accuracy taken apart (chapter 6; paper §5.1, App. E, ``table:video-batch``).

Video accuracy (:func:`bcz_lib.video_embeddings.video_accuracy`) is one
number: the share of held-out videos of training tasks whose embedding is
nearest their own task's sentence among the 100 training sentences (chance
1 in 100). Before scaling the encoder up, this module asks *why* it is low,
from an encoder and videos that already exist (no training):

1. **Under- or over-fitting?** The same accuracy on the videos the encoder
   was trained on and on held-out videos of the same tasks
   (:func:`set_summary`, one per set of :data:`SETS`), human and robot
   videos apart. Beside the exact task: the right sentence among the top 5,
   a sentence of the right skill, of the right family, the cosine to the own
   sentence and the margin to the best other one; and for pick-and-place
   videos (70 of the 100 tasks), the right object and the right target
   (:func:`pick_place_parts`), each beside its chance.
2. **Do the embeddings separate the tasks at all?** :func:`centroid_accuracy`
   names a held-out video by the nearest *mean training-video embedding* of
   a task instead of the nearest sentence: if that is much better than the
   sentence accuracy, the features tell tasks apart but do not land on the
   sentences; if it is as bad, the features themselves do not separate them.
3. **Are the sentences too close to regress onto?** The 100 MiniLM sentence
   embeddings are near each other. :func:`nearest_other_sentence` gives each
   task the cosine of its sentence to the nearest other one, and
   :func:`diagnose_embeddings` correlates per-task accuracy with it
   (:func:`correlation`: Pearson and Spearman) and pools tasks into thirds
   by that closeness. :func:`pairwise_spread` sets the spread of the sentence
   embeddings beside that of the video embeddings.
4. **Averaging several videos** (App. E averages 10 for a task vector):
   :func:`averaged_accuracy`, accuracy of the mean of ``k`` videos.
5. **How much of the 32-unit bottleneck is in use?** :func:`bottleneck_activity`
   counts the units of the encoder's FC 32 + ReLU layer that are never
   positive on a set of videos: a dead unit passes nothing to the embedding.

Every accuracy is a :func:`accuracy_cell`: the rate, its count and its 95%
Wilson interval (:func:`bcz_lib.stats.wilson_interval`). :func:`diagnose`
embeds :class:`~bcz_lib.video_encoder.VideoSet` s with an encoder and runs
all of it; :func:`load_diagnosis_sets` reads the four sets from the
catalogs. CLI: ``bcz train-video diagnose``; the shipped result is
``data/results/ch6_video_diagnosis.json`` (stage ``diagnose-video``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bcz_lib.stats import wilson_interval
from bcz_lib.video_encoder import VideoEncoder, VideoSet, embed_videos

#: The four sets, ``<kind>_<split>``: the human videos and robot demos trained on, and held-out ones of the same tasks.
SETS: tuple[str, ...] = ("human_train", "human_val", "robot_train", "robot_val")
#: Numbers of videos averaged into one embedding (:func:`averaged_accuracy`).
AVERAGED: tuple[int, ...] = (1, 2, 4, 8, 16)
TOP_K = 5


# --------------------------------------------------------------------------- counts and intervals
def accuracy_cell(right: Sequence[bool] | np.ndarray) -> dict[str, Any]:
    """``{"accuracy", "correct", "n", "low", "high"}`` of boolean outcomes (95% Wilson interval; ``None`` at n = 0)."""
    right = np.asarray(right, bool).ravel()
    n, k = int(right.size), int(right.sum())
    if n == 0:
        return {"accuracy": None, "correct": 0, "n": 0, "low": None, "high": None}
    low, high = wilson_interval(k, n)
    return {"accuracy": k / n, "correct": k, "n": n, "low": low, "high": high}


def _unit(z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, np.float64)
    return z / np.linalg.norm(z, axis=-1, keepdims=True).clip(1e-12)


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 0..n-1 of ``x``, ties given their average rank (as Spearman's correlation needs)."""
    values, inverse = np.unique(x, return_inverse=True)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x), np.float64)
    ranks[order] = np.arange(len(x))
    return (np.bincount(inverse, ranks) / np.bincount(inverse))[inverse]


def correlation(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """``{"pearson", "spearman", "n"}`` of paired values; a coefficient is ``None`` where either side is constant."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"correlation needs two 1-D sequences of one length, got {x.shape} and {y.shape}")

    def pearson(a: np.ndarray, b: np.ndarray) -> float | None:
        a, b = a - a.mean(), b - b.mean()
        den = float(np.sqrt((a * a).sum() * (b * b).sum()))
        return None if len(a) < 2 or den < 1e-12 else float((a * b).sum() / den)

    return {"pearson": pearson(x, y), "spearman": pearson(_ranks(x), _ranks(y)) if len(x) else None, "n": int(len(x))}


# --------------------------------------------------------------------------- geometry of the embeddings
def nearest_other_sentence(table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each row of ``table`` (K sentence embeddings): the cosine to its nearest *other* row, and that row's index."""
    u = _unit(table)
    sim = u @ u.T
    np.fill_diagonal(sim, -np.inf)
    nearest = np.argmax(sim, axis=1)
    return sim[np.arange(len(u)), nearest], nearest


def pairwise_spread(z: np.ndarray) -> dict[str, Any]:
    """Cosine distances ``1 - cos`` over all pairs of rows of ``z``: ``{"mean_distance", "min_distance", "max_distance", "n"}``."""
    u = _unit(z)
    if len(u) < 2:
        raise ValueError("a spread needs at least two embeddings")
    d = 1.0 - (u @ u.T)[np.triu_indices(len(u), 1)]
    return {"mean_distance": float(d.mean()), "min_distance": float(d.min()), "max_distance": float(d.max()),
            "n": int(len(u))}


def within_between(z: np.ndarray, truth: np.ndarray) -> dict[str, float | None]:
    """Mean cosine distance between two videos of the same task, and of different tasks."""
    u = _unit(z)
    d = 1.0 - u @ u.T
    same = truth[:, None] == truth[None, :]
    off = ~np.eye(len(u), dtype=bool)
    mean = lambda m: float(d[m].mean()) if m.any() else None  # noqa: E731
    return {"within_task": mean(same & off), "between_tasks": mean(~same)}


# --------------------------------------------------------------------------- accuracies
def set_summary(z: np.ndarray, truth: np.ndarray, table: np.ndarray, sentences: Sequence[str]) -> dict[str, Any]:
    """What ``z`` (one embedding per video, task index ``truth`` into ``sentences``) makes of the sentences ``table``.

    ``accuracy`` (nearest sentence is the own one), ``top5``, ``skill`` and
    ``family`` (the nearest sentence shares it), each an :func:`accuracy_cell`;
    ``cos_own`` (mean cosine to the own sentence), ``cos_best_other`` (mean
    cosine to the nearest other sentence), ``margin`` (mean of their
    difference: > 0 where right), ``median_rank`` of the own sentence (0 = nearest).
    """
    from bcz_lib.tasks import get_task

    truth = np.asarray(truth, np.int64)
    cos = _unit(z) @ _unit(table).T
    own = cos[np.arange(len(cos)), truth]
    rank = (cos > own[:, None]).sum(axis=1)
    predicted = np.argmax(cos, axis=1)
    other = cos.copy()
    other[np.arange(len(cos)), truth] = -np.inf
    best_other = other.max(axis=1)
    tasks = [get_task(s) for s in sentences]
    same = lambda attr: [getattr(tasks[p], attr) == getattr(tasks[t], attr) for p, t in zip(predicted, truth)]  # noqa: E731
    return {"accuracy": accuracy_cell(predicted == truth), f"top{TOP_K}": accuracy_cell(rank < TOP_K),
            "skill": accuracy_cell(same("skill")), "family": accuracy_cell(same("family")),
            "pick_place": pick_place_parts(predicted, truth, sentences),
            "cos_own": float(own.mean()), "cos_best_other": float(best_other.mean()),
            "margin": float((own - best_other).mean()), "median_rank": float(np.median(rank))}


def pick_place_parts(predicted: np.ndarray, truth: np.ndarray, sentences: Sequence[str]) -> dict[str, Any]:
    """Of the videos of pick-and-place tasks, the share whose predicted sentence names the right ``object`` (the
    one picked) and the right ``target`` (where it goes), each beside its ``*_chance``: the same share for a
    pick-and-place sentence of the candidates drawn at random (per video, the share of those sentences that
    name its object / target, averaged over the videos).

    Most of the 100 tasks (70) are pick-and-place, and they differ only by these two names.
    """
    from collections import Counter

    from bcz_lib.tasks import get_task

    tasks = [get_task(s) for s in sentences]
    rows = [i for i, t in enumerate(truth) if tasks[t].skill == "pick-place"]
    out: dict[str, Any] = {"videos": len(rows)}
    pool = [t for t in tasks if t.skill == "pick-place"]
    for part, attr in (("object", "objects"), ("target", "target")):
        out[part] = accuracy_cell([getattr(tasks[predicted[i]], attr) == getattr(tasks[truth[i]], attr) for i in rows])
        counts = Counter(getattr(t, attr) for t in pool)
        out[f"{part}_chance"] = (float(np.mean([counts[getattr(tasks[truth[i]], attr)] / len(pool) for i in rows]))
                                 if rows else None)
    return out


def centroid_accuracy(z_ref: np.ndarray, truth_ref: np.ndarray, z: np.ndarray, truth: np.ndarray) -> dict[str, Any]:
    """Share of videos ``z`` whose nearest task *centroid* (mean unit embedding of ``z_ref``'s videos of a task) is their own.

    Candidates are the tasks with reference videos; videos of other tasks are
    left out (the cell's ``n`` says how many count). Chance: 1 in the number of
    candidates (``"candidates"``).
    """
    truth_ref, truth = np.asarray(truth_ref, np.int64), np.asarray(truth, np.int64)
    tasks = np.unique(truth_ref)
    centroids = _unit(np.stack([_unit(z_ref[truth_ref == t]).mean(axis=0) for t in tasks]))
    keep = np.isin(truth, tasks)
    predicted = tasks[np.argmax(_unit(z[keep]) @ centroids.T, axis=1)] if keep.any() else np.zeros(0, np.int64)
    return {**accuracy_cell(predicted == truth[keep]), "candidates": int(len(tasks))}


def averaged_accuracy(z: np.ndarray, truth: np.ndarray, table: np.ndarray, ks: Sequence[int] = AVERAGED,
                      seed: int = 0) -> dict[str, dict[str, Any]]:
    """Accuracy of the mean of ``k`` videos of a task, for each ``k`` in ``ks`` (App. E averages 10).

    Each task's videos are shuffled (``seed``) and cut into ``len // k``
    disjoint groups; a group is right when the mean of its unit embeddings is
    nearest its own sentence. A ``k`` no task has enough videos for is left out.
    """
    rng = np.random.default_rng(seed)
    truth = np.asarray(truth, np.int64)
    u, lang = _unit(z), _unit(table)
    rows = {int(t): rng.permutation(np.flatnonzero(truth == t)) for t in np.unique(truth)}
    out = {}
    for k in ks:
        means, labels = [], []
        for t, r in rows.items():
            for g in range(len(r) // k):
                means.append(u[r[g * k:(g + 1) * k]].mean(axis=0))
                labels.append(t)
        if means:
            out[str(k)] = accuracy_cell(np.argmax(_unit(np.stack(means)) @ lang.T, axis=1) == np.asarray(labels))
    return out


# --------------------------------------------------------------------------- the whole diagnosis
def _per_task_rows(embeddings: Mapping[str, tuple[np.ndarray, np.ndarray]], table: np.ndarray,
                   sentences: Sequence[str]) -> list[dict[str, Any]]:
    """One row per sentence: its nearest other sentence and cosine, and its right / total videos in train and val."""
    near_cos, near = nearest_other_sentence(table)
    lang = _unit(table)
    rows = [{"sentence": s, "nearest_sentence": sentences[int(near[i])], "nearest_cos": float(near_cos[i]),
             **{f"{split}_{c}": 0 for split in ("train", "val") for c in ("correct", "n")}} for i, s in enumerate(sentences)]
    for name, (z, truth) in embeddings.items():
        split = name.rsplit("_", 1)[1]
        predicted = np.argmax(_unit(z) @ lang.T, axis=1)
        for p, t in zip(predicted, truth):
            rows[int(t)][f"{split}_n"] += 1
            rows[int(t)][f"{split}_correct"] += int(p == t)
    return rows


def _closeness(rows: list[dict[str, Any]], bins: int = 3) -> list[dict[str, Any]]:
    """The tasks that have videos in ``bins`` equal groups by their sentence's nearest-other cosine; the pooled
    accuracy of each."""
    have = [i for i, r in enumerate(rows) if r["train_n"] or r["val_n"]]
    order = sorted(have, key=lambda i: rows[i]["nearest_cos"])
    out: list[dict[str, Any]] = []
    for part in np.array_split(np.array(order, np.int64), min(bins, len(order))) if order else ():
        group = [rows[i] for i in part]
        cells = {split: accuracy_cell(np.r_[np.ones(sum(r[f"{split}_correct"] for r in group), bool),
                                            np.zeros(sum(r[f"{split}_n"] - r[f"{split}_correct"] for r in group), bool)])
                 for split in ("train", "val")}
        out.append({"nearest_cos": [group[0]["nearest_cos"], group[-1]["nearest_cos"]], "tasks": len(group), **cells})
    return out


def diagnose_embeddings(embeddings: Mapping[str, tuple[np.ndarray, np.ndarray]], table: np.ndarray,
                        sentences: Sequence[str], *, seed: int = 0) -> dict[str, Any]:
    """The diagnosis of embeddings already computed (chapter 6): ``embeddings[name] = (z (N, D), task index (N,))``.

    ``name`` is ``<kind>_<split>`` (:data:`SETS`; ``split`` ``train`` or
    ``val``); task indices point into ``sentences`` / ``table`` (the
    candidate sentences and their embeddings). Returns ``chance``, ``sets``
    (:func:`set_summary` per set), ``centroid`` (each ``*_val`` set against
    its kind's ``*_train`` centroids), ``averaged``, ``per_task``,
    ``correlation`` (per-task accuracy vs nearest-other-sentence cosine, over
    tasks with videos), ``by_closeness`` and ``spread``.
    """
    table = np.asarray(table, np.float64)
    emb = {name: (np.asarray(z, np.float64), np.asarray(t, np.int64)) for name, (z, t) in embeddings.items() if len(z)}
    rows = _per_task_rows(emb, table, sentences)
    corr = {}
    for split in ("train", "val"):
        have = [r for r in rows if r[f"{split}_n"]]
        if have:
            corr[split] = correlation([r["nearest_cos"] for r in have], [r[f"{split}_correct"] / r[f"{split}_n"] for r in have])
    centroid = {name: centroid_accuracy(*emb[name.replace("_val", "_train")], *emb[name])
                for name in emb if name.endswith("_val") and name.replace("_val", "_train") in emb}
    spread: dict[str, Any] = {"sentences": pairwise_spread(table), "task_means": {}, "videos": {}}
    for name, (z, t) in emb.items():
        tasks = np.unique(t)
        if len(tasks) > 1:
            spread["task_means"][name] = pairwise_spread(np.stack([_unit(z[t == k]).mean(axis=0) for k in tasks]))
        spread["videos"][name] = within_between(z, t)
    return {"chance": 1.0 / len(sentences), "candidates": len(sentences),
            "sets": {name: set_summary(z, t, table, sentences) for name, (z, t) in emb.items()},
            "centroid": centroid,
            "averaged": {name: averaged_accuracy(z, t, table, seed=seed) for name, (z, t) in emb.items()},
            "per_task": rows, "correlation": corr, "by_closeness": _closeness(rows), "spread": spread}


def bottleneck_activity(encoder: VideoEncoder, videos: VideoSet, batch_size: int = 64) -> dict[str, Any]:
    """The encoder's bottleneck units on ``videos`` (test-time embedding): ``units``, ``dead`` (never positive),
    and each unit's share of videos on which it is positive (``active_share``)."""
    import torch
    import torch.nn.functional as F

    from bcz_lib.video_encoder import clips_of

    seen: list[np.ndarray] = []
    hook = encoder.bottleneck.register_forward_hook(lambda m, i, o: seen.append(F.relu(o).detach().cpu().numpy()))
    was = encoder.training
    encoder.eval()
    try:
        with torch.no_grad():
            for i in range(0, len(videos), batch_size):
                encoder.encode(clips_of(videos.videos[i:i + batch_size], encoder.config.frames))
    finally:
        hook.remove()
        encoder.train(was)
    if not seen:
        raise ValueError("bottleneck_activity needs at least one video")
    share = (np.concatenate(seen) > 0).mean(axis=0)
    return {"units": int(share.size), "dead": int((share == 0).sum()), "active_share": [round(float(a), 4) for a in share]}


def diagnose(encoder: VideoEncoder, sets: Mapping[str, VideoSet], language: Any = None,
             candidates: Sequence[str] | None = None, *, seed: int = 0) -> dict[str, Any]:
    """Embed each :class:`VideoSet` of ``sets`` (keys :data:`SETS`) with ``encoder`` and diagnose (:func:`diagnose_embeddings`).

    ``candidates``: the sentences a video may be named by (default the 100
    training tasks); ``language`` as for :func:`~bcz_lib.video_embeddings.video_accuracy`.
    """
    from bcz_lib.conditioning import embedding_table
    from bcz_lib.video_embeddings import candidate_sentences

    cands = list(candidates) if candidates is not None else candidate_sentences()
    slot = {s: i for i, s in enumerate(cands)}
    embeddings = {}
    for name, videos in sets.items():
        outside = sorted({t for t in videos.tasks if t not in slot})
        if outside:
            raise ValueError(f"{name}: videos of tasks outside the candidates, e.g. {outside[0]!r}")
        embeddings[name] = (embed_videos(encoder, videos.videos), np.array([slot[t] for t in videos.tasks], np.int64))
    doc = diagnose_embeddings(embeddings, embedding_table(cands, "language", language), cands, seed=seed)
    first = next(iter(sets), None)
    return {**doc, "videos": {name: len(v) for name, v in sets.items()},
            "tasks": {name: len(set(v.tasks)) for name, v in sets.items()},
            "bottleneck": None if first is None or not len(sets[first]) else
            {"set": first, **bottleneck_activity(encoder, sets[first])}}


def load_diagnosis_sets(encoder: VideoEncoder, human_catalog: str, robot_catalog: str | None = None,
                        robot_val_catalog: str | None = None, *, robot_per_task: int | None = 4,
                        human_per_task: int | None = None, tasks: Sequence[str] | None = None,
                        max_frames: int = 64, progress: bool = False) -> dict[str, VideoSet]:
    """The videos of :data:`SETS` from their catalogs, at ``encoder``'s stored size (successful episodes only).

    Human videos of training tasks, splits ``train`` (the first
    ``human_per_task`` of each task, or all) and ``val`` (all); robot demos of split ``train`` in ``robot_catalog`` (the first
    ``robot_per_task`` of each task by catalog id: the training set is large)
    and of split ``val`` in ``robot_val_catalog``. A catalog left ``None``
    leaves its set out. ``tasks``: only these tasks' videos (default every
    training task's), e.g. the ten an object probe trained on.
    """
    from bcz_lib.tasks import is_heldout

    size = encoder.config.resize_to
    read = lambda catalog, kind, split, per_task=None: VideoSet.from_catalog(  # noqa: E731
        catalog, kind=kind, split=split, tasks=tasks, frame_size=size, max_frames=max_frames, per_task=per_task,
        progress=progress)
    robot = ("expert", "hgdagger")
    sets = {"human_train": read(human_catalog, "human", "train", human_per_task),
            "human_val": read(human_catalog, "human", "val")}
    if robot_catalog is not None:
        sets["robot_train"] = read(robot_catalog, robot, "train", robot_per_task)
    if robot_val_catalog is not None:
        sets["robot_val"] = read(robot_val_catalog, robot, "val")
    return {name: v.subset([i for i, t in enumerate(v.tasks) if not is_heldout(t)]) for name, v in sets.items()}


__all__ = ["AVERAGED", "SETS", "accuracy_cell", "averaged_accuracy", "bottleneck_activity", "centroid_accuracy", "correlation", "diagnose",
           "diagnose_embeddings", "load_diagnosis_sets", "nearest_other_sentence", "pairwise_spread", "set_summary",
           "within_between"]
