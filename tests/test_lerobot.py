"""The LeRobot export, ``bcz export lerobot`` (issue 23 item 3; chapter 2; paper §4, App. A, B).

The first tests need no ``lerobot``: the frame layout and the refusals of bad input, which happen before
``lerobot`` is imported. The round trip needs ``lerobot`` (Python >= 3.12, the ``lerobot`` extra): it runs in
``.venv-lerobot`` (``make test-lerobot``), where a tiny catalog is exported through the command line and loaded
back with ``lerobot``'s own ``LeRobotDataset``, offline, with both of its video decoders. Under the book's
Python 3.11 those tests skip, and :func:`test_round_trip_in_the_lerobot_venv` runs them in ``.venv-lerobot``
instead, so that ``make test``'s one pytest summary counts them.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from bcz_lib import lerobot_export as lx
from bcz_lib.catalog import Catalog
from bcz_lib.commands import main
from bcz_lib.episodes import Episode, write_episode
from bcz_lib.modes import IMAGE_SIZE

from test_episodes import make_episode

REPO = Path(__file__).resolve().parents[1]
LEROBOT_PYTHON = REPO / ".venv-lerobot" / "bin" / "python"
HAVE_LEROBOT = importlib.util.find_spec("lerobot") is not None
SIZE = IMAGE_SIZE  # the head camera's default side, 64
#: (task, steps, success at recording time); episode 2 is relabelled in the catalog, episode 4 has no step.
EPISODES = [("pick up the ceramic cup", 7, True), ("pick up the ceramic cup", 5, True),
            ("knock the eraser over", 9, False), ("knock the eraser over", 0, True)]
RELABELLED = {2: False}


def smooth_episode(task: str, t: int, success: bool, seed: int) -> Episode:
    """An episode whose images a lossy video codec keeps: a gradient that brightens each step, a moving square."""
    episode = make_episode(t=t, task=task, success=success, size=SIZE, seed=seed)
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    images = np.empty((t + 1, SIZE, SIZE, 3), np.uint8)
    for k in range(t + 1):
        base = 40 + 12 * k + 2 * xx + yy
        frame = np.stack([base, 200 - base // 2 + 20 * seed, np.full_like(base, 90 + 10 * seed)], axis=-1)
        x0 = 2 + 2 * k
        frame[8:20, x0:x0 + 10] = (230, 40, 40)
        images[k] = np.clip(frame, 0, 255)
    episode.images = images
    episode.interventions = np.arange(t) % 3 == 1
    episode.engaged = np.ones(t, bool)
    return episode


def tiny_catalog(root: Path) -> Path:
    """Four episodes of two tasks under ``root`` (one relabelled after recording, one with no step)."""
    with Catalog(root / "catalog.sqlite") as cat:
        for i, (task, t, success) in enumerate(EPISODES):
            path = write_episode(root / "episodes" / f"{i:06d}.npz", smooth_episode(task, t, success, seed=i))
            cat.add(path, split="train")
        for episode_id, success in RELABELLED.items():
            cat.relabel(episode_id, success)
    return root


# ---------------------------------------------------------------- without lerobot


def test_frames_follow_the_lerobot_layout():
    episode = smooth_episode("knock the eraser over", 4, True, seed=1)
    spec = lx.features(SIZE)
    frames = list(lx.episode_frames(episode))
    assert len(frames) == episode.length == 4  # the final observation has no action: left out
    for t, frame in enumerate(frames):
        assert set(frame) == set(spec) | {"task"} and frame["task"] == "knock the eraser over"
        for key, ft in spec.items():
            assert np.asarray(frame[key]).shape == tuple(ft["shape"]), key
        np.testing.assert_array_equal(frame["action"], episode.actions[t])
        np.testing.assert_array_equal(frame[lx.IMAGE_KEY], episode.images[t])
        assert frame[lx.STATE_KEY].dtype == np.float32 and frame[lx.STATE_KEY][7] == episode.gripper[t, 0]
        np.testing.assert_array_equal(frame[lx.STATE_KEY][8:], episode.joints[t])
        assert frame["intervention"][0] == episode.interventions[t]
        assert frame["next.done"][0] == (t == 3) and frame["next.success"][0] == (t == 3)
    assert not any(f["next.success"][0] for f in lx.episode_frames(episode, success=False))
    assert len(spec["action"]["names"]) == 7 and len(spec[lx.STATE_KEY]["names"]) == 15
    assert lx.episode_fps(episode) == 10


def test_export_refuses_bad_input_and_touches_nothing(tmp_path, capsys):
    rc = main(["export", "lerobot", "--catalog", str(tmp_path / "nowhere"), "--out", str(tmp_path / "out")])
    assert rc == 2 and "no catalog" in capsys.readouterr().err and not (tmp_path / "out").exists()
    assert not (tmp_path / "nowhere").exists()

    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "keep.txt").write_text("mine")
    cat = tiny_catalog(tmp_path / "demos")
    for extra, needle in (([], "--force"), (["--force"], "no LeRobot dataset")):
        rc = main(["export", "lerobot", "--catalog", str(cat), "--out", str(occupied), *extra])
        assert rc == 2 and needle in capsys.readouterr().err
    assert [p.name for p in occupied.iterdir()] == ["keep.txt"] and (occupied / "keep.txt").read_text() == "mine"

    with Catalog(tmp_path / "empty" / "catalog.sqlite"):
        pass
    rc = main(["export", "lerobot", "--catalog", str(tmp_path / "empty"), "--out", str(tmp_path / "out")])
    assert rc == 2 and "holds no episodes" in capsys.readouterr().err

    (cat / "episodes" / "000001.npz").unlink()
    rc = main(["export", "lerobot", "--catalog", str(cat), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "episodes/000001.npz" in err and "bcz db check" in err and not (tmp_path / "out").exists()
    assert main(["export"]) == 2


@pytest.mark.skipif(HAVE_LEROBOT, reason="lerobot is installed here")
def test_export_without_lerobot_names_the_extra(tmp_path, capsys):
    rc = main(["export", "lerobot", "--catalog", str(tiny_catalog(tmp_path / "demos")), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and 'pip install -e ".[lerobot]"' in err and "3.12" in err
    assert not (tmp_path / "o").exists() and [p.name for p in tmp_path.iterdir()] == ["demos"]


@pytest.mark.skipif(HAVE_LEROBOT, reason="lerobot is installed here: the round trip below runs in this interpreter")
def test_round_trip_in_the_lerobot_venv():
    """The round trip in ``.venv-lerobot`` (built by ``make test`` and ``make test-lerobot``)."""
    if not (LEROBOT_PYTHON.parent.parent / ".bcz-installed").exists():  # the Makefile's stamp: the install finished
        message = ("no .venv-lerobot, or one whose install did not finish: `make test-lerobot` builds it (lerobot "
                   "needs Python >= 3.12)")
        if os.environ.get("CI"):
            pytest.fail(f"CI runs the LeRobot round trip, but there is {message}")
        pytest.skip(message)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    result = subprocess.run([str(LEROBOT_PYTHON), "-m", "pytest", "-q", "-rs", "--noconftest", "-p", "no:cacheprovider",
                             str(Path(__file__))], cwd=REPO, env={**env, "HF_HUB_OFFLINE": "1"},
                            capture_output=True, text=True, timeout=900)
    lines = result.stdout.strip().splitlines()
    assert result.returncode == 0, f"the LeRobot round trip failed in .venv-lerobot:\n{result.stdout[-6000:]}"
    skips = [line for line in lines if line.startswith("SKIPPED")]
    assert all("lerobot is installed here" in line for line in skips), skips  # the round trip itself ran
    assert lines and " passed" in lines[-1], lines[-1:]


# ---------------------------------------------------------------- with lerobot (.venv-lerobot)


@pytest.fixture(scope="module")
def lerobot(tmp_path_factory):
    """``lerobot``, imported offline with its Hugging Face caches in a temp directory."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HF_HUB_OFFLINE", "1")
        mp.setenv("HF_HOME", str(tmp_path_factory.mktemp("hf_home")))
        yield pytest.importorskip("lerobot", reason="the round trip needs lerobot: make test-lerobot runs it")


