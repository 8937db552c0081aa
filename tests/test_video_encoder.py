"""The video task encoder of chapter 6 (paper §5.1, App. E, App. F): frames, tiles, augmentation, network,
losses, the training step, task vectors, metrics and the exercise graders. Tiny sizes throughout."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest
import torch

from bcz_lib import video_embeddings, video_training
from bcz_lib import video_encoder as ve
from bcz_lib.conditioning import TaskVectors, embedding_table
from bcz_lib.exercises import ch6
from bcz_lib.runs import PROVENANCE
from bcz_lib.dataset import TrainingSet
from bcz_lib.tasks import train_tasks

TINY = ve.VideoEncoderConfig(width=8, frame_size=16)
TASKS = ("knock the eraser over", "pick up the ceramic cup", "push the eraser across the table")


def stub(*_args, **_kwargs):
    raise NotImplementedError


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """One torch thread: the book's 2 cores are usually shared, and two threads then crawl (bcz_lib.policy)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# --------------------------------------------------------------------------- frames and tiles
def test_subsample_uniform_at_test_time_keeps_first_and_last():
    idx = ve.subsample_indices(96, 20, train=False)
    assert len(idx) == 20 and idx[0] == 0 and idx[-1] == 95
    steps = np.diff(idx)
    assert steps.min() >= 4 and steps.max() <= 6  # a uniform frame rate (95 / 19 = 5)
    assert np.array_equal(idx, ve.subsample_indices(96, 20, train=False))  # nothing random


def test_subsample_random_in_training_keeps_first_and_last():
    rng = np.random.default_rng(0)
    draws = [ve.subsample_indices(60, 20, train=True, rng=rng) for _ in range(5)]
    for idx in draws:
        assert len(idx) == 20 and idx[0] == 0 and idx[-1] == 59
        assert np.all(np.diff(idx) > 0)  # enough frames: no repeats, in order
    assert len({tuple(d) for d in draws}) > 1
    short = ve.subsample_indices(7, 20, train=True, rng=rng)  # a short human video repeats frames
    assert len(short) == 20 and short[0] == 0 and short[-1] == 6 and np.all(np.diff(short) >= 0)
    assert np.array_equal(ve.subsample_indices(1, 20), np.zeros(20, int))
    with pytest.raises(ValueError):
        ve.subsample_indices(0, 20)


def test_tile_shape_and_layout():
    frames = np.zeros((20, 3, 4, 3), np.uint8)
    frames[:, 0, 0, 0] = np.arange(20)
    tile = ve.tile_frames(frames)
    assert tile.shape == (12, 20, 3)
    assert tile[0, 0, 0] == 0 and tile[9, 16, 0] == 19  # first frame top left, last bottom right
    assert tile[0, 4, 0] == 1 and tile[3, 0, 0] == 5  # row by row
    torch_tile = ve.tile_frames(torch.from_numpy(frames))
    assert np.array_equal(torch_tile.numpy(), tile)
    chw = torch.from_numpy(frames).permute(0, 3, 1, 2)[None]  # (1, 20, 3, H, W)
    assert np.array_equal(ve.tile_batch(chw)[0].permute(1, 2, 0).numpy(), tile)
    with pytest.raises(ValueError):
        ve.tile_frames(frames[:19])


def _cells(tile: torch.Tensor, s: int) -> list[torch.Tensor]:
    return [tile[:, r * s:(r + 1) * s, c * s:(c + 1) * s] for r in range(4) for c in range(5)]


def test_augmentation_is_drawn_once_per_video():
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (18, 18, 3), dtype=np.uint8)
    clips = np.broadcast_to(frame, (6, 20, 18, 18, 3)).copy()  # every frame of every video the same
    g = torch.Generator().manual_seed(0)
    tiles = ve.augment_videos(clips, TINY, train=True, generator=g)
    assert tiles.shape == (6, 3, 64, 80)
    for tile in tiles:  # same crop, flip and jitter for all 20 frames of a video
        cells = _cells(tile, 16)
        assert all(torch.equal(cells[0], c) for c in cells[1:])
    assert not all(torch.equal(tiles[0], t) for t in tiles[1:])  # but different videos differ
    test = ve.augment_videos(clips, TINY, train=False)
    assert torch.equal(test, ve.augment_videos(clips, TINY, train=False))  # test time: deterministic


