"""What data/ ships is small, loads safely and carries its provenance (chapters 3-7)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bcz_lib import artifacts, reproduce, reproduce_dagger, reproduce_video
from bcz_lib.policy import load_policy
from bcz_lib.tasks import is_heldout, train_tasks


def test_data_stays_small():
    total = sum(p.stat().st_size for p in artifacts.data_dir().rglob("*") if p.is_file())
    # 90 MB: the two policies of record (issue 21) joined the checkpoints; the language one repeats attempt 8's
    # weights with its deployment setting (7.6 MB), the first file to drop when a record is an alias
    assert total < 90 * 2**20, f"data/ holds {total / 2**20:.1f} MB; keep it to tens of MB"


@pytest.mark.parametrize("conditioning", ["language", "onehot"])
def test_shipped_checkpoint_loads_with_its_provenance(conditioning):
    loaded = load_policy(artifacts.data_path(f"checkpoints/policy_{conditioning}.safetensors"))
    assert loaded.extra["conditioning"] == conditioning
    assert loaded.extra["step"] == reproduce.TRAIN_STEPS_21
    assert loaded.extra["command"].startswith("bcz train ") and loaded.extra["commit"]
    assert loaded.config.embedding_dim == (384 if conditioning == "language" else 100)


@pytest.mark.parametrize("conditioning", ["language", "onehot"])
def test_shipped_results_cover_the_family_with_config_seed_commit(conditioning):
    doc = json.loads(artifacts.data_path(f"results/ch4_21task_{conditioning}.json").read_text())
    assert set(doc["tasks"]) == {t.sentence for t in train_tasks("21-task")}
    assert doc["seed"] == 0 and doc["commit"] and doc["config"]["checkpoint_extra"]["conditioning"] == conditioning
    for cell in doc["tasks"].values():
        assert cell["episodes"] == 10 and 0 <= cell["success"] <= 1


@pytest.mark.parametrize("name, iterations", [("ch5_dagger_8task", reproduce_dagger.DAGGER_ITERATIONS), ("ch5_dagger_live", 3)])
def test_shipped_dagger_runs_carry_their_rows_and_no_machine_paths(name, iterations):
    text = artifacts.data_path(f"results/{name}.json").read_text()
    doc = json.loads(text)
    assert [r["iteration"] for r in doc["iterations"]] == list(range(1, iterations + 1))
    assert doc["command"].startswith("bcz dagger ") and all(r["commit"] for r in doc["iterations"])
    for row in doc["iterations"]:
        assert row["episodes"] == 10 * len(row["per_task"]) and 0 <= row["autonomous_success"] <= row["success"] <= 1
    assert '": "/' not in text  # every path is repo-relative


@pytest.mark.parametrize("name", ["ablation_expert", "ablation_hgdagger", "iteration1", "iteration4"])
def test_shipped_chapter5_evaluations_cover_the_8_task_subset(name):
    doc = json.loads(artifacts.data_path(f"results/ch5_{name}_8task.json").read_text())
    assert set(doc["tasks"]) == {t.sentence for t in train_tasks("21-task") if t.eight_task}
    assert doc["seed"] == 0 and doc["commit"] and all(c["episodes"] == 10 for c in doc["tasks"].values())


@pytest.mark.parametrize("conditioning", ["language", "onehot"])
def test_shipped_100_task_checkpoint_loads_with_its_provenance(conditioning):
    loaded = load_policy(artifacts.data_path(f"checkpoints/policy100_{conditioning}.safetensors"))
    assert loaded.extra["conditioning"] == conditioning and loaded.extra["step"] == reproduce.TRAIN_STEPS_100
    assert loaded.extra["command"].startswith("bcz train ") and "runs/demos100" in loaded.extra["command"]
    assert len(loaded.extra["tasks"]) == 100 and not any(is_heldout(t) for t in loaded.extra["tasks"])


@pytest.mark.parametrize("name, tasks", [("ch7_heldout_1", "heldout"), ("ch7_heldout_4-5", "heldout"),
                                         ("ch7_paraphrase_close", "heldout"), ("ch7_paraphrase_far", "heldout"),
                                         ("ch7_train21_language", "21-task"), ("ch7_train21_onehot", "21-task")])
def test_shipped_chapter7_evaluations_cover_their_tasks_with_provenance(name, tasks):
    from bcz_lib.tasks import heldout_tasks

    text = artifacts.data_path(f"results/{name}.json").read_text()
    doc = json.loads(text)
    want = heldout_tasks() if tasks == "heldout" else train_tasks(tasks)
    assert set(doc["tasks"]) == {t.sentence for t in want}
    assert doc["seed"] == 0 and doc["commit"] and doc["command"].startswith("bcz eval ")
    assert "policy100_" in doc["checkpoint"] and all(c["episodes"] == 10 for c in doc["tasks"].values())
    assert ("paraphrase" in doc) == name.startswith("ch7_paraphrase")
    assert '": "/' not in text  # every path is repo-relative


def test_shipped_chapter7_attempt2_is_the_21_task_policy_on_the_heldout_tasks():
    from bcz_lib.tasks import heldout_tasks

    doc = json.loads(artifacts.data_path("results/ch7_attempt2_21task_heldout_1.json").read_text())
    assert set(doc["tasks"]) == {t.sentence for t in heldout_tasks()} and doc["config"]["distractors"] == 1
    assert doc["checkpoint"] == "data/checkpoints/policy_language.safetensors" and doc["command"].startswith("bcz eval ")


ABLATION_FILES = ["ch4_single_multitask_language", "ch4_single_multitask_onehot", "ch4_single_multitask100_language",
                  "ch4_single_multitask100_onehot", "ch4_single_random40", "ch4_single_random200",
                  "ch4_single_random1000", "ch4_single_fixed40", "ch4_single_fixed40_fixedscene",
                  "ch4_single_fixed200", "ch4_single_fixed200_fixedscene", "ch3_labels_single_n1",
                  "ch3_labels_single_n3", "ch3_labels_single_multitask_onehot_n1",
                  "ch3_labels_single_multitask_onehot_n3"]


@pytest.mark.parametrize("name", ABLATION_FILES)
def test_shipped_ablation_evaluations_are_the_one_task_with_provenance(name):
    text = artifacts.data_path(f"results/{name}.json").read_text()
    doc = json.loads(text)
    assert list(doc["tasks"]) == [reproduce.ONE_TASK] and doc["tasks"][reproduce.ONE_TASK]["episodes"] == 20
    assert doc["seed"] == 0 and doc["commit"] and doc["command"].startswith("bcz eval ")
    assert doc["config"]["distractors"] == 1
    assert doc["config"]["scene_seed"] == (reproduce.SINGLE_SCENE_SEED if name.endswith("_fixedscene") else None)
    assert '": "/' not in text  # every path is repo-relative


def test_shipped_label_ablation_policy_and_family_result():
    loaded = load_policy(artifacts.data_path("checkpoints/policy_onehot_n1.safetensors"))
    assert loaded.extra["step"] == reproduce.TRAIN_STEPS_21 and "--labels fixed --n 1" in loaded.extra["command"]
    for arm in ("n1", "n3", "adaptive"):
        doc = json.loads(artifacts.data_path(f"results/ch3_labels_21task_onehot_{arm}.json").read_text())
        assert set(doc["tasks"]) == {t.sentence for t in train_tasks("21-task")}
        assert all(c["episodes"] == 10 for c in doc["tasks"].values()) and doc["commit"]
        assert f"runs/ch4_onehot_{arm}" in doc["checkpoint"] or f"policy_onehot_{arm}" in doc["checkpoint"]
        assert doc["config"]["checkpoint_extra"]["step"] == reproduce.TRAIN_STEPS_21


def test_shipped_video_encoder_and_vectors_carry_their_provenance():
    from bcz_lib.conditioning import TaskVectors
    from bcz_lib.video_encoder import load_video_encoder

    encoder, extra = load_video_encoder(artifacts.data_path("encoders/video_encoder.safetensors"))
    assert extra["loss"] == "bcz" and extra["step"] == reproduce_video.VIDEO_STEPS and extra["commit"]
    assert len(extra["tasks"]) == 100 and not any(is_heldout(t) for t in extra["tasks"])
    train = TaskVectors.load(artifacts.data_path("encoders/task_vectors_train.npz"))
    heldout = TaskVectors.load(artifacts.data_path("encoders/task_vectors_heldout.npz"))
    assert set(train) == {t.sentence for t in train_tasks()} and all(v == 10 for v in train.info["videos"].values())
    assert len(heldout) == 28 and all(is_heldout(t) for t in heldout)  # held-out videos only condition at test time
    for vectors in (train, heldout):
        assert abs(float(np.linalg.norm(next(iter(vectors.values())))) - 1) < 1e-5
        assert not vectors.info["encoder"].startswith("/") and vectors.info["encoder"].endswith("video_encoder.safetensors")
        assert vectors.info["command"].startswith("bcz train-video vectors ") and vectors.info["commit"]


@pytest.mark.parametrize("name", ["bcz", "language_task", "language_50-50", "language_uniform", "tecnet"])
def test_shipped_encoder_runs_carry_command_config_and_accuracy(name):
    text = artifacts.data_path(f"results/ch6_encoder_{name}.json").read_text()
    doc = json.loads(text)
    assert doc["command"].startswith("bcz train-video encoder ") and doc["commit"] and doc["seed"] == 0
    assert doc["config"]["steps"] == reproduce_video.VIDEO_STEPS == doc["step"] and doc["val_videos"] >= 300
    assert 0 <= doc["video_accuracy"] <= 1 and doc["curve"][-1]["step"] == reproduce_video.VIDEO_STEPS
    assert '": "/' not in text


def test_shipped_video_policy_and_its_evaluations():
    loaded = load_policy(artifacts.data_path("checkpoints/policy_video.safetensors"))
    assert loaded.extra["conditioning"] == "video" and loaded.extra["step"] == reproduce.TRAIN_STEPS_21
    assert "--task-vectors data/encoders/task_vectors_train.npz" in loaded.extra["command"]
    family = json.loads(artifacts.data_path("results/ch6_21task_video.json").read_text())
    assert set(family["tasks"]) == {t.sentence for t in train_tasks("21-task")}
    heldout = json.loads(artifacts.data_path("results/ch6_heldout_4-5_video.json").read_text())
    assert len(heldout["tasks"]) == 28 and all(is_heldout(t) for t in heldout["tasks"])
    for doc in (family, heldout):
        assert doc["command"].startswith("bcz eval ") and "--conditioning video" in doc["command"]
        assert all(c["episodes"] == 10 for c in doc["tasks"].values()) and doc["commit"] and doc["seed"] == 0


@pytest.mark.parametrize("conditioning", ["language", "onehot"])
def test_chapter4_attempt7_results_are_its_stages_recipe(conditioning):
    """Attempt 7's files: the family under chapter 4's protocol, from a policy of the attempt-7 stage's recipe."""
    doc = artifacts.load_result(f"{reproduce.ATTEMPT_7}_{conditioning}")
    assert set(doc["tasks"]) == {t.sentence for t in train_tasks("21-task")} and doc["seed"] == 0 and doc["commit"]
    assert all(c["episodes"] == 10 for c in doc["tasks"].values()) and doc["config"]["distractors"] == "1-5"
    assert doc["checkpoint"] == f"{reproduce._attempt7_run(conditioning)}/policy.safetensors"
    train = doc["config"]["train_config"]
    assert train["catalog"] == f"{reproduce.DEMOS_21_MORE}/catalog.sqlite" and train["conditioning"] == conditioning
    assert train["steps"] == reproduce.TRAIN_STEPS_21_MORE == doc["config"]["checkpoint_extra"]["step"]
    assert train["labels"] == "adaptive" and train["seed"] == 0


