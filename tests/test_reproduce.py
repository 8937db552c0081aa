"""``bcz reproduce`` lists its stages; every shipped file names the stage that writes it (chapters 4, 7)."""

from __future__ import annotations

import argparse
import json
import subprocess

from pathlib import Path

import pytest
import torch

from bcz_lib import artifacts, commands, pipeline, recipes, reproduce, reproduce_video


def test_list_names_every_stage_and_output(capsys):
    assert commands.main(["reproduce", "--list"]) == 0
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
    parser_commands = {name for name, _, _ in commands.COMMANDS}
    for stage in reproduce.STAGES:
        for argv in stage.commands():
            assert argv[0] in parser_commands
            commands.build_parser(argv[0]).parse_args(list(argv))  # every flag exists


def test_shipped_files_name_no_machine_paths():
    doc = {"policy": "/home/x/book/runs/ch5/iter_01/policy.safetensors", "deployed": "/tmp/wt/data/checkpoints/p.st",
           "rows": [{"train_run": "/a/runs/r/data/x"}], "kept": "runs/already/relative", "n": 3}
    assert artifacts.repo_relative(doc) == {"policy": "runs/ch5/iter_01/policy.safetensors",
                                             "deployed": "data/checkpoints/p.st", "rows": [{"train_run": "runs/r/data/x"}],
                                             "kept": "runs/already/relative", "n": 3}


def _flags(argv):
    """``--flag value`` pairs of a command line; a switch (a flag without a value) maps to ``True``."""
    return {a: (True if i + 1 == len(argv) or argv[i + 1].startswith("--") else argv[i + 1])
            for i, a in enumerate(argv) if a.startswith("--")}


def test_video_encoder_arms_differ_only_in_loss_and_batch_mode():
    """Chapter 6's table:video-batch is controlled: same data, steps, lr, batch size and seed in every arm."""
    base = _flags(reproduce_video._encoder_argv("bcz", "task"))
    for loss, mode in reproduce_video.VIDEO_ARMS:
        arm = _flags(reproduce_video._encoder_argv(loss, mode))
        assert {k for k in base if base[k] != arm[k]} <= {"--loss", "--batch-mode", "--out"}
        assert arm["--loss"] == loss and arm["--batch-mode"] == mode


def test_video_policy_is_chapter_4s_recipe_on_video_vectors():
    video, onehot = _flags(reproduce_video._video_policy_argv()), _flags(recipes.train_argv("onehot"))
    assert {k for k in onehot if onehot[k] != video.get(k)} == {"--conditioning", "--out"}
    assert video["--task-vectors"] == reproduce_video._vectors("train")
    held = _flags(reproduce_video._video_eval_argv("heldout"))
    assert held["--task-vectors"] == reproduce_video._vectors("heldout") and held["--distractors"] == "4-5"


def test_load_result_reads_a_shipped_table_and_names_the_stage_of_a_missing_one(tmp_path, monkeypatch):
    doc = artifacts.load_result("ch6_21task_video")
    assert doc["command"].startswith("bcz eval ") and len(doc["tasks"]) == 21
    monkeypatch.setenv("BCZ_DATA", str(tmp_path))
    try:
        artifacts.load_result("ch6_21task_video")
    except artifacts.MissingArtifactError as error:
        assert "bcz reproduce --stage eval-21-video" in str(error)
    else:
        raise AssertionError("expected MissingArtifactError")


def test_attempt_7_is_the_shipped_recipe_on_more_demos_for_longer():
    """Chapter 4's attempt 7 varies the data and the steps alone (its comparator: attempt 5 / chapter 3's arm)."""
    for conditioning in ("language", "onehot"):
        more, base = _flags(reproduce._attempt7_argv(conditioning)), _flags(recipes.train_argv(conditioning))
        assert {k for k in base if base[k] != more[k]} == {"--catalog", "--steps", "--out"}
        assert more["--catalog"] == f"{reproduce.DEMOS_21_MORE}/catalog.sqlite"
        assert int(more["--steps"]) > int(base["--steps"])
    collect = _flags(reproduce._demos_argv(reproduce.DEMOS_PER_TASK_21_MORE, reproduce.DEMOS_21_MORE))
    assert {k for k, v in _flags(reproduce._demos_argv()).items() if collect[k] != v} == {"--episodes-per-task",
                                                                                         "--out"}