def test_random_reflections():
    cfg = ve.VideoEncoderConfig(width=8, frame_size=16, crop_fraction=1.0, brightness=0, contrast=0, saturation=0,
                                hue=0, flip_y=False)
    frame = np.random.default_rng(2).integers(0, 256, (16, 16, 3), dtype=np.uint8)
    clips = np.broadcast_to(frame, (16, 20, 16, 16, 3)).copy()
    plain = ve.augment_videos(clips[:1], cfg, train=False)[0]
    tiles = ve.augment_videos(clips, cfg, train=True, generator=torch.Generator().manual_seed(3))
    mirrored = ve.tile_batch(torch.from_numpy(frame[:, ::-1].copy()).permute(2, 0, 1).float().div(255)
                             .expand(1, 20, 3, 16, 16))[0]
    kinds = [("plain" if torch.allclose(t, plain, atol=1e-6) else "mirror" if torch.allclose(t, mirrored, atol=1e-6)
              else "other") for t in tiles]
    assert "other" not in kinds and {"plain", "mirror"} <= set(kinds)


# --------------------------------------------------------------------------- the network
def test_embeddings_are_unit_vectors_of_the_language_dimension():
    torch.manual_seed(0)
    encoder = ve.VideoEncoder(TINY)
    clips = np.random.default_rng(4).integers(0, 256, (3, 20, 18, 18, 3), dtype=np.uint8)
    z = encoder.encode(clips, train=True, generator=torch.Generator().manual_seed(0))
    assert z.shape == (3, 384)
    assert torch.allclose(z.norm(dim=1), torch.ones(3), atol=1e-5)
    videos = [np.random.default_rng(i).integers(0, 256, (n, 18, 18, 3), dtype=np.uint8) for i, n in enumerate((5, 40))]
    e = ve.embed_videos(encoder, videos)
    assert e.shape == (2, 384) and np.allclose(np.linalg.norm(e, axis=1), 1, atol=1e-5)
    assert np.allclose(e, ve.embed_videos(encoder, videos))  # test time: deterministic
    from bcz_lib.policy import FiLMBlock

    assert any(isinstance(m, FiLMBlock) for m in encoder.modules())  # the policy's blocks, reused


def test_encoder_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    encoder = ve.VideoEncoder(TINY).eval()
    path = ve.save_video_encoder(tmp_path / "enc.safetensors", encoder, {"step": 3})
    loaded, extra = ve.load_video_encoder(path)
    videos = [np.random.default_rng(5).integers(0, 256, (12, 18, 18, 3), dtype=np.uint8)]
    assert extra["step"] == 3 and loaded.config == TINY
    assert np.allclose(ve.embed_videos(encoder, videos), ve.embed_videos(loaded, videos), atol=1e-6)


# --------------------------------------------------------------------------- losses
def test_cosine_loss_zero_for_identical_two_for_opposite():
    v = torch.nn.functional.normalize(torch.randn(4, 384, generator=torch.Generator().manual_seed(0)), dim=1)
    assert float(video_training.cosine_language_loss(v, v)) == pytest.approx(0.0, abs=1e-6)
    assert float(video_training.cosine_language_loss(v, -v)) == pytest.approx(2.0, abs=1e-6)
    # a distance of directions
    assert float(video_training.cosine_language_loss(3 * v, v)) == pytest.approx(0.0, abs=1e-6)
    orthogonal = torch.tensor([[1.0, 0.0]]), torch.tensor([[0.0, 1.0]])
    assert float(video_training.cosine_language_loss(*orthogonal)) == pytest.approx(1.0)


def test_contrastive_loss():
    eye = torch.eye(3)
    # separated by more than the margin
    assert float(video_training.contrastive_loss(eye, eye, [0, 1, 2], margin=0.5)) == 0.0
    swapped = eye[[1, 0, 2]]
    assert float(video_training.contrastive_loss(eye, swapped, [0, 1, 2], margin=0.1)) > 0.5
    same = torch.ones(2, 4)
    assert float(video_training.contrastive_loss(same, same, [5, 5])) == 0.0  # rows of one task are never negatives