@pytest.mark.parametrize("conditioning", ["language", "onehot"])
def test_chapter4_best_policy_is_attempt_7_trained_on_by_its_stage(conditioning):
    """Attempt 8, shipped: attempt 7's weights, the x400 stage's command, and its evaluation under chapter 4's protocol."""
    import shlex

    loaded = load_policy(artifacts.data_path(reproduce.attempt8_checkpoint(conditioning).removeprefix("data/")))
    assert loaded.extra["command"] == "bcz " + shlex.join(reproduce._attempt8_argv(conditioning))
    assert loaded.extra["init_from"] == f"{reproduce._attempt7_run(conditioning)}/policy.safetensors"
    assert loaded.extra["step"] == reproduce.TRAIN_STEPS_21_WARM and loaded.extra["conditioning"] == conditioning
    assert loaded.extra["dataset"]["train_episodes"] > 0.8 * 21 * reproduce.DEMOS_PER_TASK_21_MOST
    doc = artifacts.load_result(f"{reproduce.ATTEMPT_8}_{conditioning}")
    assert doc["checkpoint"] == reproduce.attempt8_checkpoint(conditioning) and doc["seed"] == 0 and doc["commit"]
    assert set(doc["tasks"]) == {t.sentence for t in train_tasks("21-task")}
    assert all(c["episodes"] == 10 for c in doc["tasks"].values()) and doc["config"]["distractors"] == "1-5"