def test_attempt_8_continues_attempt_7_on_twice_its_demos():
    """Attempt 8 starts from attempt 7's policy and changes only the data, the steps and the rate."""
    for conditioning in ("language", "onehot"):
        warm, before = _flags(reproduce._attempt8_argv(conditioning)), _flags(reproduce._attempt7_argv(conditioning))
        assert {k for k in warm if before.get(k) != warm[k]} == {"--catalog", "--steps", "--out", "--init-from",
                                                                  "--lr"}
        assert warm["--init-from"] == f"{reproduce._attempt7_run(conditioning)}/policy.safetensors"
        assert warm["--catalog"] == f"{reproduce.DEMOS_21_MOST}/catalog.sqlite"
        assert float(warm["--lr"]) < 1e-3 and warm["--out"] != before["--out"]
    collect = _flags(reproduce._demos_argv(reproduce.DEMOS_PER_TASK_21_MOST, reproduce.DEMOS_21_MOST))
    assert collect["--episodes-per-task"] == "400" and collect["--seed"] == "0"


# --------------------------------------------------------------------------- the pipeline as data (issue 22, item 6)
READS = ("--catalog", "--checkpoint", "--policy", "--init-from", "--task-vectors", "--encoder", "--robot-catalog",
         "--robot-val-catalog", "--human-catalog", "--dagger-labels-like")  # the flags of `bcz` commands that name a file another stage makes


def _stage(name, inputs=(), outputs=(), leaves=()):
    return pipeline.Stage(name, name, tuple(outputs), lambda: [], inputs=tuple(inputs), leaves=tuple(leaves))


def test_the_order_puts_every_stage_after_the_stages_that_make_its_inputs():
    made = pipeline.producers(reproduce.STAGES)  # (raises if two stages make one file)
    for stages in (reproduce.STAGES, tuple(reversed(reproduce.STAGES))):  # whatever the declaration order
        ordered = pipeline.order(stages)
        assert sorted(s.name for s in ordered) == sorted(s.name for s in reproduce.STAGES)
        position = {s.name: i for i, s in enumerate(ordered)}
        for stage in ordered:
            for path in stage.inputs:
                assert path in made, f"{stage.name} reads {path}, which no stage makes"
                assert position[made[path].name] < position[stage.name], (stage.name, path)
    a, b, c = _stage("a", outputs=["x"]), _stage("b", inputs=["x"], outputs=["y"]), _stage("c", inputs=["y"])
    assert [s.name for s in pipeline.order([c, b, a])] == ["a", "b", "c"]
    with pytest.raises(pipeline.PipelineError, match="cycle"):
        pipeline.order([_stage("p", inputs=["q.out"], outputs=["p.out"]), _stage("q", inputs=["p.out"], outputs=["q.out"])])
    with pytest.raises(pipeline.PipelineError, match="two stages"):
        pipeline.producers([_stage("p", outputs=["x"]), _stage("q", leaves=["x"])])


def test_every_file_a_command_reads_is_a_declared_input():
    """What the flags name, plus (for a command that continues a run, ``bcz dagger --iterations k``) files inside
    its own ``--out`` folder that an earlier stage left there, or a marker beside a catalog it reads (that the
    collection finished, ``human-videos-190``). A stage with no command (an export) reads its inputs in its
    ``after``."""
    for stage in reproduce.STAGES:
        if not stage.commands():
            assert stage.after is not None and stage.inputs, stage.name
            continue
        read, outs = set(), set()
        for argv in stage.commands():
            for flag, value in zip(argv, argv[1:]):
                if flag in READS:
                    read.add(value if value.endswith((".sqlite", ".safetensors", ".npz", ".json")) else f"{value}/catalog.sqlite")
                if flag == "--out":
                    outs.add(value.rstrip("/") + "/")
        assert read <= set(stage.inputs), stage.name
        beside = {str(Path(r).parent) + "/" for r in read if r.endswith("catalog.sqlite")}
        beside |= {str(Path(r).parent.parent) + "/" for r in read if r.endswith("/dataset/catalog.sqlite")}  # its run
        assert all(path.startswith(tuple(outs | beside)) for path in set(stage.inputs) - read), stage.name


def test_every_data_file_has_a_stage_or_an_archive_entry():
    made = pipeline.producers(reproduce.STAGES)
    root = artifacts.repo_root()
    shipped = {p.relative_to(root).as_posix() for p in (root / "data").rglob("*")
               if p.is_file() and not any(part.startswith(".") for part in p.relative_to(root).parts)}
    orphans = sorted(shipped - set(made) - set(pipeline.ARCHIVED) - set(pipeline.NOTES))
    assert not orphans, f"files in data/ with no stage and no archive entry: {orphans}"
    for path, commit in pipeline.ARCHIVED.items():
        assert path in shipped and path not in made, path
        log = subprocess.run(["git", "log", "--format=%h", "--abbrev=7", "--", path], cwd=root, capture_output=True,
                             text=True)
        if log.returncode == 0 and log.stdout.strip():  # (a checkout without history cannot say)
            assert commit in log.stdout.split(), f"{path}: commit {commit} did not write it"
        assert artifacts.regenerate_command(path.removeprefix("data/")) == f"git checkout {commit} -- {path}"