@pytest.fixture(scope="module")
def exported(lerobot, tmp_path_factory):
    """A tiny catalog and its export through ``bcz export lerobot``: (catalog dir, out dir, stdout)."""
    root = tmp_path_factory.mktemp("lerobot")
    cat = tiny_catalog(root / "demos")
    out = root / "exported"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        rc = main(["export", "lerobot", "--catalog", str(cat), "--out", str(out), "--repo-id", "bcz/tiny"])
    assert rc == 0
    return cat, out, stdout.getvalue()


@pytest.mark.parametrize("backend", ["pyav", "torchcodec"])
def test_round_trip_through_lerobots_dataset_class(exported, backend):
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.import_utils import get_safe_default_video_backend

    if backend == "torchcodec" and get_safe_default_video_backend() != "torchcodec":
        pytest.skip("torchcodec cannot load FFmpeg's shared libraries here (make test-lerobot installs them)")
    cat_dir, out, stdout = exported
    assert "wrote 3 episodes (21 frames, 2 tasks, 10 fps)" in stdout and "ids [4]" in stdout
    ds = LeRobotDataset("bcz/tiny", root=out, video_backend=backend)
    assert ds.meta.info.codebase_version == CODEBASE_VERSION and ds.fps == 10
    assert ds.meta.features[lx.IMAGE_KEY]["dtype"] == "video" and ds.meta.video_keys == [lx.IMAGE_KEY]
    assert ds.num_episodes == 3 and ds.num_frames == len(ds) == 21
    assert sorted(ds.meta.tasks.index) == ["knock the eraser over", "pick up the ceramic cup"]
    sidecar = [json.loads(line) for line in (out / lx.SIDECAR).read_text().splitlines()]
    with Catalog(cat_dir, create=False) as cat:
        for index, row in enumerate(sidecar):
            assert row["episode_index"] == index
            episode = cat.load(row["id"])
            task, label = episode.metadata["task"], episode.metadata["success"]
            assert row["task"] == task == EPISODES[row["id"] - 1][0]
            assert bool(row["success"]) == label == RELABELLED.get(row["id"], EPISODES[row["id"] - 1][2])
            start = int(ds.meta.episodes["dataset_from_index"][index])
            assert int(ds.meta.episodes["length"][index]) == episode.length
            assert list(ds.meta.episodes["tasks"][index]) == [task]
            items = [ds[start + t] for t in range(episode.length)]
            errors = np.zeros((episode.length, episode.length))
            for t, item in enumerate(items):
                assert int(item["episode_index"]) == index and int(item["frame_index"]) == t
                assert item["task"] == task
                np.testing.assert_allclose(item["action"].numpy(), episode.actions[t], rtol=0, atol=1e-7)
                np.testing.assert_allclose(item[lx.STATE_KEY].numpy(), lx.episode_state(episode)[t], rtol=0, atol=1e-7)
                assert bool(item["intervention"]) == episode.interventions[t]
                last = t == episode.length - 1
                assert bool(item["next.done"]) == last and bool(item["next.success"]) == (label and last)
                image = item[lx.IMAGE_KEY].permute(1, 2, 0).numpy() * 255.0  # C, H, W floats in [0, 1]
                errors[t] = [np.abs(image - episode.images[s].astype(np.float32)).mean() for s in range(episode.length)]
            others = errors + 1e9 * np.eye(len(items))
            print(f"episode {index}: mean absolute error {errors.diagonal().mean():.2f} of 255 (at most "
                  f"{errors.diagonal().max():.2f}), against the nearest other frame {others.min():.2f}")
            assert errors.diagonal().max() < 6.0, errors.diagonal()  # AV1 is lossy: a few levels of 255
            assert (errors.argmin(axis=1) == np.arange(episode.length)).all()  # each frame is its own step's


def test_corrupt_episode_fails_and_leaves_out_as_it_was(lerobot, tmp_path, capsys):
    cat = tiny_catalog(tmp_path / "demos")
    bad = cat / "episodes" / "000002.npz"
    bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 2])
    rc = main(["export", "lerobot", "--catalog", str(cat), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "episode 3" in err and "000002.npz" in err and "bcz db check" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos"]  # no out, no partial export left


def test_force_replaces_only_an_earlier_export(exported, tmp_path, capsys):
    cat_dir, out, _ = exported
    rc = main(["export", "lerobot", "--catalog", str(cat_dir), "--out", str(out), "--repo-id", "bcz/tiny"])
    assert rc == 2 and "--force" in capsys.readouterr().err
    before = (out / lx.SIDECAR).read_text()
    rc = main(["export", "lerobot", "--catalog", str(cat_dir), "--out", str(out), "--repo-id", "bcz/tiny", "--force"])
    assert rc == 0 and (out / lx.SIDECAR).read_text() == before
    assert sorted(p.name for p in out.parent.iterdir() if p.name.startswith(".")) == []  # no old or partial copy
