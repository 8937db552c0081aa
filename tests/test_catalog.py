"""Tests of the SQLite episode catalog and `bcz db` (chapter 2; paper App. G)."""

from __future__ import annotations

import json
import sqlite3

import pytest

from bcz_lib.catalog import Catalog, HeldoutSplitError, NotACatalogError, ReadOnlyQueryError
from bcz_lib.commands import main
from bcz_lib.episodes import CorruptEpisodeError, write_episode
from bcz_lib.tasks import heldout_tasks

from test_episodes import make_episode

HELDOUT = heldout_tasks()[0].sentence


@pytest.fixture()
def cat(tmp_path):
    c = Catalog(tmp_path / "catalog.sqlite")
    for i, (task, success) in enumerate([("pick up the ceramic cup", True), ("pick up the ceramic cup", False),
                                         ("knock the eraser over", True)]):
        write_episode(tmp_path / "episodes" / f"{i:06d}.npz", make_episode(t=4 + i, task=task, success=success, seed=i))
        c.add(tmp_path / "episodes" / f"{i:06d}.npz", split="train")
    yield c
    c.close()


def test_add_and_query(cat, tmp_path):
    assert len(cat) == 3
    rows = cat.query("SELECT task, COUNT(*) AS n, AVG(success) AS rate FROM episodes GROUP BY task ORDER BY task")
    assert rows.columns == ["task", "n", "rate"]
    assert rows.dicts() == [{"task": "knock the eraser over", "n": 1, "rate": 1.0},
                            {"task": "pick up the ceramic cup", "n": 2, "rate": 0.5}]
    row = cat.get(2)
    assert row["path"] == "episodes/000001.npz" and row["length"] == 5 and row["family"] == "21-task"
    assert row["kind"] == "expert" and row["operator"] == "ada" and row["robot"] == 3 and row["split"] == "train"
    assert "task" in str(rows) and "(2 rows)" in str(rows)
    assert cat.query("SELECT id FROM episodes WHERE success = ? ORDER BY id", (1,)) == [(1,), (3,)]
    idx = {r[0] for r in cat.query("SELECT name FROM sqlite_master WHERE type = 'index'")}
    assert {"episodes_task", "episodes_kind", "episodes_success", "episodes_split"} <= idx
    with pytest.raises(sqlite3.IntegrityError):  # a path is catalogued once
        cat.add(tmp_path / "episodes" / "000000.npz")
    assert cat.load(3).length == 6


def test_query_is_read_only(cat):
    with pytest.raises(ReadOnlyQueryError, match="relabel"):
        cat.query("UPDATE episodes SET success = 1")
    with pytest.raises(ReadOnlyQueryError):
        cat.query("DELETE FROM episodes")
    with pytest.raises(ReadOnlyQueryError):
        cat.query("SELECT 1; DELETE FROM episodes")
    assert len(cat) == 3 and cat.query("SELECT SUM(success) FROM episodes") == [(2,)]


def test_heldout_never_train(cat, tmp_path):
    path = write_episode(tmp_path / "episodes" / "h.npz", make_episode(task=HELDOUT))
    with pytest.raises(HeldoutSplitError, match="held-out"):
        cat.add(path, split="train")
    assert len(cat) == 3
    i = cat.add(path, split="heldout-eval")
    with pytest.raises(HeldoutSplitError):
        cat.edit(i, "split", "train")
    with pytest.raises(sqlite3.IntegrityError):  # the table's CHECK constraint, even for raw SQL
        cat._db.execute("UPDATE episodes SET split = 'train' WHERE id = ?", (i,))


def test_add_refuses_corrupt_or_outside(cat, tmp_path):
    bad = tmp_path / "episodes" / "bad.npz"
    bad.write_bytes(b"half an episode")
    with pytest.raises(CorruptEpisodeError):
        cat.add(bad)
    outside = write_episode(tmp_path.parent / f"{tmp_path.name}-outside.npz", make_episode())
    with pytest.raises(ValueError, match="outside"):
        cat.add(outside)
    assert len(cat) == 3


def test_relabel_and_undo(cat):
    e1 = cat.relabel(2, True)
    e2 = cat.edit(3, "notes", "arm occludes the eraser")
    assert cat.get(2)["success"] == 1 and cat.get(3)["notes"] == "arm occludes the eraser"
    log = cat.query("SELECT edit_id, episode_id, field, old_value, new_value, undone FROM edits ORDER BY edit_id")
    assert log == [(e1, 2, "success", 0, 1, 0), (e2, 3, "notes", "", "arm occludes the eraser", 0)]
    assert cat.undo_last_edit()["edit_id"] == e2 and cat.get(3)["notes"] == ""
    assert cat.undo_last_edit()["edit_id"] == e1 and cat.get(2)["success"] == 0
    assert cat.undo_last_edit() is None
    with pytest.raises(KeyError):
        cat.relabel(99, True)
    with pytest.raises(ValueError):
        cat.relabel(1, 2)
    with pytest.raises(ValueError):
        cat.edit(1, "task", "x")
    assert cat.load(2).success is False  # the catalog's label is the one that counts


