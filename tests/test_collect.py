"""Tests of `bcz collect`: schedule, splits, bad input, and kill -9 + resume (chapter 2; paper §4, App. B).

Every collection here uses ``--expert stand-in`` (bcz_lib.collect.StandInExpert) so
that the tests do not depend on the scripted experts' quality.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bcz_lib.catalog import Catalog  # noqa: E402
from bcz_lib.collect import CollectArgumentsError, collect, schedule  # noqa: E402
from bcz_lib.commands import main  # noqa: E402
from bcz_lib.episodes import read_episode  # noqa: E402
from bcz_lib.tasks import UnknownTaskError, heldout_tasks  # noqa: E402

T1, T2 = "pick up the ceramic cup", "knock the eraser over"
FAST = dict(expert="stand-in", max_steps=4, image_size=32, progress=False)
REPO = Path(__file__).resolve().parents[1]


def test_schedule_is_seeded_uniform_and_random():
    a = schedule([T1, T2, "pick up the ceramic bowl"], 6, seed=3)
    assert a == schedule([T1, T2, "pick up the ceramic bowl"], 6, seed=3)
    assert a != schedule([T1, T2, "pick up the ceramic bowl"], 6, seed=4)
    assert Counter(s.task for s in a) == {T1: 6, T2: 6, "pick up the ceramic bowl": 6}
    assert [s.index for s in a] == list(range(18))
    tasks = [s.task for s in a]
    assert tasks != sorted(tasks) and tasks[:6] != [tasks[0]] * 6  # not grouped by task
    assert all(0 <= s.robot < 12 for s in a) and len({s.operator for s in a}) > 2 and len({s.robot for s in a}) > 3
    assert {s.split for s in a} == {"train"} and not any(s.mislabel for s in a)
    assert 0 < sum(s.mislabel for s in schedule([T1], 50, seed=0, mislabel_rate=0.2)) < 25


def test_a_fixed_scene_fixes_the_layout_seed_only(tmp_path):
    a = schedule([T1, T2], 5, seed=3)
    fixed = schedule([T1, T2], 5, seed=3, scene_seed=9)
    assert {s.world_seed for s in fixed} == {9} and len({s.world_seed for s in a}) == 10
    # operators, robots and the operators' own seeds are those of the randomised schedule
    assert [(s.task, s.operator, s.robot, s.seed) for s in fixed] == [(s.task, s.operator, s.robot, s.seed) for s in a]
    with pytest.raises(CollectArgumentsError, match="fixed number of distractors"):
        collect([T1], 1, tmp_path / "f", distractors="4-5", scene_seed=9, **FAST)
    assert not (tmp_path / "f").exists()


def test_bad_input_fails_before_any_work(tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["collect", "--tasks", T1, "pick up the ceramc cup", "--out", str(out), "--expert", "stand-in"]) == 2
    err = capsys.readouterr().err
    assert "pick up the ceramc cup" in err and "pick up the ceramic cup" in err  # names the closest task
    assert not out.exists()
    with pytest.raises(UnknownTaskError):
        collect(["no such task"], 1, out, **FAST)
    with pytest.raises(CollectArgumentsError):
        collect([T1], 1, out, split="heldout-eval", **FAST)
    assert not out.exists()


def test_heldout_only_for_evaluation_and_manifest(tmp_path):
    task = heldout_tasks()[0].sentence
    res = collect([task, T1], 1, tmp_path, split="val", **FAST)
    assert res.collected == 2
    with Catalog(tmp_path) as cat:
        assert sorted(cat.query("SELECT task, split FROM episodes")) == sorted([(task, "heldout-eval"), (T1, "val")])
    with pytest.raises(CollectArgumentsError, match="other arguments"):
        collect([task, T1], 1, tmp_path, split="val", seed=1, **FAST)
    again = collect([task, T1], 1, tmp_path, split="val", **FAST)  # same arguments: nothing to do
    assert again.already == 2 and again.collected == 0


def test_resume_recovers_every_crash_state(tmp_path):
    """The states a kill can leave (a temp file, a complete file not catalogued), plus damaged and deleted files."""
    first = collect([T1, T2], 2, tmp_path, **FAST)
    assert first.collected == 4
    eps = tmp_path / "episodes"
    ref = {p.name: read_episode(p).actions for p in eps.glob("*.npz")}
    with Catalog(tmp_path) as cat:
        cat._db.execute("DELETE FROM episodes WHERE path IN ('episodes/000001.npz', 'episodes/000002.npz')")
    (eps / ".000003.npz.deadbeef.tmp").write_bytes(b"partial")  # a writer killed mid-write
    (eps / "000002.npz").write_bytes((eps / "000002.npz").read_bytes()[:200])  # damaged
    (eps / "000003.npz").unlink()
    res = collect([T1, T2], 2, tmp_path, **FAST)
    # 0 intact; 1 complete but uncatalogued; 2 damaged; 3 catalogued, file gone (a temp file beside it)
    assert (res.already, res.recovered, res.repaired, res.collected) == (1, 1, 1, 2)
    with Catalog(tmp_path) as cat:
        assert cat.check().ok, str(cat.check())
        paths = sorted(r[0] for r in cat.query("SELECT path FROM episodes"))
        assert paths == [f"episodes/{i:06d}.npz" for i in range(4)]
    for name, actions in ref.items():  # redone episodes are the same episodes (seeded)
        np.testing.assert_array_equal(read_episode(eps / name).actions, actions)


def _count(catalog: Path) -> int:
    try:
        db = sqlite3.connect(catalog.as_uri() + "?mode=ro", uri=True, timeout=0.1)
        try:
            return int(db.execute("SELECT COUNT(*) FROM episodes").fetchone()[0])
        finally:
            db.close()
    except sqlite3.Error:
        return 0


def test_kill_9_and_resume(tmp_path, capsys):
    out = tmp_path / "demos"
    cmd = [sys.executable, "-m", "bcz_lib.commands", "collect", "--tasks", T1, T2, "--episodes-per-task", "7",
           "--workers", "2", "--out", str(out), "--expert", "stand-in", "--max-steps", "6", "--image-size", "32",
           "--seed", "7", "--no-progress"]
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    catalog = out / "catalog.sqlite"
    deadline = time.monotonic() + 90
    while _count(catalog) < 3 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    killed_at = _count(catalog)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, proc.stdout.read().decode()
    assert 3 <= killed_at < 14, f"killed after {killed_at} episodes: the run was not interrupted mid-way"

    rerun = subprocess.run(cmd + ["--json"], cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr
    summary = json.loads(rerun.stdout.strip().splitlines()[-1])
    assert summary["total"] == 14 and summary["already"] >= killed_at
    assert summary["already"] + summary["recovered"] + summary["collected"] == 14

    with Catalog(out) as cat:
        rows = cat.query("SELECT path, task FROM episodes")
        assert len(rows) == 14 and len({p for p, _ in rows}) == 14  # complete, no duplicates
        assert Counter(t for _, t in rows) == {T1: 7, T2: 7}
    assert main(["db", "--catalog", str(out), "check"]) == 0, capsys.readouterr().out
    # the resumed dataset is the one an uninterrupted run makes
    clean = tmp_path / "clean"
    collect([T1, T2], 7, clean, seed=7, expert="stand-in", max_steps=6, image_size=32, progress=False)
    for p in sorted((clean / "episodes").glob("*.npz")):
        np.testing.assert_array_equal(read_episode(p).actions, read_episode(out / "episodes" / p.name).actions)


def test_bench_collect_json(capsys):
    assert main(["bench", "collect", "--json", "--episodes", "4", "--expert", "stand-in", "--max-steps", "3",
                 "--image-size", "32"]) == 0
    out = capsys.readouterr().out
    res = json.loads(out.strip().splitlines()[-1])
    assert set(res["episodes_per_s"]) == {"1", "2"} and res["ratio"] > 0 and res["expert"] == "stand-in"
    assert res["steps"] == {"1": 12, "2": 12} and "speed-up" in out


def test_relative_out_directory(tmp_path, monkeypatch):
    """A relative --out (the usual CLI case) is resolved against the working directory once."""
    monkeypatch.chdir(tmp_path)
    collect(["knock the bottle over"], 2, "rel/demos", expert="stand-in", image_size=32, max_steps=4, progress=False)
    from bcz_lib.catalog import Catalog

    cat = Catalog(tmp_path / "rel" / "demos" / "catalog.sqlite")
    assert len(cat.query("SELECT id FROM episodes")) == 2 and cat.check().ok


def test_dart_demonstrations_keep_the_oracles_labels_and_train_on_them(tmp_path):
    """--expert oracle: the executed path is noisy, every state is labelled by the oracle, the dataset uses them."""
    from bcz_lib.dataset import TrainingSet

    task = "place the bottle in the ceramic bowl"
    res = collect([task], 2, tmp_path / "dart", expert="oracle", dart_noise=0.02, max_steps=12, image_size=32,
                  distractors=1, progress=False)
    assert res.collected == 2
    cat = Catalog(tmp_path / "dart")
    rows = cat.query("SELECT operator, path FROM episodes ORDER BY id")
    assert [r[0] for r in rows] == ["oracle", "oracle"]
    eps = [read_episode(tmp_path / "dart" / r[1]) for r in rows]
    for e in eps:
        assert e.oracle_trajectory.shape == (12, 10, 7) and e.oracle_mask.shape == (12, 10)
        assert e.metadata["labels"] == "oracle" and 0.0 <= e.metadata["dart_noise"] <= 0.02
        assert e.oracle_mask[:, 0].all()  # the approach: the oracle always has something to do
    noisy = max(eps, key=lambda e: e.metadata["dart_noise"])
    executed, clean = noisy.actions[:, :3], noisy.oracle_trajectory[:, 0, :3]
    assert np.abs(executed - clean).max() > 1e-3  # the noise was executed ...
    np.testing.assert_allclose(noisy.actions[:, 3:], noisy.oracle_trajectory[:, 0, 3:], atol=1e-6)  # ... on xyz only
    data = TrainingSet.from_catalog(tmp_path / "dart" / "catalog.sqlite", success=None)
    assert len(data) == 24  # every state, the final one has no future
    first = data.step == 0
    np.testing.assert_allclose(data.trajectory[first], np.stack([e.oracle_trajectory[0] for e in eps]), atol=1e-6)
    with pytest.raises(CollectArgumentsError, match="--dart-noise .* goes with --expert oracle only"):
        collect([task], 1, tmp_path / "bad", expert="scripted", dart_noise=0.01, progress=False)


def test_oracle_labels_refuse_a_fixed_n_ablation(tmp_path):
    from bcz_lib.dataset import DatasetError, TrainingSet

    collect(["pick up the ceramic cup"], 1, tmp_path / "d", expert="oracle", max_steps=3, image_size=32,
            distractors=1, progress=False)
    with pytest.raises(DatasetError, match="labelled by the oracle .* labels='fixed' cannot apply"):
        TrainingSet.from_catalog(tmp_path / "d" / "catalog.sqlite", success=None, labels="fixed", n=3)
