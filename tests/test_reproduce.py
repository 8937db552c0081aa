"""``bcz reproduce`` lists its stages; every shipped file names the stage that writes it (chapters 4, 7)."""

from __future__ import annotations

from bcz_lib import artifacts, cli, reproduce


def test_list_names_every_stage_and_output(capsys):
    assert cli.main(["reproduce", "--list"]) == 0
    out = capsys.readouterr().out
    for stage in reproduce.STAGES:
        assert stage.name in out
        for path in stage.outputs:
            assert path in out


def test_missing_artifact_names_its_stage(tmp_path, monkeypatch):
    monkeypatch.setenv("BCZ_DATA", str(tmp_path))
    try:
        artifacts.data_path("checkpoints/policy_onehot.safetensors")
    except artifacts.MissingArtifactError as error:
        assert "bcz reproduce --stage train-21-onehot" in str(error)
    else:
        raise AssertionError("expected MissingArtifactError")


def test_stage_commands_parse():
    parser_commands = {name for name, _, _ in cli.COMMANDS}
    for stage in reproduce.STAGES:
        for argv in stage.commands():
            assert argv[0] in parser_commands
            cli.build_parser(argv[0]).parse_args(list(argv))  # every flag exists


def test_shipped_files_name_no_machine_paths():
    doc = {"policy": "/home/x/book/runs/ch5/iter_01/policy.safetensors", "deployed": "/tmp/wt/data/checkpoints/p.st",
           "rows": [{"train_run": "/a/runs/r/data/x"}], "kept": "runs/already/relative", "n": 3}
    assert artifacts.repo_relative(doc) == {"policy": "runs/ch5/iter_01/policy.safetensors",
                                             "deployed": "data/checkpoints/p.st", "rows": [{"train_run": "runs/r/data/x"}],
                                             "kept": "runs/already/relative", "n": 3}