def test_shipped_video_diagnosis_carries_its_sets_intervals_and_provenance():
    doc = artifacts.load_result("ch6_video_diagnosis")
    assert doc["command"].startswith("bcz train-video diagnose ") and doc["commit"] and not doc["dirty"]
    assert doc["encoder"] == reproduce_video.VIDEO_ENCODER and doc["candidates"] == 100 and doc["chance"] == 0.01
    assert set(doc["sets"]) == {"human_train", "human_val", "robot_train", "robot_val"}
    for name, s in doc["sets"].items():
        c = s["accuracy"]
        assert c["n"] == doc["videos"][name] > 0 and c["low"] <= c["accuracy"] <= c["high"]
    assert len(doc["per_task"]) == 100 and set(doc["correlation"]) == {"train", "val"}


def test_the_readmes_results_at_a_glance_are_drawn_from_the_shipped_results(tmp_path) -> None:
    from bcz_lib import glance
    from bcz_lib.runs import repo_root

    assert glance.readme_is_current(repo_root() / "README.md"), (
        "README.md's results at a glance are stale: run `bcz info --glance --write-readme`")
    rows = glance.glance_rows()
    assert len(rows) == len(glance.HEADLINES) and all(0 <= r["ours"] <= 1 and r["trials"] > 0 for r in rows)
    stale = tmp_path / "README.md"
    stale.write_text(f"# x\n{glance.README_MARKERS[0]}\n| old |\n{glance.README_MARKERS[1]}\ntail\n")
    assert not glance.readme_is_current(stale)
    glance.write_readme(stale)
    assert glance.readme_is_current(stale) and stale.read_text().endswith("tail\n")
    with pytest.raises(ValueError, match="no results-at-a-glance block"):
        glance.readme_block("# a README without the markers")


