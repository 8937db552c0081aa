"""Tests of the episode file format (chapter 2; paper §4, App. B): round trip, atomic writes, corrupt files."""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np
import pytest

from bcz_lib import episodes as ep
from bcz_lib.episodes import (CorruptEpisodeError, Episode, count_interventions, read_episode, read_metadata,
                              write_episode)


def make_episode(t: int = 6, task: str = "pick up the ceramic cup", kind: str = "expert", success: bool = True,
                 size: int = 16, seed: int = 0) -> Episode:
    rng = np.random.default_rng(seed)
    inter = np.zeros(t, bool)
    eng = np.zeros(t, bool)
    return Episode(
        images=rng.integers(0, 255, (t + 1, size, size, 3), dtype=np.uint8),
        ee_pos=rng.normal(size=(t + 1, 3)).astype(np.float32), ee_quat=rng.normal(size=(t + 1, 4)).astype(np.float32),
        gripper=rng.random((t + 1, 1)).astype(np.float32), joints=rng.normal(size=(t + 1, 7)).astype(np.float32),
        actions=rng.normal(size=(t, 7)).astype(np.float32), interventions=inter, engaged=eng,
        timestamps=np.arange(t + 1) * 0.1,
        metadata={"task": task, "family": "21-task", "kind": kind, "operator": "ada", "robot": 3, "seed": seed,
                  "success": success})


def test_round_trip(tmp_path):
    e = make_episode(t=7)
    path = write_episode(tmp_path / "a" / "e.npz", e)
    back = read_episode(path)
    for name in ep.MEMBERS[:-1]:
        np.testing.assert_array_equal(getattr(back, name), getattr(e, name))
    assert back.length == 7 and back.success
    meta = read_metadata(path)
    assert meta["format_version"] == ep.FORMAT_VERSION and meta["length"] == 7 and meta["image_size"] == 16
    assert meta["task"] == "pick up the ceramic cup" and meta["interventions"] == 0
    # no pickles: the archive opens with allow_pickle=False, metadata is a JSON string
    with np.load(path, allow_pickle=False) as z:
        assert json.loads(str(z["metadata"]))["kind"] == "expert"
    assert [p.name for p in path.parent.iterdir()] == ["e.npz"]  # no temp file left


def test_count_interventions():
    f = np.array([0, 1, 1, 0, 1, 0, 1, 1], bool)
    assert count_interventions(f, np.ones(8, bool)) == 3
    assert count_interventions(f, np.zeros(8, bool)) == 0  # the person drove a manual demo: no take-over
    assert count_interventions(np.zeros(0, bool), np.zeros(0, bool)) == 0


def test_write_is_atomic(tmp_path, monkeypatch):
    target = tmp_path / "e.npz"

    def boom(src, dst):
        raise OSError("simulated crash before rename")

    monkeypatch.setattr(ep.os, "replace", boom)
    with pytest.raises(OSError):
        write_episode(target, make_episode())
    assert not target.exists() and list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    # an existing file is replaced whole, never partially overwritten
    write_episode(target, make_episode(t=3))
    write_episode(target, make_episode(t=5))
    assert read_episode(target).length == 5


def test_bad_episodes_rejected_on_write(tmp_path):
    e = make_episode()
    e.actions = e.actions[:-1]
    with pytest.raises(ValueError, match="inconsistent episode: images"):
        write_episode(tmp_path / "e.npz", e)
    with pytest.raises(ValueError, match="kind"):
        write_episode(tmp_path / "e.npz", make_episode(kind="robot"))
    assert not (tmp_path / "e.npz").exists()


@pytest.mark.parametrize("damage", ["truncate", "garbage", "flip", "empty"])
def test_corrupt_file_names_the_file(tmp_path, damage):
    path = write_episode(tmp_path / "bad.npz", make_episode(t=20, size=32))
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(b"not a zip at all" * 10)
    elif damage == "empty":
        path.write_bytes(b"")
    else:  # flip bytes inside the compressed images: the CRC check must catch it
        with zipfile.ZipFile(path) as z:
            info = z.getinfo("images.npy")
        off = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size // 2
        b = bytearray(data)
        for i in range(off, off + 16):
            b[i] ^= 0xFF
        path.write_bytes(bytes(b))
    with pytest.raises(CorruptEpisodeError) as exc:
        read_episode(path)
    assert str(path) in str(exc.value) and "bcz db check" in str(exc.value)
    assert exc.value.path == path


def test_missing_member_and_version(tmp_path):
    path = tmp_path / "e.npz"
    e = make_episode()
    arrays = {n: getattr(e, n) for n in ep.MEMBERS[:-1] if n != "joints"}
    meta = {**e.metadata, "format_version": ep.FORMAT_VERSION, "length": e.length}
    np.savez_compressed(path, metadata=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(CorruptEpisodeError, match="joints"):
        read_episode(path)
    np.savez_compressed(path, metadata=np.array(json.dumps({**meta, "format_version": 99})),
                        **{n: getattr(e, n) for n in ep.MEMBERS[:-1]})
    with pytest.raises(CorruptEpisodeError, match="format version"):
        read_episode(path)
    with pytest.raises(FileNotFoundError):
        read_episode(tmp_path / "nope.npz")


def test_temp_file_names():
    assert ep.is_temp_file(".000001.npz.ab12cd34.tmp") and not ep.is_temp_file("000001.npz")
    assert not ep.is_temp_file(os.path.join(".hidden", "x.npz"))


def test_oracle_labels_round_trip_and_come_in_pairs(tmp_path):
    e = make_episode(t=5)
    assert read_episode(write_episode(tmp_path / "plain.npz", e)).oracle_trajectory is None  # optional
    rng = np.random.default_rng(1)
    e.oracle_trajectory = rng.normal(size=(5, 10, 7)).astype(np.float32)
    e.oracle_mask = np.arange(10)[None, :] < np.array([10, 10, 3, 0, 10])[:, None]
    back = read_episode(write_episode(tmp_path / "dart.npz", e))
    np.testing.assert_array_equal(back.oracle_trajectory, e.oracle_trajectory)
    np.testing.assert_array_equal(back.oracle_mask, e.oracle_mask)
    e.oracle_mask = None
    with pytest.raises(ValueError, match="oracle_trajectory and oracle_mask come together"):
        write_episode(tmp_path / "half.npz", e)
    e.oracle_mask = np.ones((4, 10), bool)
    with pytest.raises(ValueError, match=r"oracle_mask has shape \(4, 10\) bool, expected \(5, 10\) bool"):
        write_episode(tmp_path / "short.npz", e)
