"""bcz_lib.runs: the checkout, the commit, the command, atomic JSON writes and the provenance stamp."""

from __future__ import annotations

import json
import os
import re

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from bcz_lib import runs  # noqa: E402
from bcz_lib.commands import main  # noqa: E402


def test_repo_paths():
    root = runs.repo_root()
    assert (root / "bcz_lib" / "runs.py").is_file() and (root / "data").is_dir()
    doc = {"policy": "/home/x/bcz/runs/ch5/policy.safetensors", "files": ["/tmp/data/results/a.json", "/usr/bin"],
           "n": 3}
    assert runs.repo_relative(doc) == {"policy": "runs/ch5/policy.safetensors",
                                       "files": ["data/results/a.json", "/usr/bin"], "n": 3}


def test_git_commit_and_now():
    commit, dirty = runs.git_commit()
    assert (commit == "unknown" or re.fullmatch(r"[0-9a-f]{40}", commit)) and isinstance(dirty, bool)
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", runs.now())


def test_write_json_is_atomic(tmp_path):
    path = runs.write_json(tmp_path / "deep" / "result.json", {"b": 1, "a": [1, 2]})
    assert json.loads(path.read_text()) == {"b": 1, "a": [1, 2]} and path.read_text().endswith("\n")
    assert runs.write_json(path, {"b": 2, "a": 0}, indent=2, sort_keys=True).read_text().startswith('{\n  "a"')
    with pytest.raises(TypeError):
        runs.write_json(path, {"bad": object()})  # a failed write leaves the previous file whole
    assert json.loads(path.read_text()) == {"b": 2, "a": 0}
    assert sorted(p.name for p in path.parent.iterdir()) == ["result.json"]  # no temp file left behind


def test_stamp_adds_the_provenance_fields():
    result = {"success": 0.5}
    stamped = runs.stamp(result)
    assert result == {"success": 0.5}  # not changed in place
    assert set(stamped) == {"success", *runs.PROVENANCE} == {"success", "commit", "dirty", "command", "written_at"}
    assert (stamped["commit"], stamped["dirty"]) == runs.git_commit() and stamped["command"] is None
    kept = runs.stamp({"commit": "abc", "dirty": False, "command": "bcz x", "written_at": "then"})
    assert (kept["commit"], kept["dirty"], kept["command"]) == ("abc", False, "bcz x") and kept["written_at"] != "then"


def test_the_running_command_is_recorded():
    assert runs.command_line() is None
    with runs.invocation(["reproduce", "--stage", "x y"]):
        assert runs.command_line() == "bcz reproduce --stage 'x y'"
        with runs.invocation(["eval", "--out", "a.json"]):  # `bcz reproduce` runs its stages in-process
            assert runs.stamp({})["command"] == "bcz eval --out a.json"
        assert runs.command_line() == "bcz reproduce --stage 'x y'"
    assert runs.command_line() is None


def test_a_command_stamps_the_commit_it_started_at(monkeypatch):
    heads = iter([("started", False), ("committed-meanwhile", True)])
    monkeypatch.setattr(runs, "git_commit", lambda: next(heads))
    with runs.invocation(["bench", "learn"]):  # git_commit() once, now: "started"
        stamped = runs.stamp({})  # an hour later the checkout is at another commit; the stamp keeps the first
        assert runs.run_commit() == ("started", False)  # what an HG-DAgger iteration's row records at its end
    assert (stamped["commit"], stamped["dirty"]) == ("started", False)
    assert runs.stamp({})["commit"] == "committed-meanwhile"  # outside a command: the commit now


def test_bench_labels_stamps_its_result(tmp_path, capsys):
    from bcz_lib.collect import collect

    collect(["knock the bottle over"], 2, tmp_path / "demos", seed=0, expert="scripted", image_size=32,
            distractors=1, progress=False)
    out = tmp_path / "retrace.json"
    assert main(["bench", "labels", "--catalog", str(tmp_path / "demos" / "catalog.sqlite"), "--episodes", "1",
                 "--out", str(out)]) == 0, capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert set(runs.PROVENANCE) <= set(doc) and doc["command"].startswith("bcz bench labels --catalog ")