def test_a_verdict_is_yes_at_or_above_the_paper_and_within_noise_inside_our_interval() -> None:
    from bcz_lib.glance import verdict

    assert verdict(21, 50, 0.42) == "yes" and verdict(20, 50, 0.42) == "within noise"
    assert verdict(10, 50, 0.42) == "not yet" and verdict(0, 20, 0.05) == "within noise"


def test_the_readmes_scaling_figures_are_the_shipped_benchmarks() -> None:
    """README, "Scaling up": the figures are data/results/bench_scale.json's (stage bench-scale), not typed."""
    from bcz_lib.runs import repo_root

    doc = json.loads((repo_root() / "data" / "results" / "bench_scale.json").read_text())
    readme = " ".join((repo_root() / "README.md").read_text().split())
    expected = (f"one scripted episode takes {doc['episode_s_one_core']:.2f} s on one core, so the paper's "
                f"{doc['paper_episodes']:,} episodes are {doc['paper_episodes_core_hours']:.1f} core-hours; the "
                f"paper-width policy (base width {doc['width']}) trains {doc['train_samples_per_s']:.0f} samples/s on "
                f"{doc['train_threads']} threads, so 1,000 steps of the paper's batch of {doc['paper_batch']:,} take "
                f"{doc['hours_per_1000_steps_of_paper_batch']:.0f} hours here")
    assert expected in readme, f"README's scaling-up figures are stale: write {expected!r}"
    assert doc["command"].startswith("bcz bench scale") and doc["width"] == 64