def test_check_finds_every_problem(cat, tmp_path):
    assert cat.check().ok, str(cat.check())
    eps = tmp_path / "episodes"
    (eps / "000000.npz").unlink()  # missing
    (eps / "000001.npz").write_bytes((eps / "000002.npz").read_bytes()[:100])  # corrupt
    write_episode(eps / "stray.npz", make_episode())  # not catalogued
    (eps / ".x.npz.1234.tmp").write_bytes(b"partial")  # debris of a killed writer
    (eps / "junk.npz").write_bytes(b"junk")  # corrupt and not catalogued
    cat._db.execute("UPDATE episodes SET length = 99 WHERE id = 3")  # length mismatch
    report = cat.check()
    assert not report.ok
    assert report.missing == [(1, "episodes/000000.npz")]
    assert [(i, p) for i, p, _ in report.corrupt] == [(2, "episodes/000001.npz"), (None, "episodes/junk.npz")]
    assert report.uncatalogued == ["episodes/stray.npz"]
    assert report.length_mismatch == [(3, "episodes/000002.npz", 99, 6)]
    assert report.temp_files == ["episodes/.x.npz.1234.tmp"]
    assert len(report.problems) == 6 and "missing file" in str(report)


def test_cli(cat, tmp_path, capsys):
    c = str(tmp_path)
    assert main(["db", "--catalog", c, "query", "SELECT id, task, success FROM episodes ORDER BY id"]) == 0
    out = capsys.readouterr().out
    assert "knock the eraser over" in out and "(3 rows)" in out
    assert main(["db", "--catalog", c, "query", "UPDATE episodes SET success = 1"]) == 2
    assert "read-only" in capsys.readouterr().err
    assert main(["db", "--catalog", c, "query", "--json", "SELECT id FROM episodes WHERE success = 0"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == [{"id": 2}]
    assert main(["db", "--catalog", c, "relabel", "2", "--success", "1"]) == 0
    assert "0 -> 1" in capsys.readouterr().out and cat.get(2)["success"] == 1
    assert main(["db", "--catalog", c, "undo"]) == 0
    assert cat.get(2)["success"] == 0
    assert main(["db", "--catalog", c, "check"]) == 0
    assert "agree" in capsys.readouterr().out
    (tmp_path / "episodes" / "000000.npz").unlink()
    assert main(["db", "--catalog", c, "check"]) == 1
    assert "missing file: episode 1" in capsys.readouterr().out
    assert main(["db", "--catalog", str(tmp_path / "nowhere"), "check"]) == 2
    assert "no catalog" in capsys.readouterr().err


def test_a_file_that_is_not_sqlite_is_named_and_left_untouched(tmp_path, capsys):
    bogus = tmp_path / "catalog.sqlite"
    bogus.write_bytes(b"episode 7 notes, not a database\n" * 40)
    before = bogus.read_bytes()
    with pytest.raises(NotACatalogError, match="is not a catalog.*catalog.sqlite that `bcz collect`"):
        Catalog(bogus)
    assert main(["db", "--catalog", str(bogus), "check"]) == 2
    assert "is not a catalog" in capsys.readouterr().err
    assert bogus.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["catalog.sqlite"]


def test_another_programs_database_is_named_and_gets_no_tables(tmp_path):
    other = tmp_path / "notes.sqlite"
    with sqlite3.connect(other) as db:
        db.execute("CREATE TABLE x (y INTEGER)")
    db.close()
    before = other.read_bytes()
    with pytest.raises(NotACatalogError, match=r"is not a catalog.*without the catalog's tables \(it has \['x'\]\)"):
        Catalog(other)
    assert other.read_bytes() == before
    Catalog(tmp_path / "fresh.sqlite").close()  # an empty file or none: a new catalog, as before
    Catalog(tmp_path / "fresh.sqlite").close()  # and it opens again


def test_a_busy_catalog_is_not_called_not_a_catalog(tmp_path, monkeypatch):
    Catalog(tmp_path / "catalog.sqlite").close()
    connect = sqlite3.connect
    monkeypatch.setattr(sqlite3, "connect", lambda *a, **k: connect(*a, **{**k, "timeout": 0.05}))
    holder = connect(tmp_path / "catalog.sqlite", isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")  # another writer holds the lock
    try:
        with pytest.raises(sqlite3.OperationalError, match="locked"):
            Catalog(tmp_path / "catalog.sqlite")
    finally:
        holder.execute("ROLLBACK")
        holder.close()