def test_sample_batch_modes():
    human, robot = np.array([0, 0, 1, 2, 2]), np.array([0, 1, 1, 2])
    rng = np.random.default_rng(0)
    h, r = video_training.sample_batch("task", human, robot, 3, 8, rng)
    assert len(h) == len(r) == 8 and np.array_equal(human[h], robot[r])  # pairs of one task
    h, r = video_training.sample_batch("50-50", human, robot, 3, 8, rng)
    assert len(h) == len(r) == 8
    h, r = video_training.sample_batch("uniform", human, robot, 3, 8, rng)
    assert len(h) + len(r) == 16 and h.max(initial=0) < 5 and r.max(initial=0) < 4
    with pytest.raises(ValueError):
        video_training.VideoTrainConfig(loss="bcz", batch_mode="uniform")


# --------------------------------------------------------------------------- the training step
def _videos(kind: str, per_task: int, seed: int) -> ve.VideoSet:
    rng = np.random.default_rng(seed)
    out = ve.VideoSet([], [], [], [], [], [])
    for t, sentence in enumerate(TASKS):
        for k in range(per_task):
            out.videos.append(rng.integers(0, 256, (int(rng.integers(6, 30)), 18, 18, 3), dtype=np.uint8))
            out.tasks.append(sentence)
            out.kinds.append(kind)
            out.ids.append(100 * t + k)
            out.splits.append("train")
            out.rollouts.append(None)
    return out


def _states(robot: ve.VideoSet) -> TrainingSet:
    rng = np.random.default_rng(9)
    per = 4
    n = per * len(robot)
    slot = {s: i for i, s in enumerate(TASKS)}
    episode = np.repeat(np.arange(len(robot)), per)
    return TrainingSet(images=rng.integers(0, 256, (n, 36, 36, 3), dtype=np.uint8), image_index=np.arange(n),
                       task_slot=np.array([slot[robot.tasks[e]] for e in episode]), task_id=np.zeros(n, np.int64),
                       trajectory=np.concatenate([rng.normal(0, 0.02, (n, 10, 6)), rng.integers(0, 2, (n, 10, 1))],
                                                 -1).astype(np.float32),
                       mask=np.ones((n, 10), bool), episode=episode, step=np.tile(np.arange(per), len(robot)),
                       sentences=TASKS, episode_ids=np.asarray(robot.ids), episode_task_slot=np.array(
                           [slot[t] for t in robot.tasks]))


def _language() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(11)
    out = {}
    for t in train_tasks():
        v = rng.normal(size=384)
        out[t.sentence] = (v / np.linalg.norm(v)).astype(np.float32)
    return out


def _config(**kw) -> video_training.VideoTrainConfig:
    return video_training.VideoTrainConfig(**{"width": 8, "frame_size": 16, "policy_width": 8, "image_size": 32,
                                              "batch_tasks": 3, "lr": 1e-3, "progress": False, "checkpoint_every": 0,
                                              "threads": 1, **kw})


def test_sentence_softmax_loss_is_low_when_the_own_sentence_is_nearest():
    sentences = torch.eye(4)[:, :3].contiguous()  # three unit sentences (and one zero row never used)
    own = torch.tensor([0, 1, 2])
    right = video_training.sentence_softmax_loss(sentences[:3] * 5, sentences[:3], own)  # scale does not matter
    between = video_training.sentence_softmax_loss(torch.ones(3, 3), sentences[:3], own)  # equidistant: log 3
    wrong = video_training.sentence_softmax_loss(sentences[[1, 2, 0]], sentences[:3], own)
    assert right < 1e-6 and between.item() == pytest.approx(np.log(3), rel=1e-5) and wrong > 19


