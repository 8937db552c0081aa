"""Tests of shared autonomy and HG-DAgger (chapter 5; paper §4, §6.3, App. K): the gating rule, the
supervisor's rollouts, one tiny iteration end to end, the live metric, ``bcz dagger``'s errors, the
exercise graders.

Rollouts use an untrained width-8 policy at 32 px and one-hot conditioning (no sentence encoder);
the iteration trains it 10 steps on a stand-in catalog. One torch thread throughout.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sqlite3

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from bcz_lib import aggregate, dagger, gate, live_metric, shared_autonomy  # noqa: E402
from bcz_lib.catalog import Catalog  # noqa: E402
from bcz_lib.collect import collect  # noqa: E402
from bcz_lib.commands import main  # noqa: E402
from bcz_lib.conditioning import embedding_table  # noqa: E402
from bcz_lib.episodes import count_interventions, read_episode  # noqa: E402
from bcz_lib.exercises import ch5  # noqa: E402
from bcz_lib.gate import GatingRule, Situation  # noqa: E402
from bcz_lib.policy import Policy, PolicyConfig, load_policy, save_policy, set_threads  # noqa: E402
from bcz_lib.runs import PROVENANCE  # noqa: E402
from bcz_lib.sim.env import make_env  # noqa: E402
from bcz_lib.supervisor import Supervisor  # noqa: E402
from bcz_lib.teleop import TeleopSession  # noqa: E402

EASY = "knock the bottle over"
set_threads(1)


def stub(*_args, **_kwargs):
    raise NotImplementedError


def sit(policy=(0.03, 0, 0), plan=(0.03, 0, 0), moved=0.02, pg=0.3, eg=0.3, **kw) -> Situation:
    return Situation(np.array(policy, float), np.array(plan, float), pg, eg, moved, **kw)


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory):
    """An untrained width-8, 32 px, one-hot policy saved as a checkpoint."""
    torch.manual_seed(0)
    model = Policy(PolicyConfig(width=8, image_size=32, embedding_dim=100)).eval()
    path = tmp_path_factory.mktemp("policy") / "tiny.safetensors"
    save_policy(path, model, extra={"conditioning": "onehot"})
    return path


# --------------------------------------------------------------------------- 1. the gating rule
def test_step_judgements():
    rule = GatingRule()
    assert not gate.off_course(sit(policy=(0.02, 0.01, 0)))  # 27 deg: on course
    assert gate.off_course(sit(policy=(-0.02, 0.01, 0)))  # 153 deg
    assert not gate.off_course(sit(policy=(-0.02, 0, 0), plan=(0.002, 0, 0)))  # the plan barely moves: not judged
    assert not gate.off_course(sit(policy=(-0.0005, 0, 0)))  # the policy barely moves: (b)'s business
    assert gate.stalled(sit(moved=0.0005)) and not gate.stalled(sit(moved=0.01))
    assert not gate.stalled(sit(moved=float("nan")))  # the first step: nothing moved yet
    assert gate.wrong_grip(sit(pg=0.0, eg=1.0)) and not gate.wrong_grip(sit(pg=0.9, eg=1.0))
    assert gate.imminent_failure(sit(dropped=True)) == "dropped"
    assert gate.imminent_failure(sit(out_of_reach=True)) == "out-of-reach"
    assert gate.step_fault(sit(), rule) is None
    assert gate.angle_deg(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])) == pytest.approx(90.0)


def test_patience_and_immediate_take_over():
    away = sit(policy=(-0.03, 0, 0))
    good = sit()
    rule = GatingRule(patience=3)
    assert not gate.should_intervene([away, away], rule)
    assert gate.should_intervene([away, away, away], rule)
    assert gate.intervention_reason([away, away, away], rule) == "off-course"
    assert not gate.should_intervene([away, away, good], rule)
    assert gate.intervention_reason([good, sit(dropped=True)], rule) == "dropped"  # no patience for a drop
    mixed = [away, sit(moved=0.0), sit(pg=0.0, eg=1.0, policy=(0, 0, 0), plan=(0, 0, 0))]
    assert gate.should_intervene(mixed, rule)  # wrong steps of different kinds add up
    assert not gate.should_intervene([])


def test_hand_back_rule_and_trust_backoff():
    rule = GatingRule(hand_back_after=10, max_control=60, trust_backoff=2.0)
    assert not gate.should_hand_back(5, "approach", "descend", rule)  # too early
    assert not gate.should_hand_back(12, "approach", "approach", rule)  # no sub-goal reached yet
    assert gate.should_hand_back(12, "approach", "descend", rule)
    assert gate.should_hand_back(60, "approach", "approach", rule)  # max_control
    assert not gate.should_hand_back(12, "approach", "descend", rule, takeover=2)  # the 2nd holds 20 steps
    assert gate.should_hand_back(20, "approach", "descend", rule, takeover=2)
    with pytest.raises(ValueError):
        GatingRule(hand_back_after=10, max_control=5)


def test_the_reference_rule_gets_every_recorded_case_right():
    for situations, failing in ch5.gating_cases():
        assert gate.should_intervene(situations) == failing, situations[-1].note


# --------------------------------------------------------------------------- 2. the supervisor
def test_experts_take_over_from_mid_episode_states():
    """A fresh expert, reset where random motion left the arm, still finishes the task."""
    from bcz_lib.experts import expert_for

    for task in (EASY, "pick up the ceramic cup"):
        env = make_env(task, distractors=1, seed=3, image_size=32, render_images=False)
        env.reset(seed=3)
        rng = np.random.default_rng(3)
        for _ in range(12):
            env.step(np.r_[rng.normal(0, 0.02, 3), np.zeros(3), float(rng.random() < 0.5)].astype(np.float32))
        expert = expert_for(task, "ben", 3)
        expert.reset(env)
        done = success = False
        while not done:
            _, _, term, trunc, info = env.step(expert.act(env))
            success, done = success or info["success"], term or trunc
        env.close()
        assert success, task


def test_shared_autonomy_rollout_with_an_untrained_policy(tiny_policy, tmp_path):
    loaded = load_policy(tiny_policy)
    policy = shared_autonomy.policy_function(loaded, embedding_table([EASY], "onehot")[0])
    cat = Catalog(tmp_path / "data")
    outcomes = []
    for seed in (0, 1):
        env = make_env(EASY, distractors=1, seed=seed, image_size=32)
        session = TeleopSession(env, cat, operator="ben", kind="hgdagger")
        outcomes.append(shared_autonomy.run_shared_autonomy(session, policy, Supervisor(EASY, "ben", seed), seed=seed))
        env.close()
    assert any(o.success for o in outcomes), "the supervisor should finish an easy task at least sometimes"
    for o in outcomes:
        assert o.interventions >= 1 and o.takeovers and o.takeovers[0].step < 20  # caught within 2 s
        assert o.interventions == len(o.takeovers)
        episode = read_episode(o.path)
        assert episode.metadata["kind"] == "hgdagger" and episode.engaged.all()
        assert int(episode.interventions.sum()) == o.intervention_steps == sum(t.steps for t in o.takeovers)
        assert count_interventions(episode.interventions, episode.engaged) == o.interventions
        row = cat.get(o.episode_id)
        assert row["kind"] == "hgdagger" and row["interventions"] == o.interventions
        assert bool(row["success"]) == o.success
    s = live_metric.summarize([(o.success, o.interventions) for o in outcomes])
    assert s.intervention_rate == pytest.approx(np.mean([o.interventions for o in outcomes]))
    assert s.autonomous_success == 0.0 and s.episodes == 2
    cat.close()


def test_a_custom_gate_drives_the_supervisor(tiny_policy, tmp_path):
    loaded = load_policy(tiny_policy)
    policy = shared_autonomy.policy_function(loaded, embedding_table([EASY], "onehot")[0])
    seen = []

    def never(recent):
        seen.append(len(recent))
        return False

    env = make_env(EASY, distractors=1, seed=0, image_size=32, max_steps=8)
    out = shared_autonomy.run_shared_autonomy(TeleopSession(env, kind="hgdagger"), policy,
                                              Supervisor(EASY, "ben", 0, gate=never), seed=0)
    env.close()
    assert out.interventions == 0 and out.intervention_steps == 0 and seen == list(range(1, 9))
    env = make_env(EASY, distractors=1, seed=0, image_size=32, max_steps=8)
    out = shared_autonomy.run_shared_autonomy(
        TeleopSession(env, kind="hgdagger"), policy, Supervisor(EASY, "ben", 0, gate=lambda recent: len(recent) == 2),
        seed=0)
    env.close()
    assert out.takeovers[0].step == 1 and out.takeovers[0].reason == "gate" and out.interventions == 1


def test_summary_numbers():
    s = live_metric.summarize([(True, 0), (True, 2), (False, 1), (True, 0)], ["stalled", "off-course", "stalled"])
    assert s.intervention_rate == pytest.approx(0.75) and s.interventions == 3
    assert s.autonomous_success == pytest.approx(0.5) and s.autonomous_success_std == pytest.approx(0.25)
    assert s.success == pytest.approx(0.75) and s.takeover_reasons == {"off-course": 1, "stalled": 2}
    with pytest.raises(ValueError):
        live_metric.summarize([])


def test_training_uses_only_the_intervention_steps_of_hgdagger_episodes(tiny_policy, tmp_path):
    from bcz_lib.dataset import DatasetError, TrainingSet

    loaded = load_policy(tiny_policy)
    policy = shared_autonomy.policy_function(loaded, embedding_table([EASY], "onehot")[0])
    cat = Catalog(tmp_path / "data")
    env = make_env(EASY, distractors=1, seed=0, image_size=32)
    out = shared_autonomy.run_shared_autonomy(TeleopSession(env, cat, operator="ben", kind="hgdagger"), policy,
                                              Supervisor(EASY, "ben", 0), seed=0)
    env.close()
    cat.close()
    episode = read_episode(out.path)
    data = TrainingSet.from_catalog(tmp_path / "data", success=None)
    assert len(data) > 0 and np.all(episode.interventions[data.step])
    assert set(data.episode_kind) == {"hgdagger"} and np.array_equal(data.takeover_rows(), np.arange(len(data)))
    everything = TrainingSet.from_catalog(tmp_path / "data", success=None, hgdagger_steps="all")
    assert len(everything) > len(data)
    with Catalog(tmp_path / "data") as cat:  # a failed episode: its take-overs only with failed_kinds
        cat.relabel(out.episode_id, False)
    with pytest.raises(DatasetError, match="no episodes"):
        TrainingSet.from_catalog(tmp_path / "data")
    kept = TrainingSet.from_catalog(tmp_path / "data", failed_kinds=("hgdagger",))
    assert np.array_equal(kept.step, data.step)
    assert np.array_equal(TrainingSet.from_catalog(tmp_path / "data", failed_kinds="hgdagger").step, data.step)
    for other in ({"failed_kinds": ("expert",)}, {"kind": "expert", "failed_kinds": ("hgdagger",)},
                  {"split": "val", "failed_kinds": ("hgdagger",)}):  # the OR binds inside the other conditions
        with pytest.raises(DatasetError, match="no episodes"):
            TrainingSet.from_catalog(tmp_path / "data", **other)
    cfg = dagger.DaggerConfig(catalog="c", tasks=[EASY], out="o", policy="p")
    assert "failed_takeovers" not in cfg.defining() and dagger._overrides(cfg) == {}  # old runs continue
    kept_cfg = dataclasses.replace(cfg, failed_takeovers=True, supervisor="oracle")
    assert kept_cfg.defining()["failed_takeovers"] and dagger._overrides(kept_cfg) == {"failed_kinds": ["hgdagger"]}
    import argparse

    from bcz_lib.commands import train as train_cmd
    parser = argparse.ArgumentParser()
    train_cmd.arguments(parser)  # bcz train keeps them as bcz dagger does, and only when asked
    assert train_cmd._overrides(parser.parse_args(["--failed-takeovers"]))["failed_kinds"] == ["hgdagger"]
    assert "failed_kinds" not in train_cmd._overrides(parser.parse_args([]))
    tcfg = dagger.train_config(tmp_path / "data", [EASY], loaded.config, "onehot", 5, 0, tmp_path / "t",
                               fine_tune=True, overrides=dagger._overrides(kept_cfg))
    from bcz_lib.train import TrainConfig

    tcfg.out = str(tmp_path / "t")
    (tmp_path / "c.json").write_text(json.dumps({"train": tcfg.to_dict()}))
    assert TrainConfig.from_file(tmp_path / "c.json").failed_kinds == ["hgdagger"]  # what a resumed run reads
    with pytest.raises(dagger.DaggerError, match="--supervisor oracle"):  # the expert's labels are its own path
        dagger.run_dagger(dataclasses.replace(cfg, failed_takeovers=True, out=str(tmp_path / "r")))


# --------------------------------------------------------------------------- 3. one tiny iteration
@pytest.fixture(scope="module")
def stand_in_catalog(tmp_path_factory):
    out = tmp_path_factory.mktemp("dagger") / "demos"
    collect([EASY], 3, out, seed=2, expert="stand-in", max_steps=10, image_size=32, distractors=1, progress=False)
    return out


TINY_TRAIN = dict(success=None, batch_size=4, val_fraction=0.0, val_every=0, checkpoint_every=0, threads=1,
                  prefetch=0)


def test_one_iteration_end_to_end_then_skipped(stand_in_catalog, tiny_policy, tmp_path):
    cfg = dagger.DaggerConfig(catalog=str(stand_in_catalog), tasks=[EASY], out=str(tmp_path / "run"),
                              policy=str(tiny_policy), iterations=1, episodes=2, seed=0, train_steps=10,
                              distractors="1", image_size=32, max_steps=25, train_overrides=TINY_TRAIN)
    result = dagger.run_dagger(cfg, progress=False)
    doc = json.loads((tmp_path / "run" / "iterations.json").read_text())
    assert len(doc["iterations"]) == 1 and result.skipped == []
    row = doc["iterations"][0]
    assert row["iteration"] == 1 and row["episodes"] == 2 and row["intervention_rate"] >= 1
    for key in ("autonomous_success", "autonomous_success_std", "wall_s", "collect_wall_s", "train_wall_s",
                "seconds_per_episode", "commit", "seed", "policy_trained", "policy_deployed"):
        assert key in row, key
    assert doc["config"]["train_steps"] == 10 and doc["seed"] == 0 and set(PROVENANCE) <= set(doc)
    assert row["dataset"]["expert"] == 3 and row["dataset"]["hgdagger"] == 2
    trained = load_policy(row["policy_trained"])
    assert trained.extra["step"] == 10
    train_cfg = json.loads((tmp_path / "run" / "iter_01" / "train" / "config.json").read_text())
    assert train_cfg["train"]["init_from"] == str(tiny_policy)  # fine-tuned from the deployed policy
    before = load_policy(tiny_policy).policy.state_dict()
    assert any(not torch.equal(v, before[k]) for k, v in trained.policy.state_dict().items())
    with Catalog(stand_in_catalog) as source:  # the source catalog is never written
        assert len(source) == 3
    # a rerun skips the finished iteration
    again = dagger.run_dagger(cfg, progress=False)
    assert again.skipped == [1] and again.iterations == doc["iterations"]
    # other arguments in the same folder are refused
    with pytest.raises(aggregate.DaggerError, match="other arguments"):
        dagger.run_dagger(dagger.DaggerConfig(**{**cfg.__dict__, "episodes": 3}), progress=False)


def test_an_interrupted_collection_resumes_without_duplicates(stand_in_catalog, tiny_policy, tmp_path):
    dataset = tmp_path / "dataset"
    aggregate.prepare_dataset(stand_in_catalog, dataset, [EASY], expert_episodes=2)
    kw = dict(seed=1, distractors=1, image_size=32, max_steps=8, progress=False)
    first = shared_autonomy.collect_iteration(dataset, 1, [EASY], 2, tiny_policy, **kw)
    assert first.collected == 2 and first.already == 0
    with sqlite3.connect(dataset / "catalog.sqlite") as db:  # the parent died before cataloguing one file
        db.execute("DELETE FROM episodes WHERE kind = 'hgdagger' AND path LIKE '%000001.npz'")
    again = shared_autonomy.collect_iteration(dataset, 1, [EASY], 2, tiny_policy, **kw)
    assert again.collected == 0 and again.already == 2
    with Catalog(dataset) as cat:
        assert cat.query("SELECT COUNT(*) FROM episodes WHERE kind = 'hgdagger'")[0][0] == 2
        assert cat.query("SELECT COUNT(*) FROM episodes WHERE kind = 'expert'")[0][0] == 2  # expert_episodes=2
        assert cat.check().ok


def test_no_iterations_and_a_final_policy_is_the_expert_only_arm(stand_in_catalog, tiny_policy, tmp_path):
    cfg = dagger.DaggerConfig(catalog=str(stand_in_catalog), tasks=[EASY], out=str(tmp_path / "arm"),
                              policy=str(tiny_policy), iterations=0, expert_episodes=2, final_steps=5,
                              distractors="1", image_size=32, train_overrides=TINY_TRAIN)
    result = dagger.run_dagger(cfg, progress=False)
    assert result.iterations == [] and result.final["dataset"] == {"expert": 2, "expert_successful": 0}
    assert load_policy(result.policy).extra["step"] == 5
    assert json.loads((tmp_path / "arm" / "final" / "config.json").read_text())["train"]["init_from"] is None


def test_fine_tuning_needs_the_same_architecture(stand_in_catalog, tiny_policy, tmp_path):
    from bcz_lib.train import TrainConfig, TrainError, train

    config = TrainConfig(catalog=str(stand_in_catalog), width=16, image_size=32, conditioning="onehot", steps=1,
                         success=None, out=str(tmp_path / "t"), init_from=str(tiny_policy), progress=False)
    with pytest.raises(TrainError, match="same width"):
        train(config)


# --------------------------------------------------------------------------- 4. the live metric
def test_intervention_success_correlation():
    assert live_metric.intervention_success_correlation([3, 2, 1, 0.5], [0.1, 0.2, 0.4, 0.5]) < -0.9
    assert live_metric.intervention_success_correlation([1, 2, 3], [1, 2, 3]) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="at least 3"):
        live_metric.intervention_success_correlation([1, 2], [0.5, 0.4])
    with pytest.raises(ValueError, match="constant"):
        live_metric.intervention_success_correlation([1, 2, 3], [0.2, 0.2, 0.2])
    rates, success = live_metric.iteration_points({"iterations": [{"intervention_rate": 2, "autonomous_success": 0.1}]})
    assert rates == [2.0] and success == [0.1]
    doc = {"iterations": [{"per_task": {"a": {"intervention_rate": 1, "autonomous_success": 0.5},
                                        "b": {"intervention_rate": 3, "autonomous_success": 0.0}}}]}
    assert live_metric.iteration_points(doc, per_task=True) == ([1.0, 3.0], [0.5, 0.0])


# --------------------------------------------------------------------------- 5. bcz dagger's errors
def test_cli_errors(stand_in_catalog, tiny_policy, tmp_path, capsys):
    base = ["dagger", "--catalog", str(stand_in_catalog), "--out", str(tmp_path / "r"), "--no-progress"]
    assert main(base + ["--tasks", "knock the bottle overr", "--policy", str(tiny_policy)]) == 2
    assert "knock the bottle over" in capsys.readouterr().err  # names the closest task
    assert main(base + ["--tasks", EASY, "--policy", str(tmp_path / "missing.safetensors")]) == 2
    assert "bcz train" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "catalog.sqlite").write_bytes(b"this is not a database" * 100)
    assert main(["dagger", "--catalog", str(bad), "--tasks", EASY, "--policy", str(tiny_policy),
                 "--out", str(tmp_path / "r2")]) == 2
    assert "bcz db" in capsys.readouterr().err
    assert main(["dagger", "--catalog", str(tmp_path / "nowhere"), "--tasks", EASY, "--policy", str(tiny_policy),
                 "--out", str(tmp_path / "r3")]) == 2
    assert "bcz collect" in capsys.readouterr().err
    assert main(base + ["--tasks", EASY, "--policy", str(tiny_policy), "--episodes", "0"]) == 2
    assert "--episodes" in capsys.readouterr().err
    assert not (tmp_path / "r3").exists()
    assert aggregate.resolve_tasks(family="8-task") and len(aggregate.resolve_tasks(family="8-task")) == 8


def test_cli_without_the_shipped_policy(stand_in_catalog, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("BCZ_DATA", str(tmp_path / "empty"))  # no data/checkpoints/policy_language.safetensors
    assert main(["dagger", "--catalog", str(stand_in_catalog), "--tasks", EASY, "--out", str(tmp_path / "r")]) == 2
    assert "bcz reproduce" in capsys.readouterr().err


def test_cli_refuses_heldout_tasks(stand_in_catalog, tiny_policy, tmp_path, capsys):
    from bcz_lib.tasks import heldout_tasks

    held = heldout_tasks()[0].sentence
    assert main(["dagger", "--catalog", str(stand_in_catalog), "--tasks", held, "--policy", str(tiny_policy),
                 "--out", str(tmp_path / "r")]) == 2
    assert "held-out" in capsys.readouterr().err


# --------------------------------------------------------------------------- 6. the exercises
def test_gating_rule_exercise():
    assert ch5.check_gating_rule(gate.should_intervene).passed
    assert "not attempted" in ch5.check_gating_rule(stub).message
    impatient = ch5.check_gating_rule(ch5.twitchy)
    assert not impatient.passed and "Hint" in impatient.message
    never = ch5.check_gating_rule(lambda recent: False)
    assert not never.passed


def test_intervention_stats_exercise():
    assert ch5.check_intervention_stats(gate.intervention_stats).passed
    assert "not attempted" in ch5.check_intervention_stats(stub).message

    def steps_not_runs(flags, failing):
        return sum(int(np.sum(f)) for f in flags) / len(flags), 0

    grade = ch5.check_intervention_stats(steps_not_runs)
    assert not grade.passed and "runs" in grade.message
    flags = [np.array([0, 1, 1, 0, 1], bool)]
    assert gate.intervention_stats(flags, [np.array([0, 1, 1, 0, 0], bool)]) == (2.0, 1)


def test_the_oracle_supervisor_labels_the_states_it_drives(tmp_path):
    """supervisor="oracle": judged by the oracle's label, its take-overs keep that label; the policy's steps none."""
    from bcz_lib.dataset import episode_targets

    task = "place the bottle in the ceramic bowl"
    def policy(obs):  # a policy that does nothing: the oracle's plan moves, the arm does not (stalled)
        return np.zeros(7, np.float32)

    sup = shared_autonomy.make_supervisor("oracle", task, "ada", 4,
                                          GatingRule(max_angle_deg=90, patience=2, hand_back_after=3, max_control=8))
    assert sup.rule.patience == 2
    env = make_env(task, distractors=1, seed=4, image_size=32, max_steps=30)
    try:
        out = shared_autonomy.run_shared_autonomy(TeleopSession(env, operator="ada", kind="hgdagger"), policy, sup,
                                                  seed=4, path=tmp_path / "e.npz")
    finally:
        env.close()
    ep = read_episode(tmp_path / "e.npz")
    inter = ep.interventions
    assert out.interventions >= 1 and inter.any() and (~inter).any()
    assert ep.oracle_mask[inter, 0].all() and not ep.oracle_mask[~inter].any()
    np.testing.assert_allclose(ep.actions[inter, :6], ep.oracle_trajectory[inter, 0, :6], atol=1e-5)  # it drove its label
    assert np.array_equal(np.flatnonzero(episode_targets(ep, "adaptive", 1).keep), np.flatnonzero(inter))
    assert shared_autonomy.make_supervisor("oracle", task, "ada", 0).rule == gate.ORACLE_RULE
    with pytest.raises(ValueError, match="unknown supervisor 'person'"):
        shared_autonomy.make_supervisor("person", task, "ada", 0)
    cfg = dagger.DaggerConfig(catalog="c", tasks=[task], out="o", policy="p")
    assert "supervisor" not in cfg.defining()  # runs made before the oracle supervisor continue
    assert dagger.DaggerConfig(**{**cfg.__dict__, "supervisor": "oracle"}).defining()["supervisor"] == "oracle"


def test_full_dagger_labels_every_state_and_trains_on_them_all(tmp_path):
    """supervisor="oracle-dagger": the same gate and take-overs, and the oracle's label at the policy's steps too;
    the training set keeps every labelled state (HG-DAgger's, from the same kind of episode, only the take-overs)."""
    from bcz_lib.dataset import TrainingSet

    task = "place the bottle in the ceramic bowl"
    rule = GatingRule(max_angle_deg=90, patience=2, hand_back_after=3, max_control=8)
    lengths = {}
    for kind in ("oracle", "oracle-dagger"):
        sup = shared_autonomy.make_supervisor(kind, task, "ada", 4, rule)
        assert sup.labels_policy_steps == (kind == "oracle-dagger") and sup.rule == rule
        cat = Catalog(tmp_path / kind)
        env = make_env(task, distractors=1, seed=4, image_size=32, max_steps=30)
        try:
            out = shared_autonomy.run_shared_autonomy(TeleopSession(env, cat, operator="oracle", kind="hgdagger"),
                                                      lambda obs: np.zeros(7, np.float32), sup, seed=4)
        finally:
            env.close()
            cat.close()
        ep = read_episode(out.path)
        assert out.interventions >= 1 and (~ep.interventions).any()  # it took over, and let the policy drive
        labelled = ep.oracle_mask[:, 0]
        assert labelled[ep.interventions].all()
        assert labelled[~ep.interventions].all() == (kind == "oracle-dagger")
        assert labelled[~ep.interventions].any() == (kind == "oracle-dagger")
        data = TrainingSet.from_catalog(tmp_path / kind, success=None)
        assert sorted(data.step.tolist()) == np.flatnonzero(labelled).tolist()
        lengths[kind] = len(data)
    assert lengths["oracle-dagger"] > lengths["oracle"]
    env = make_env(task, distractors=1, seed=4, image_size=32, max_steps=30)
    try:
        env.reset(seed=4)
        with pytest.raises(ValueError, match="labels any state"):  # the recording expert labels only its own path
            Supervisor(task, "ada", 0, labels_policy_steps=True).reset(env)
    finally:
        env.close()
    from bcz_lib.commands import build_parser
    from bcz_lib.commands.dagger import config_from_args

    args_list = ["dagger", "--catalog", str(tmp_path / "oracle"), "--tasks", task, "--policy", "p",
                 "--supervisor", "oracle-dagger", "--out", str(tmp_path / "run")]
    args = build_parser("dagger").parse_args(args_list)
    cfg = config_from_args(args)
    assert cfg.supervisor == "oracle-dagger" and cfg.rule == dataclasses.asdict(gate.ORACLE_RULE)
    assert cfg.defining()["supervisor"] == "oracle-dagger"
    assert "takeover_share" not in cfg.train_overrides  # old runs' manifests stay as they were
    shared = config_from_args(build_parser("dagger").parse_args([*args_list, "--takeover-share", "0.25"]))
    with pytest.raises(dagger.DaggerError, match="--takeover-share must be in"):  # before any collection
        config_from_args(build_parser("dagger").parse_args([*args_list, "--takeover-share", "1.5"]))
    assert shared.train_overrides == {"takeover_share": 0.25}
    assert dagger.train_config("d", [task], PolicyConfig(width=4, image_size=32), "onehot", 5, 0, "t", fine_tune=True,
                               overrides=dagger._overrides(shared)).takeover_share == 0.25
    from bcz_lib.train import TrainConfig, TrainError

    with pytest.raises(TrainError, match="takeover_share must be in"):
        TrainConfig(takeover_share=0.0)


def test_the_oracle_supervisor_teaches_in_one_style_and_old_runs_continue():
    sup = shared_autonomy.make_supervisor("oracle", "place the bottle in the ceramic bowl", "gus", 0)
    assert sup.operator == "ada"  # bcz_lib.oracle.SUPERVISOR, whatever operator the schedule drew
    cfg = dagger.DaggerConfig(catalog="c", tasks=[EASY], out="o", policy="p")
    old_rule = {k: v for k, v in cfg.rule.items() if k != "max_phase_steps"}  # a dagger.json made before rule (d)
    assert cfg.defining()["rule"] == old_rule
    oracle = dagger.DaggerConfig(**{**cfg.__dict__, "rule": dataclasses.asdict(gate.ORACLE_RULE)})
    assert oracle.defining()["rule"]["max_phase_steps"] == 50


def test_an_oracle_supervised_iteration_is_catalogued_as_the_oracles(tiny_policy, tmp_path):
    task = "place the bottle in the ceramic bowl"
    stats = shared_autonomy.collect_iteration(tmp_path / "ds", 1, [task], 2, tiny_policy, distractors=1, image_size=32,
                                              max_steps=12, supervisor="oracle", progress=False)
    assert stats.collected == 2
    with Catalog(tmp_path / "ds") as cat:
        rows = cat.query("SELECT operator, path FROM episodes")
    assert [r[0] for r in rows] == ["oracle", "oracle"]
    for _, path in rows:
        ep = read_episode(tmp_path / "ds" / path)
        assert ep.oracle_mask is not None and ep.oracle_mask.shape == (ep.length, 10)
        assert not ep.oracle_mask[~ep.interventions].any()  # labels only where the oracle drove
    with pytest.raises(ValueError, match="unknown supervisor 'person'"):
        shared_autonomy.collect_iteration(tmp_path / "x", 1, [task], 1, tiny_policy, supervisor="person")


def test_an_ensembled_driver_sees_every_frame_and_drives_as_the_evaluation_does(tiny_policy, tmp_path):
    """--ensemble K: the policy drives through a temporal ensemble, is shown the frames the supervisor drives
    too (its memory is of consecutive steps), and starts each episode afresh."""
    from bcz_lib.evaluate import executed_action
    from bcz_lib.temporal_ensemble import TemporalEnsemble

    loaded = load_policy(tiny_policy)
    z = embedding_table([EASY], "onehot")[0]
    driver = shared_autonomy.policy_function(loaded, z, ensemble=4)
    assert isinstance(driver, shared_autonomy.EnsembledDriver) and driver.sees_every_frame
    env = make_env(EASY, distractors=1, seed=0, image_size=32, max_steps=20)
    try:
        obs, _ = env.reset(seed=0)
        frames = [obs["image"]]
        for _ in range(5):
            obs, *_ = env.step(np.r_[np.random.default_rng(len(frames)).normal(0, 0.01, 3), 0, 0, 0, 0])
            frames.append(obs["image"])
        reference = TemporalEnsemble(4)
        for frame in frames:
            want = executed_action(reference, loaded.policy.predict(frame[None], z[None])[0])
            np.testing.assert_allclose(driver({"image": frame}), want, atol=1e-6)
        driver.reset()
        first = loaded.policy.predict(frames[0][None], z[None])[0, 0]
        np.testing.assert_allclose(driver({"image": frames[0]}), first, atol=1e-6)  # a fresh memory: step 0

        seen = []

        class Counting(shared_autonomy.EnsembledDriver):
            def __call__(self, obs):
                seen.append(1)
                return super().__call__(obs)

            def reset(self):
                resets.append(len(self.ensemble._history))
                super().reset()

        resets = []
        counting = Counting(loaded.policy, z, 4)
        for episode in range(2):  # one driver, two episodes: each starts with a fresh memory
            seen.clear()
            sup = Supervisor(EASY, "ben", 0, GatingRule(max_angle_deg=1, patience=3, hand_back_after=3, max_control=5))
            out = shared_autonomy.run_shared_autonomy(TeleopSession(env, operator="ben", kind="hgdagger"), counting,
                                                      sup, seed=episode, path=tmp_path / f"e{episode}.npz")
            flags = read_episode(tmp_path / f"e{episode}.npz").interventions
            assert out.intervention_steps > 0 and len(seen) == out.length  # asked at every step, take-overs included
            assert np.any(flags[:-1] & ~flags[1:])  # handed back, and the policy drove on
        assert len(resets) == 2 and resets[1] == 4  # the second episode's reset forgot the first's predictions
    finally:
        env.close()
    assert "ensemble" not in dagger.DaggerConfig(catalog="c", tasks=[EASY], out="o", policy="p").defining()
    with pytest.raises(ValueError, match="ensemble"):
        shared_autonomy.policy_function(loaded, z, ensemble=0)
    with pytest.raises(dagger.DaggerError, match="--ensemble"):
        dagger.run_dagger(dagger.DaggerConfig(catalog="c", tasks=[EASY], out=str(tmp_path / "r"), policy=tiny_policy,
                                              ensemble=11))
