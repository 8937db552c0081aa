"""What a trained video encoder gives: task vectors and their metrics (chapter 6; paper §5.1, App. D, E, F).

**Task vectors** (BC-Z's second stage, App. D/E pseudocode):
:func:`compute_task_vectors` averages the embeddings of 10 videos per task
and L2-normalises them; a policy is then trained on these frozen vectors
(plus the usual N(0, 0.1) noise, :mod:`bcz_lib.train`), see
:func:`train_video_policy`. They are a :class:`bcz_lib.conditioning.TaskVectors`
(which owns their file format): both a mapping sentence -> vector
(``embeddings=`` of :func:`bcz_lib.evaluate.evaluate_policy`) and an
``encoder=`` for :func:`bcz_lib.train.train`.

**Metrics**: :func:`video_accuracy` (a held-out video of a training task is
right when its embedding is closest to its own task's sentence among the
100 training tasks; ``table:video-batch``) and :func:`similarity_matrix`
(App. F's task-by-task cosine similarity of mean video embeddings, ordered
by :func:`appendix_f_order`); :func:`nearest_agreement` says whether a
task's nearest neighbour shares its skill or only its family.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bcz_lib.conditioning import TaskVectors, embedding_table
from bcz_lib.video_encoder import VideoEncoder, VideoSet, embed_videos


def compute_task_vectors(encoder: VideoEncoder, videos: VideoSet, *, per_task: int = 10, seed: int = 0,
                         tasks: Sequence[str] | None = None) -> TaskVectors:
    """Average the test-time embeddings of ``per_task`` videos of each task, L2-normalised (App. D, E).

    Videos are picked at random (seeded) when a task has more; a task with
    fewer uses all it has (``info["videos"]`` records how many).
    """
    rng = np.random.default_rng(seed)
    out, counts = {}, {}
    for sentence in (tasks or videos.sentences):
        rows = videos.of_task(sentence)
        if not rows:
            continue
        if len(rows) > per_task:
            rows = sorted(rng.choice(rows, size=per_task, replace=False).tolist())
        z = embed_videos(encoder, [videos.videos[i] for i in rows]).mean(axis=0)
        out[sentence] = z / max(float(np.linalg.norm(z)), 1e-12)
        counts[sentence] = len(rows)
    return TaskVectors(out, {"per_task": int(per_task), "seed": int(seed), "videos": counts})


def train_video_policy(task_vectors: str | os.PathLike, config: Any) -> Any:
    """BC-Z's second stage: train a policy on frozen task vectors (``bcz train --conditioning video --task-vectors``).

    ``config``: a :class:`bcz_lib.train.TrainConfig` (or dict); every training
    task of its catalog needs a vector in the ``task_vectors`` file. Its
    ``embedding_noise`` (0.1) is the paper's N(0, 0.1) on ``taskToVec``.
    """
    from bcz_lib.train import TrainConfig, train

    d = config.to_dict() if isinstance(config, TrainConfig) else dict(config)
    return train(TrainConfig.from_dict({**d, "conditioning": "video", "task_vectors": str(task_vectors)}))


def candidate_sentences(language: Any = None) -> list[str]:
    """The sentences a video is named among: the 100 training sentences, or, where ``language`` is a mapping
    sentence -> vector, those it has (what a training run validates on, and its sentence softmax normalises over).
    """
    from bcz_lib.tasks import train_tasks

    return [t.sentence for t in train_tasks() if not isinstance(language, Mapping) or t.sentence in language]


def video_accuracy(encoder: VideoEncoder | np.ndarray, videos: VideoSet, language: Any = None,
                   candidates: Sequence[str] | None = None) -> dict[str, Any]:
    """Share of videos whose embedding is closest (cosine) to their own task's sentence among ``candidates``.

    ``table:video-batch``'s measure: held-out videos of training tasks,
    candidates the 100 training tasks (default). ``encoder`` may also be the
    ``(N, D)`` embeddings of ``videos``. ``language``: a mapping sentence ->
    vector, an object with ``embed`` (default the frozen
    :class:`~bcz_lib.language.SentenceEncoder`) or a callable.
    """
    cands = list(candidates) if candidates is not None else candidate_sentences()
    table = embedding_table(cands, "language", language)
    table = table / np.linalg.norm(table, axis=1, keepdims=True).clip(1e-12)
    z = encoder if isinstance(encoder, np.ndarray) else embed_videos(encoder, videos.videos)
    outside = sorted({t for t in videos.tasks if t not in cands})
    if outside:
        raise ValueError(f"videos of tasks outside the candidates, e.g. {outside[0]!r}")
    if len(z) == 0:
        return {"accuracy": float("nan"), "videos": 0, "per_task": {}, "predicted": []}
    predicted = [cands[i] for i in np.argmax(z @ table.T, axis=1)]
    right = np.array([p == t for p, t in zip(predicted, videos.tasks)])
    per_task = {s: float(np.mean(right[[i for i, t in enumerate(videos.tasks) if t == s]])) for s in videos.sentences}
    return {"accuracy": float(right.mean()), "videos": int(len(right)), "per_task": per_task, "predicted": predicted}


def nearest_agreement(embeddings: Mapping[str, np.ndarray], language: Any = None) -> dict[str, float]:
    """What a task's mean video embedding is nearest to, and whether it shares the task, skill or family.

    Without ``language``: each task's nearest *other* task among ``embeddings``
    (App. F's question: are tasks grouped by what is done, or by the objects on
    the table, i.e. the family?). With ``language`` (a mapping or an encoder):
    the nearest of the 100 training sentences, as :func:`video_accuracy` does
    for single videos. Returns the shares ``{"task", "skill", "family"}`` and
    ``"tasks"``, the number of tasks (``"task"`` is 0 without ``language``).
    """
    from bcz_lib.tasks import get_task

    names = list(embeddings)
    z = np.stack([np.asarray(embeddings[s], np.float64) for s in names])
    z /= np.linalg.norm(z, axis=1, keepdims=True).clip(1e-12)
    if language is None:
        sim = z @ z.T
        np.fill_diagonal(sim, -np.inf)
        nearest = [names[j] for j in np.argmax(sim, axis=1)]
    else:
        cands = candidate_sentences()
        table = embedding_table(cands, "language", language).astype(np.float64)
        table /= np.linalg.norm(table, axis=1, keepdims=True).clip(1e-12)
        nearest = [cands[j] for j in np.argmax(z @ table.T, axis=1)]
    pairs = [(get_task(s), get_task(t)) for s, t in zip(names, nearest)]
    return {"task": float(np.mean([a.sentence == b.sentence for a, b in pairs])),
            "skill": float(np.mean([a.skill == b.skill for a, b in pairs])),
            "family": float(np.mean([a.family == b.family for a, b in pairs])), "tasks": len(names)}


def mean_embeddings(encoder: VideoEncoder, videos: VideoSet) -> dict[str, np.ndarray]:
    """Per task, the mean test-time embedding of all its videos (App. F averages all holdout videos)."""
    z = embed_videos(encoder, videos.videos)
    return {s: z[videos.of_task(s)].mean(axis=0) for s in videos.sentences}


def appendix_f_order(sentences: Sequence[str]) -> list[str]:
    """App. F's order: the 21-task family first (the paper's table order), then the rest alphabetically."""
    from bcz_lib.tasks import all_tasks

    rank = {t.sentence: i for i, t in enumerate(all_tasks()) if t.family == "21-task"}
    first = sorted((s for s in sentences if s in rank), key=rank.__getitem__)
    return first + sorted(s for s in sentences if s not in rank)


def similarity_matrix(embeddings: Mapping[str, np.ndarray], order: Sequence[str] | None = None) -> tuple[np.ndarray, list[str]]:
    """App. F's figure: ``M[i, j]`` = cosine similarity of the mean video embeddings of tasks ``i`` and ``j``.

    ``embeddings``: sentence -> vector (:func:`mean_embeddings`); ``order``
    default :func:`appendix_f_order`. Returns ``(M, sentences)``.
    """
    names = list(order) if order is not None else appendix_f_order(list(embeddings))
    z = np.stack([np.asarray(embeddings[s], np.float64) for s in names])
    z /= np.linalg.norm(z, axis=1, keepdims=True).clip(1e-12)
    return (z @ z.T).astype(np.float32), names


__all__ = ["appendix_f_order", "candidate_sentences", "compute_task_vectors", "mean_embeddings", "nearest_agreement", "similarity_matrix",
           "train_video_policy", "video_accuracy"]