@pytest.mark.parametrize("loss", ["bcz", "tecnet", "language", "sentence-softmax"])
def test_one_step_lowers_the_loss_on_a_fixed_batch(loss):
    human, robot = _videos("human", 2, 0), _videos("expert", 2, 1)
    trainer = video_training.VideoTrainer(_config(loss=loss), human, robot, _language(), _states(robot))
    if loss == "sentence-softmax":  # among the 100 training sentences, video accuracy's candidates
        assert trainer.candidates.shape == (100, 384) and len(trainer.candidate_of) == len(trainer.sentences)
        assert all(train_tasks()[int(i)].sentence == s for i, s in zip(trainer.candidate_of, trainer.sentences))
    before = trainer.losses(0)
    assert {"bcz": {"bc", "lang_human", "lang_robot"}, "tecnet": {"bc", "contrastive"},
            "language": {"lang_human", "lang_robot"},
            "sentence-softmax": {"softmax_human", "softmax_robot"}}[loss] <= set(before)
    assert float(before["loss"].detach()) == pytest.approx(sum(float(v.detach()) for k, v in before.items() if k != "loss"), rel=1e-5)
    trainer.train_step()  # batch 0 again
    with torch.no_grad():
        after = trainer.losses(0)
    assert float(after["loss"]) < float(before["loss"].detach())


def test_sentence_softmax_candidates_are_video_accuracys_where_the_language_mapping_lacks_a_sentence():
    human, robot = _videos("human", 2, 0), _videos("expert", 2, 1)
    language = _language()
    absent = next(s for s in video_embeddings.candidate_sentences() if s not in human.sentences + robot.sentences)
    del language[absent]  # a training sentence no video shows: left out of the candidates, as video accuracy does
    assert video_embeddings.candidate_sentences(language) == [s for s in video_embeddings.candidate_sentences()
                                                             if s != absent]
    trainer = video_training.VideoTrainer(_config(loss="sentence-softmax"), human, robot, language, None)
    assert trainer.candidates.shape == (99, 384)
    del language[human.tasks[0]]  # a sentence a video shows: named
    with pytest.raises(KeyError, match=f"no language embedding for {human.tasks[0]!r}"):
        video_training.VideoTrainer(_config(loss="sentence-softmax"), human, robot, language, None)


def test_term_gradients_measure_each_loss_terms_pull_on_the_encoder():
    human, robot = _videos("human", 2, 0), _videos("expert", 2, 1)
    trainer = video_training.VideoTrainer(_config(loss="bcz"), human, robot, _language(), _states(robot))
    before = {name: {k: v.clone() for k, v in m.state_dict().items()} for name, m in trainer.modules().items()}
    g = video_training.term_gradients(trainer, batches=2)
    assert set(g) == {"bc", "lang_human", "lang_robot"} and all(v > 0 for v in g.values())
    for name, m in trainer.modules().items():  # measured, not trained: weights and batch-norm statistics unchanged
        assert all(torch.equal(before[name][k], v) for k, v in m.state_dict().items())
    assert all(p.grad is None for p in trainer.encoder.parameters())
    with torch.no_grad():  # an embedding layer scaled by 0 cuts the language terms' gradient everywhere above it
        trainer.encoder.out.weight.zero_()
        trainer.encoder.out.bias.fill_(1.0)
    assert video_training.term_gradients(trainer, batches=1)["lang_human"] < g["lang_human"] / 10


def test_heldout_videos_are_refused_for_training():
    human = _videos("human", 1, 0)
    human.tasks[0] = "pick up apple"  # a held-out task
    with pytest.raises(ValueError, match="held-out"):
        video_training.VideoTrainer(_config(loss="language"), human, _videos("expert", 1, 1), _language())


def test_train_run_writes_encoder_and_accuracy(tmp_path):
    human, robot = _videos("human", 2, 0), _videos("expert", 2, 1)
    val = _videos("human", 1, 5)
    res = video_training.train_video_encoder(_config(loss="bcz", steps=2, out=str(tmp_path / "run")),
                                             language=_language(), data=(human, robot, _states(robot)), val=val)
    assert res.step == 2 and len(res.losses) == 2 and 0.0 <= res.accuracy <= 1.0
    encoder, extra = ve.load_video_encoder(res.encoder_path)
    assert extra["loss"] == "bcz" and (tmp_path / "run" / "policy.safetensors").is_file()
    assert set(PROVENANCE) <= set(json.loads((tmp_path / "run" / "result.json").read_text()))


