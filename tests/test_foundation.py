"""The book's foundation: layout, modes, artifacts, CLI, grading (chapter 0)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from bcz_lib import artifacts, commands, exercises, modes, stats
from bcz_lib.exercises import ch0, ch7

ROOT = Path(__file__).resolve().parent.parent


def test_layout_has_the_designed_parts():
    for part in ("book", "bcz_lib", "data", "tests", "environment.md", "pyproject.toml", "README.md", "Makefile", ".ci/run"):
        assert (ROOT / part).exists(), part


def test_no_notebook_is_committed():
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    offenders = [p for p in tracked if p.endswith(".ipynb")]
    assert not offenders, f"commit chapters as jupytext .py files, not notebooks: {offenders}"


def test_chapters_are_numbered_percent_scripts():
    chapters = sorted((ROOT / "book").glob("[0-9][0-9]_*.py"))
    assert chapters and chapters[0].name.startswith("00_")
    for chapter in chapters:
        text = chapter.read_text()
        assert "format_name: percent" in text and "# %%" in text, chapter.name


@pytest.mark.parametrize(
    "env, expected",
    [({}, "default"), ({"BCZ_QUICK": "1"}, "quick"), ({"BCZ_MODE": "full"}, "full"), ({"BCZ_QUICK": "0", "BCZ_MODE": "full"}, "full")],
)
def test_mode_resolution(monkeypatch, env, expected):
    monkeypatch.delenv("BCZ_QUICK", raising=False)
    monkeypatch.delenv("BCZ_MODE", raising=False)
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    assert modes.mode() == expected


def test_unknown_mode_names_the_choices(monkeypatch):
    monkeypatch.delenv("BCZ_QUICK", raising=False)
    monkeypatch.setenv("BCZ_MODE", "fast")
    with pytest.raises(ValueError, match="quick, default, full"):
        modes.mode()


def test_quick_sizes_are_smallest():
    quick, default, full = (modes.sizes(m) for m in modes.MODES)
    assert quick.train_steps < default.train_steps < full.train_steps
    assert quick.episodes_per_task <= default.episodes_per_task <= full.episodes_per_task


def test_missing_artifact_names_the_command(tmp_path, monkeypatch):
    monkeypatch.setenv("BCZ_DATA", str(tmp_path))
    with pytest.raises(artifacts.MissingArtifactError, match="bcz reproduce"):
        artifacts.data_path("results/table.json")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "table.json").write_text("{}")
    assert artifacts.data_path("results/table.json").read_text() == "{}"


def test_artifact_paths_stay_inside_data():
    with pytest.raises(ValueError):
        artifacts.data_path("../pyproject.toml")


def test_cli_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as exit_info:
        commands.main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for name, _, _ in commands.COMMANDS:
        assert name in out


def test_console_script_is_installed():
    script = Path(sys.executable).parent / "bcz"
    assert script.exists(), "run the README's set-up (make setup) so that `bcz` is on the venv's PATH"
    result = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "info" in result.stdout


def test_info_renders_offscreen(capsys):
    assert commands.main(["info"]) == 0
    assert "render_nonblank: True" in capsys.readouterr().out


def test_success_rate_matches_the_papers_convention():
    mean, std = stats.success_rate([True] * 25 + [False] * 5)
    assert stats.format_rate(mean, std) == "83% (6.9)" or stats.format_rate(mean, std) == "83% (6.8)"
    assert stats.success_rate([False] * 4) == (0.0, 0.0)
    assert stats.format_rate(0.5, None) == "50%"  # a paper cell without a std
    with pytest.raises(ValueError, match="at least one"):
        stats.success_rate([])
    assert stats.episodes_behind(0.5, 0.158) == 10


def test_exercise_grading_reference_passes_and_stub_fails():
    def stub(*_):
        raise NotImplementedError

    assert ch0.check_success_rate(stats.success_rate).passed
    assert ch0.check_episodes_behind(stats.episodes_behind).passed
    for check in (ch0.check_success_rate, ch0.check_episodes_behind):
        grade = check(stub)
        assert not grade.passed and "NotImplementedError" in grade.message


def test_wrong_answer_gets_a_useful_message():
    def population_std(outcomes):
        import numpy as np

        values = np.asarray(outcomes, float)
        return values.mean(), values.std()

    grade = ch0.check_success_rate(population_std)
    assert not grade.passed and "expected" in grade.message and "sqrt" in grade.message
    crashing = exercises.grade("x", lambda v: 1 / 0, lambda v: v, [(1,)])
    assert not crashing.passed and "ZeroDivisionError" in crashing.message


def test_two_proportion_test_matches_known_values():
    from bcz_lib import stats

    # 21/210 vs 8/210: z = 2.50, p = 0.012 (textbook pooled z-test)
    assert abs(stats.two_proportion_p_value(21, 210, 8, 210) - 0.01243) < 1e-4
    assert stats.two_proportion_p_value(3, 10, 3, 10) == 1.0 and stats.two_proportion_p_value(0, 5, 0, 9) == 1.0
    assert stats.policies_differ(9, 10, 3, 10) and not stats.policies_differ(30, 100, 26, 100)
    assert abs(stats.two_proportion_p_value(10, 20, 4, 20) - stats.two_proportion_p_value(4, 20, 10, 20)) < 1e-12
    with pytest.raises(ValueError, match="0 <= k <= n"):
        stats.two_proportion_p_value(11, 10, 0, 10)
    assert ch7.check_policies_differ(stats.policies_differ).passed
    assert not ch7.check_policies_differ(lambda k1, n1, k2, n2: k1 / n1 > k2 / n2).passed