def test_a_stage_whose_inputs_are_missing_is_refused_naming_the_stage_that_makes_them(monkeypatch):
    assert pipeline.blocked([_stage("b", inputs=["x"])], [_stage("a", outputs=["x"]), _stage("b", inputs=["x"])],
                            present=lambda path: False) == ["[b] needs x; it is made by stage a "
                                                            "(`bcz reproduce --stage a` first)"]
    a, b = _stage("a", outputs=["x"]), _stage("b", inputs=["x"])
    assert pipeline.blocked([a, b], [a, b], present=lambda path: False) == []  # a runs first and makes x
    from bcz_lib.commands import reproduce as command

    monkeypatch.setattr(pipeline, "exists", lambda path: False)  # a checkout with nothing in runs/ or data/
    monkeypatch.setattr(command, "run_stage", lambda *a, **k: pytest.fail("a refused stage ran"))
    args = argparse.Namespace(list=False, json=False, stage=["eval-5-hgdagger"], force=False)
    with pytest.raises(SystemExit, match=r"needs runs/ch5_dagger8/final/policy.safetensors; it is made by stage "
                                         r"dagger-8"):
        command.main(args)


def test_list_json_prints_the_graph(capsys):
    assert commands.main(["reproduce", "--list", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    by_name = {s["name"]: s for s in doc["stages"]}
    assert [s["name"] for s in doc["stages"]] == [s.name for s in pipeline.order(reproduce.STAGES)]
    for stage in reproduce.STAGES:
        row = by_name[stage.name]
        assert row["inputs"] == list(stage.inputs) and row["outputs"] == list(stage.outputs)
        assert all(command.startswith("bcz ") for command in row["commands"])
    assert by_name["eval-5-hgdagger"]["needs"] == ["dagger-8"]
    assert doc["archived"] == pipeline.ARCHIVED


def test_every_point_of_the_curve_is_a_stage_and_the_dagger_40_point_is_the_checks_command():
    from bcz_lib.reproduce import CURVE_DEMOS, CURVE_FROM_CHECK, CURVE_METHODS, STAGES, curve_result

    outputs = {o: s for s in STAGES for o in s.outputs}
    for arm in ("state", "random"):
        for method in CURVE_METHODS:
            for n in CURVE_DEMOS:
                assert f"data/results/{curve_result(arm, method, n)}.json" in outputs
    from bcz_lib.single_task import Recipe

    (check,) = outputs["data/results/ch4_bench_learn_check.json"].commands()
    assert check[check.index("--seed") + 1] == str(reproduce.CHECK_SEED) and "random" in check[check.index("--arms") + 1]
    assert "--demos" not in check and Recipe().demos == CURVE_FROM_CHECK[1]  # 40 demos, the recipe's default
    assert not {"--noise", "--iterations", "--beta-decay"} & set(check)  # the recipe's DART and DAgger
    with pytest.raises(ValueError, match="no curve point 'dagger' at 30 demos"):
        curve_result("random", "dagger", 30)


def test_the_policy_of_record_is_an_fp16_export_that_bcz_eval_runs_as_deployed(tmp_path, monkeypatch):
    from safetensors import safe_open

    from bcz_lib import reproduce_dagger
    from bcz_lib.policy import Policy, PolicyConfig, deployed_ensemble, load_policy, save_policy

    start, k = reproduce_dagger.RECORD_21["onehot"]
    run = tmp_path / "repo" / reproduce_dagger.oracle21_checkpoint("onehot", k, start)
    save_policy(run, Policy(PolicyConfig(width=4, image_size=32, embedding_dim=100)),
                extra={"conditioning": "onehot", "commit": "abc"})
    (run.parent / "run.json").write_text(json.dumps({"commit": "def", "wall_s": 12.0, "dataset": {"states": 3}}))
    monkeypatch.setattr(reproduce_dagger, "repo_root", lambda: tmp_path / "repo")
    monkeypatch.setattr(reproduce_dagger, "data_dir", lambda: tmp_path / "data")
    stage = next(s for s in reproduce.STAGES if s.name == "record-21-onehot")
    assert stage.inputs == (reproduce_dagger.oracle21_checkpoint("onehot", k, start),) and stage.commands() == []
    stage.after()
    out = tmp_path / "data" / "checkpoints" / "policy21_onehot.safetensors"
    loaded = load_policy(out)
    assert deployed_ensemble(loaded.extra) == reproduce_dagger.RECORD_DEPLOY["ensemble"] == 10
    assert loaded.extra["commit"] == "def" and loaded.extra["command"].startswith("bcz dagger ")
    assert f"--iterations {k}" in loaded.extra["command"] and deployed_ensemble({}) == 1
    with safe_open(str(out), framework="pt") as f:
        assert all(f.get_tensor(name).dtype != torch.float32 for name in f.keys())
    check = next(s for s in reproduce.STAGES if s.name == "check-21-onehot").commands()[0]
    assert check[:6] == ("eval", "--checkpoint", reproduce_dagger.record_checkpoint("onehot"), "--family", "21-task",
                         "--distractors") and "--ensemble" not in check  # the checkpoint's own deployment
    assert check[check.index("--seed") + 1] == str(reproduce_dagger.RECORD_CHECK_SEED) and "--json" in check


def test_a_record_at_iteration_0_is_the_starting_checkpoint_re_exported_with_its_own_command(tmp_path, monkeypatch):
    from bcz_lib import reproduce_dagger
    from bcz_lib.policy import Policy, PolicyConfig, deployed_ensemble, load_policy, save_policy

    start, k = reproduce_dagger.RECORD_21["language"]
    assert k == 0  # attempt 8 itself: its own400 iteration did no better on seed 0
    source = tmp_path / "repo" / reproduce_dagger.oracle21_checkpoint("language", 0, start)
    assert source.name == "policy_language_400demos.safetensors"
    save_policy(source, Policy(PolicyConfig(width=4, image_size=32, embedding_dim=384)),
                extra={"conditioning": "language", "commit": "abc", "command": "bcz train --steps 12000"})
    monkeypatch.setattr(reproduce_dagger, "repo_root", lambda: tmp_path / "repo")
    monkeypatch.setattr(reproduce_dagger, "data_dir", lambda: tmp_path / "data")
    stage = next(s for s in reproduce.STAGES if s.name == "record-21-language")
    assert stage.inputs == (reproduce_dagger.oracle21_checkpoint("language", 0, start),) and "attempt 8" in stage.describe
    stage.after()
    loaded = load_policy(tmp_path / "data" / "checkpoints" / "policy21_language.safetensors")
    assert loaded.extra["command"] == "bcz train --steps 12000" and loaded.extra["commit"] == "abc"
    assert deployed_ensemble(loaded.extra) == 10
    check = next(s for s in reproduce.STAGES if s.name == "check-21-language").commands()[0]
    assert check[2] == "data/checkpoints/policy21_language.safetensors" and "--ensemble" not in check


def test_the_equal_data_arms_have_equal_episodes_equal_steps_and_plain_expert_demos():
    from bcz_lib import reproduce_dagger as rd
    from bcz_lib.single_task import Recipe

    assert rd.EQUAL_SEED == reproduce.CHECK_SEED
    r = Recipe()
    assert rd.EQUAL_SCOPES["1task"][2:] == (r.pixel_steps, r.pixel_finetune_steps, r.heldout)  # bench learn recipe
    stages = {s.name: s for s in reproduce.STAGES}
    for scope, arm in rd.EQUAL_RUNS:
        (argv,) = stages[f"equal-data-{scope}-{arm}"].commands()

        def flag(name: str, default: int, argv=argv) -> int:
            return int(argv[argv.index(name) + 1]) if name in argv else default

        demos, rounds = flag("--demos", r.demos), flag("--iterations", r.iterations)
        episodes = demos + rounds * flag("--dagger-episodes", r.dagger_episodes)  # the half arm: the mixed arms' start
        assert episodes == {"expert-half": rd.EQUAL_EPISODES // 2,  # equal labels: about four take-over episodes a demo
                            "hgdagger-labels": rd.EQUAL_EPISODES // 2 * 5}.get(arm, rd.EQUAL_EPISODES)
        sc = rd.EQUAL_SCOPES[scope]
        total = flag("--pixel-steps", r.pixel_steps) + rounds * flag("--pixel-finetune-steps", r.pixel_finetune_steps)
        evaluated = flag("--final-steps", 0) or total  # the evaluated policy's steps: from scratch, or in all
        assert evaluated == sc.demo_steps + rd.EQUAL_ROUNDS * sc.round_steps  # equal compute within a scope
        assert ("--final-steps" in argv) == (arm not in ("expert", "expert-half", "hgdagger-finetuned"))  # afresh (App. K)
        assert argv[argv.index("--noise") + 1] == "0" and argv[argv.index("--out") + 1] == rd.equal_data_result(scope, arm)
        assert ("--family" in argv) == (scope == "8task") and flag("--episodes", 0) == sc.episodes
    for scope in rd.EQUAL_SCOPES:
        (hg,) = stages[f"equal-data-{scope}-hgdagger"].commands()
        assert hg[hg.index("--supervision") + 1] == "hg"
        dagger = stages[f"equal-data-{scope}-dagger"]
        (argv,) = dagger.commands()
        assert argv[argv.index("--dagger-labels-like") + 1] == rd.equal_data_result(scope, "hgdagger")
        assert dagger.inputs == (rd.equal_data_result(scope, "hgdagger"),)


def test_object_probe_draws_ten_pick_and_place_tasks_by_its_stated_rule():
    """Chapter 6's object probe: numpy ``default_rng(0).choice`` of the 70 pick-and-place training tasks."""
    import numpy as np

    from bcz_lib.reproduce_video import OBJECT_PROBE_TASKS
    from bcz_lib.tasks import get_task, train_tasks

    pick_place = [t.sentence for t in train_tasks() if t.skill == "pick-place"]
    drawn = np.random.default_rng(0).choice(len(pick_place), 10, replace=False)
    assert OBJECT_PROBE_TASKS == tuple(pick_place[i] for i in sorted(drawn))
    assert {get_task(s).skill for s in OBJECT_PROBE_TASKS} == {"pick-place"}


def test_a_part_of_a_long_video_run_ships_its_curve_so_far(tmp_path, monkeypatch):
    """``train-video-<loss>190-<k>``: the steps up to its snapshot, and what the snapshot records."""
    import json

    from bcz_lib import reproduce_video
    from bcz_lib.video_encoder import VideoEncoder, VideoEncoderConfig, save_video_encoder

    monkeypatch.setenv("BCZ_DATA", str(tmp_path / "data"))
    run = tmp_path / "run"
    run.mkdir()
    rows = [{"step": s, "loss": 1.0 / s} for s in range(1, 301)]
    rows += [{"step": s, "video_accuracy": s / 1000} for s in (100, 200, 300)]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in sorted(rows, key=lambda r: r["step"])))
    (run / "config.json").write_text(json.dumps({"steps": 600, "seed": 0}))
    save_video_encoder(run / "encoder_step200.safetensors", VideoEncoder(VideoEncoderConfig(width=2, frame_size=8)),
                       {"step": 200, "of_steps": 600, "commit": "abc123"})
    argv = ("train-video", "encoder", "--out", str(run), "--until-step", "200")
    reproduce_video._ship_video_run("part", lambda: argv, until=200)()
    doc = json.loads((tmp_path / "data" / "results" / "part.json").read_text())
    assert (doc["step"], doc["of_steps"], doc["commit"]) == (200, 600, "abc123")
    assert [r["step"] for r in doc["accuracy_curve"]] == [100, 200]  # not the steps after the snapshot
    assert max(r["step"] for r in doc["curve"]) == 200 and doc["config"]["steps"] == 600
    assert doc["command"].startswith("bcz train-video encoder --out ") and "--until-step 200" in doc["command"]


def test_extend_reads_the_aggregate_of_two_iterations_before_a_third_adds_to_it():
    """extend-21-<c> waits for its run's iteration 2 and, in a whole run, goes before iteration 3 (which would
    add to the aggregate it reads); its recipe is bcz dagger's fine-tune at its steps."""
    from bcz_lib import dagger
    from bcz_lib import reproduce_dagger as rd

    names = [s.name for s in pipeline.order(reproduce.STAGES)]
    for c, (start, _) in rd.RECORD_21.items():
        assert (names.index(f"dagger-21-{c}-{start}-{rd.EXTEND_AFTER_21}") < names.index(f"extend-21-{c}")
                < names.index(f"dagger-21-{c}-{start}-{rd.EXTEND_AFTER_21 + 1}"))
        argv = rd._extend21_argv(c)
        value = lambda flag, argv=argv: argv[argv.index(flag) + 1]  # noqa: E731
        recipe = dagger.train_config("d", [], type("P", (), {"width": 32, "image_size": 64}), c, rd.EXTEND_STEPS_21,
                                     1, "o", fine_tune=True)
        assert (float(value("--lr")), value("--lr-schedule"), int(value("--warmup-steps")), int(value("--val-every")),
                int(value("--seed"))) == (recipe.lr, recipe.lr_schedule, recipe.warmup_steps, recipe.val_every, recipe.seed)
        assert "--balanced" in argv and "--failed-takeovers" in argv and value("--catalog") == rd._aggregate21(c, start)