def test_a_run_with_the_bc_term_stopped_at_until_step_resumes_to_the_same_weights(tmp_path):
    human, robot = _videos("human", 2, 0), _videos("expert", 2, 1)
    data = (human, robot, _states(robot))
    whole = video_training.train_video_encoder(_config(loss="bcz", steps=3, out=str(tmp_path / "whole")),
                                               language=_language(), data=data, val=human)
    video_training.train_video_encoder(_config(loss="bcz", steps=3, until_step=1, out=str(tmp_path / "p")),
                                       language=_language(), data=data, val=human)
    rest = video_training.train_video_encoder(_config(loss="bcz", steps=3, out=str(tmp_path / "p")),
                                              language=_language(), data=data, val=human)
    assert rest.losses == pytest.approx(whole.losses[1:], rel=1e-5)  # the policy and its Adam state resumed too
    from bcz_lib.policy import load_policy

    a, b = (load_policy(tmp_path / d / "policy.safetensors").policy.state_dict() for d in ("whole", "p"))
    assert all(torch.allclose(a[k].float(), b[k].float(), atol=1e-6) for k in a)  # the co-trained policy too


def test_a_run_stopped_at_until_step_resumes_to_the_same_weights(tmp_path):
    human, robot = _videos("human", 2, 0), _videos("expert", 2, 1)
    data = (human, robot, None)
    whole = video_training.train_video_encoder(_config(loss="language", steps=3, out=str(tmp_path / "whole")),
                                               language=_language(), data=data, val=human)
    part = video_training.train_video_encoder(_config(loss="language", steps=3, until_step=2, out=str(tmp_path / "p")),
                                              language=_language(), data=data, val=human)
    assert part.step == 2 and part.accuracy is None and part.encoder_path.name == "encoder_step2.safetensors"
    assert not (tmp_path / "p" / "result.json").exists() and (tmp_path / "p" / "checkpoint.pt").is_file()
    assert ve.load_video_encoder(part.encoder_path)[1]["of_steps"] == 3
    written = part.encoder_path.stat().st_mtime_ns
    same = video_training.train_video_encoder(_config(loss="language", steps=3, until_step=2, out=str(tmp_path / "p")))
    assert same.step == 2 and same.encoder_path == part.encoder_path  # the part rerun: no data, nothing rewritten
    assert part.encoder_path.stat().st_mtime_ns == written
    rest = video_training.train_video_encoder(_config(loss="language", steps=3, out=str(tmp_path / "p")),
                                              language=_language(), data=data, val=human)
    assert rest.step == 3 and len(rest.losses) == 1 and rest.losses[0] == pytest.approx(whole.losses[-1], rel=1e-5)
    a, b = (ve.load_video_encoder(r.encoder_path)[0].state_dict() for r in (whole, rest))
    assert all(torch.allclose(a[k].float(), b[k].float(), atol=1e-6) for k in a)
    with pytest.raises(ValueError, match="until_step"):
        _config(steps=3, until_step=3)
    steps = [json.loads(line)["step"] for line in (tmp_path / "p" / "metrics.jsonl").read_text().splitlines()
             if "loss" in json.loads(line)]
    assert steps == [1, 2, 3]  # each step's row once, across the two parts
    result = json.loads((tmp_path / "p" / "result.json").read_text())
    assert result["wall_s"] >= round(part.wall_s, 2)  # the parts' wall time, summed
    assert not Path(_config().human_catalog).exists()
    again = video_training.train_video_encoder(_config(loss="language", steps=3, until_step=2, out=str(tmp_path / "p")))
    assert again.encoder_path == part.encoder_path and again.step == 3  # part 1 rerun after the end: a no-op
    # that loads no videos (the config's catalogs do not even exist)
    video_training.train_video_encoder(_config(loss="language", steps=3, out=str(tmp_path / "p")))  # no data
    assert json.loads((tmp_path / "p" / "result.json").read_text()) == result  # a finished run is left as it is
    (tmp_path / "p" / "encoder_step2.safetensors").unlink()
    with pytest.raises(ValueError, match="past --until-step 2"):
        video_training.train_video_encoder(_config(loss="language", steps=3, until_step=2, out=str(tmp_path / "p")),
                                           language=_language(), data=data, val=human)


# --------------------------------------------------------------------------- task vectors and metrics
def test_task_vectors(tmp_path):
    torch.manual_seed(0)
    encoder = ve.VideoEncoder(TINY)
    videos = _videos("human", 3, 2)
    vectors = video_embeddings.compute_task_vectors(encoder, videos, per_task=2, seed=0)
    assert set(vectors) == set(TASKS) and vectors.info["videos"] == {s: 2 for s in TASKS}
    for v in vectors.values():
        assert v.shape == (384,) and np.linalg.norm(v) == pytest.approx(1.0, abs=1e-5)
    assert isinstance(vectors, Mapping)  # evaluate_policy(embeddings=vectors)
    table = vectors.embed(list(TASKS))  # bcz_lib.train.train(encoder=vectors)
    assert table.shape == (3, 384)
    loaded = TaskVectors.load(vectors.save(tmp_path / "vectors.npz"))
    assert all(np.allclose(loaded[s], vectors[s]) for s in TASKS) and loaded.info["per_task"] == 2
    with pytest.raises(KeyError, match="no task vector"):
        vectors.embed(["stand the bottle upright"])
    assert np.allclose(embedding_table(list(TASKS), "video", vectors)[0], vectors[TASKS[0]])


def test_video_accuracy_and_similarity_matrix():
    language = _language()
    videos = _videos("human", 2, 3)
    perfect = np.stack([language[t] for t in videos.tasks])
    res = video_embeddings.video_accuracy(perfect, videos, language)
    assert res["accuracy"] == 1.0 and res["videos"] == 6
    wrong = np.roll(perfect, 2, axis=0)  # each video now points at another task's sentence
    assert video_embeddings.video_accuracy(wrong, videos, language)["accuracy"] == 0.0
    per_task = {t: language[t] for t in ("place towel in tray", "wipe red bowl with towel", *TASKS)}
    m, names = video_embeddings.similarity_matrix(per_task)
    assert names[:3] == ["knock the eraser over", "pick up the ceramic cup", "push the eraser across the table"]
    assert names[3:] == sorted(names[3:])  # App. F: the 21-task family first, then alphabetical
    assert m.shape == (5, 5) and np.allclose(np.diag(m), 1, atol=1e-6) and np.allclose(m, m.T)



def test_nearest_agreement_tells_skill_from_family():
    language = _language()
    names = ["knock the eraser over", "knock the bottle over", "pick up the ceramic cup", "place towel in tray"]
    exact = {s: np.asarray(language[s]) for s in names}
    assert video_embeddings.nearest_agreement(exact, language) == {"task": 1.0, "skill": 1.0, "family": 1.0, "tasks": 4}
    # the two "knock over" tasks share one vector; the cup and the towel share another (different families)
    a, b = np.eye(8)[0], np.eye(8)[1]
    grouped = dict(zip(names, (a, a + 1e-3 * b, b, b + 1e-3 * a)))
    res = video_embeddings.nearest_agreement(grouped)
    assert res["task"] == 0.0 and res["skill"] == 0.5 and res["family"] == 0.5 and res["tasks"] == 4

# --------------------------------------------------------------------------- exercises
def test_tile_grader():
    assert ch6.check_tile(ve.tile_frames).passed
    grade = ch6.check_tile(stub)
    assert not grade.passed and "not attempted" in grade.message
    wrong = ch6.check_tile(lambda f: f.reshape(4 * f.shape[1], 5 * f.shape[2], 3))  # no transpose
    assert not wrong.passed and "Hint" in wrong.message
    column_major = ch6.check_tile(lambda f: ve.tile_frames(f.reshape(5, 4, *f.shape[1:]).swapaxes(0, 1)
                                                          .reshape(f.shape)))
    assert not column_major.passed and "row by row" in column_major.message


def test_cosine_loss_grader():
    assert ch6.check_cosine_loss(video_training.cosine_language_loss).passed
    grade = ch6.check_cosine_loss(stub)
    assert not grade.passed and "not attempted" in grade.message
    unnormalised = ch6.check_cosine_loss(lambda v, l: (1 - (v * l).sum(-1)).mean())
    assert not unnormalised.passed and "Hint" in unnormalised.message
    similarity = ch6.check_cosine_loss(lambda v, l: torch.nn.functional.cosine_similarity(v, l).mean())
    assert not similarity.passed


# --------------------------------------------------------------------------- CLI
def test_cli_vectors_from_recorded_human_videos(tmp_path, capsys):
    from bcz_lib.commands import main
    from bcz_lib.human_videos import collect_human_videos

    tasks = ["knock the eraser over", "knock the bottle over"]
    collect_human_videos(tasks, 4, tmp_path / "human", views=2, image_size=32, distractors=1, seed=0, progress=False)
    torch.manual_seed(0)
    enc = ve.save_video_encoder(tmp_path / "enc.safetensors", ve.VideoEncoder(TINY))
    out = tmp_path / "vectors.npz"
    rc = main(["train-video", "vectors", "--encoder", str(enc), "--catalog", str(tmp_path / "human"), "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    vectors = TaskVectors.load(out)
    assert set(vectors) == set(tasks) and vectors.dim == 384
    assert vectors.info["command"].startswith("bcz train-video vectors --encoder ")
    assert set(PROVENANCE) <= set(vectors.info)
    assert main(["train-video"]) == 2
    assert main(["train-video", "vectors", "--encoder", str(enc), "--catalog", str(tmp_path / "human"), "--heldout",
                 "--out", str(tmp_path / "none.npz")]) == 2  # no held-out videos recorded: a clear error
    assert main(["train-video", "encoder", "--robot-catalog", str(tmp_path / "missing"), "--human-catalog",
                 str(tmp_path / "human"), "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    from bcz_lib.video_training import VideoTrainConfig, load_training_data

    first = VideoTrainConfig(robot_catalog=str(tmp_path / "human"), human_catalog=str(tmp_path / "human"),
                             loss="language", human_per_task=1)
    with pytest.raises(ValueError, match="robot demos"):  # the human catalog holds no robot demos
        load_training_data(first, progress=False)
    one = ve.VideoSet.from_catalog(tmp_path / "human", split="train", per_task=first.human_per_task, frame_size=16)
    assert sorted(one.tasks) == sorted(tasks)  # the first video of each task, what --human-per-task 1 trains on
    with pytest.raises(ValueError, match="human_per_task must be >= 1"):
        VideoTrainConfig(human_per_task=0)
    from bcz_lib.video_training import held_out_videos

    every = held_out_videos(first)
    assert len(every) and set(every.splits) == {"val"} and sorted(every.sentences) == sorted(tasks)
    probe = held_out_videos(VideoTrainConfig(human_catalog=str(tmp_path / "human"), tasks=tasks[:1]))
    assert set(probe.tasks) == {tasks[0]} and len(probe) == every.tasks.count(tasks[0])  # a probe's own tasks only
    assert held_out_videos(VideoTrainConfig(human_catalog=str(tmp_path / "missing"))) is None


def test_subsample_grader():
    assert ch6.check_subsample(ve.subsample_indices).passed
    grade = ch6.check_subsample(stub)
    assert not grade.passed and "not attempted" in grade.message
    floor = ch6.check_subsample(lambda n, k=20, train=False, rng=None: np.linspace(0, n - 1, k).astype(int))
    assert not floor.passed and "linspace" in floor.message  # truncation instead of rounding
    no_last = ch6.check_subsample(lambda n, k=20, train=False, rng=None: ve.subsample_indices(n, k, False) if not train
                                 else np.sort(np.r_[0, rng.choice(np.arange(1, n), k - 1, replace=n - 1 < k - 1)]))
    assert not no_last.passed and "last frame" in no_last.message
