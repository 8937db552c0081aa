"""Closed-loop evaluation and `bcz eval` (chapters 4 and 7; paper §6).

A tiny untrained policy (width 4, 32 px) keeps every rollout cheap; episodes
are capped at a few steps. The checks: structure of the result, determinism
for a seed, batched (n_envs=3) vs one-at-a-time (n_envs=1) outcomes, the
Wilson interval, recordings, and the CLI's JSON line and error messages.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from bcz_lib import commands, runs
from bcz_lib.conditioning import embedding_table
from bcz_lib.evaluate import EvalResult, episode_schedule, evaluate_policy, wilson_interval
from bcz_lib.policy import Policy, PolicyConfig, save_policy

TINY = PolicyConfig(width=4, image_size=32, embedding_dim=100)  # one-hot conditioned
TASKS = ["pick up the ceramic cup", "knock the eraser over"]
# unequal lengths, so environments finish at different steps and are refilled mid-batch
STEPS = {TASKS[0]: 4, TASKS[1]: 7}


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def tiny_policy() -> Policy:
    torch.manual_seed(0)
    return Policy(TINY).eval()


def _run(policy, n_envs: int, **kw) -> EvalResult:
    args = dict(episodes=2, distractors=1, seed=3, conditioning="onehot", image_size=32, max_steps=STEPS)
    args.update(kw)
    return evaluate_policy(policy, TASKS, n_envs=n_envs, **args)


@pytest.fixture(scope="module")
def batched(tiny_policy) -> EvalResult:
    return _run(tiny_policy, 3, record=1)


# --------------------------------------------------------------------------- Wilson interval
@pytest.mark.parametrize("k, n, expected", [
    (0, 10, (0.0, 0.2775)),
    (5, 10, (0.2366, 0.7634)),
    (10, 10, (0.7225, 1.0)),
    (25, 30, (0.6644, 0.9266)),
])
def test_wilson_interval_known_values(k, n, expected):
    assert wilson_interval(k, n) == pytest.approx(expected, abs=1e-4)


def test_wilson_interval_rejects_nonsense():
    for k, n in [(0, 0), (11, 10), (-1, 10), (0.5, 10)]:
        with pytest.raises(ValueError):
            wilson_interval(k, n)


# --------------------------------------------------------------------------- schedule
def test_schedule_is_seeded_per_task_and_episode():
    a = episode_schedule(TASKS, 3, seed=7, distractors="4-5")
    assert [(s.task, s.episode) for s in a] == [(t, k) for t in TASKS for k in range(3)]
    assert all(4 <= s.distractors <= 5 and 0 <= s.robot < 12 for s in a)
    assert len({s.seed for s in a}) == len(a)
    # the same episode whatever else is evaluated, in whatever order
    b = episode_schedule(TASKS[::-1], 3, seed=7, distractors="4-5")
    key = lambda s: (s.task, s.episode, s.seed, s.robot, s.distractors)  # noqa: E731
    assert sorted(map(key, a)) == sorted(map(key, b))
    assert key(episode_schedule(TASKS[:1], 1, seed=8)[0]) != key(episode_schedule(TASKS[:1], 1, seed=7)[0])


def test_a_fixed_scene_replaces_the_env_seed_only():
    a = episode_schedule(TASKS, 3, seed=7, distractors=1)
    fixed = episode_schedule(TASKS, 3, seed=7, distractors=1, scene_seed=5)
    assert {s.seed for s in fixed} == {5}
    assert [(s.task, s.robot, s.distractors) for s in fixed] == [(s.task, s.robot, s.distractors) for s in a]
    with pytest.raises(ValueError, match="fixed number of distractors"):
        episode_schedule(TASKS, 1, distractors="4-5", scene_seed=5)


# --------------------------------------------------------------------------- the closed loop
def test_result_structure(batched):
    r = batched
    assert list(r.tasks) == TASKS
    for s, t in r.tasks.items():
        assert t.episodes == 2 and 0 <= t.successes <= 2
        assert t.success == t.successes / 2 and t.std >= 0
        assert 0 <= t.wilson[0] <= t.success <= t.wilson[1] <= 1
        assert t.mean_length <= STEPS[s]
    assert [e.index for e in r.episodes] == list(range(4))
    e = r.episodes[0]
    assert e.task == TASKS[0] and e.length == STEPS[TASKS[0]] and not e.unstable
    assert "ceramic cup" in e.objects and e.ee_to_object > 0 and e.object_to_target is None
    assert r.env_steps == sum(ep.length for ep in r.episodes) and r.steps_per_s > 0
    assert r.config["seed"] == 3 and r.config["conditioning"] == "onehot" and r.config["policy"]["width"] == 4
    json.dumps(r.to_dict())  # JSON-able
    assert set(r.summary()[TASKS[1]]) == {"success", "std", "episodes"}
    assert "Wilson 95%" in r.table() and TASKS[1] in r.table()


def test_deterministic_for_a_seed(tiny_policy, batched):
    again = _run(tiny_policy, 3, record=1)
    assert [e.to_dict() for e in again.episodes] == [e.to_dict() for e in batched.episodes]
    np.testing.assert_array_equal(again.recordings[0].qpos, batched.recordings[0].qpos)
    other = _run(tiny_policy, 3, seed=4)
    assert [e.seed for e in other.episodes] != [e.seed for e in batched.episodes]


def test_batched_equals_unbatched(tiny_policy, batched):
    """Same schedule, same outcomes with 3 environments per forward pass as with 1.

    Batched convolutions round differently (~1e-7 on an action), so distances
    agree to a tolerance, not bit for bit.
    """
    single = _run(tiny_policy, 1)
    for a, b in zip(single.episodes, batched.episodes):
        assert (a.task, a.episode, a.seed, a.robot, a.objects, a.success, a.length) == \
               (b.task, b.episode, b.seed, b.robot, b.objects, b.success, b.length)
        assert a.ee_to_object == pytest.approx(b.ee_to_object, abs=1e-5)
        assert a.final_gripper == pytest.approx(b.final_gripper, abs=1e-5)


def test_recordings(batched, tmp_path):
    assert [(r.task, r.episode) for r in batched.recordings] == [(t, 0) for t in TASKS]
    rec = batched.recordings[0]
    T = STEPS[rec.task]
    assert rec.qpos.shape == (T + 1, rec.model.nq) and rec.images.shape == (T + 1, 32, 32, 3)
    assert rec.images.dtype == np.uint8 and rec.images.std() > 0
    strip = rec.filmstrip(frames=3)
    assert strip.shape == (32, 3 * 32 + 2 * 2, 3)
    paths = rec.write(tmp_path, html=False)
    assert paths[0].suffix == ".png" and paths[0].stat().st_size > 0
    import matplotlib

    matplotlib.use("Agg")
    ax = rec.plot_filmstrip(title="arm A")
    assert ax.get_title() == f"arm A: success {rec.success}" and ax.images[0].get_array().shape == rec.filmstrip().shape


def test_recorded_grip_positions_start_where_the_env_starts(batched):
    from bcz_lib.sim.env import make_env

    rec = batched.recordings[0]
    ep = next(e for e in batched.episodes if (e.task, e.episode) == (rec.task, rec.episode))
    path = rec.grip_positions()
    assert path.shape == (len(rec.qpos), 3) and np.all(np.isfinite(path))
    env = make_env(rec.task, distractors=ep.distractors, robot=ep.robot, seed=rec.seed, image_size=32)
    try:
        obs, _ = env.reset(seed=rec.seed)
        assert np.allclose(path[0], obs["ee_pos"], atol=1e-4)
    finally:
        env.close()
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).max() > 1e-4  # the arm moved


def test_conditioning_errors(tiny_policy):
    with pytest.raises(ValueError, match="held-out"):
        evaluate_policy(tiny_policy, ["place sponge in tray"], episodes=1, conditioning="onehot")
    with pytest.raises(ValueError, match="video conditioning needs embeddings"):
        evaluate_policy(tiny_policy, TASKS, episodes=1, conditioning="video")
    with pytest.raises(ValueError, match="100-d"):
        evaluate_policy(tiny_policy, TASKS, episodes=1, conditioning="video",
                        embeddings={t: np.zeros(7) for t in TASKS})


def test_video_provider_and_act_only_policy(tiny_policy):
    """A mapping of embeddings works, and so does a policy exposing only ``act``."""

    class ActOnly:
        config = TINY

        def act(self, image, embedding):
            return tiny_policy.act(image, embedding)

    table = dict(zip(TASKS, embedding_table(TASKS, "onehot")))
    a = evaluate_policy(ActOnly(), TASKS[:1], episodes=1, conditioning="video", embeddings=table,
                        image_size=32, max_steps=3, n_envs=1)
    b = evaluate_policy(tiny_policy, TASKS[:1], episodes=1, conditioning="onehot", image_size=32, max_steps=3,
                        n_envs=1)
    assert a.episodes[0].to_dict() == b.episodes[0].to_dict()


def test_evaluation_renders_at_the_policys_training_render_size():
    import dataclasses

    class Rendered48:  # a policy whose demonstrations were rendered at 48 px, seen at 32
        config = dataclasses.replace(TINY, render_size=48)
        sides: list[int] = []

        def act(self, image, embedding):
            self.sides.append(image.shape[0])
            return np.zeros(7, np.float32)

    policy = Rendered48()
    res = evaluate_policy(policy, TASKS[:1], episodes=1, conditioning="onehot", max_steps=2, n_envs=1)
    assert res.config["image_size"] == 48 and set(policy.sides) == {48}
    assert PolicyConfig(width=4, image_size=32).render_side == 32  # older checkpoints: the model's own size


# --------------------------------------------------------------------------- CLI
@pytest.fixture
def checkpoint(tiny_policy, tmp_path):
    return save_policy(tmp_path / "tiny.safetensors", tiny_policy, extra={"conditioning": "onehot"})


def test_cli_json_last_line_and_result_file(checkpoint, tmp_path, capsys):
    out = tmp_path / "results.json"
    rc = commands.main(["eval", "--checkpoint", str(checkpoint), "--tasks", TASKS[0], "--episodes", "2",
                   "--max-steps", "3", "--n-envs", "2", "--seed", "5", "--json", "--out", str(out),
                   "--no-progress"])
    assert rc == 0
    lines = capsys.readouterr().out.strip().splitlines()
    summary = json.loads(lines[-1])
    assert set(summary) == {TASKS[0]} and set(summary[TASKS[0]]) == {"success", "std", "episodes"}
    assert summary[TASKS[0]]["episodes"] == 2
    assert any("success (std)" in line for line in lines)
    doc = json.loads(out.read_text())
    assert doc["seed"] == 5 and doc["commit"] == runs.git_commit()[0] and doc["wall_time_s"] > 0
    assert set(runs.PROVENANCE) <= set(doc)
    assert doc["command"].startswith("bcz eval --checkpoint ") and "--seed 5" in doc["command"]
    assert doc["config"]["conditioning"] == "onehot" and doc["config"]["episodes"] == 2
    assert len(doc["episodes"]) == 2
    assert doc["config"]["train_config"] is None  # not a run folder's policy: no training config beside it


def test_cli_result_file_carries_the_training_config_of_a_run_folder_policy(checkpoint, tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"policy": {}, "train": {"steps": 7, "catalog": "runs/d"}}))
    out = tmp_path / "results.json"
    assert commands.main(["eval", "--checkpoint", str(checkpoint), "--tasks", TASKS[0], "--episodes", "1",
                     "--max-steps", "2", "--n-envs", "1", "--out", str(out), "--no-progress"]) == 0
    assert json.loads(out.read_text())["config"]["train_config"] == {"steps": 7, "catalog": "runs/d"}


@pytest.mark.parametrize("flag, expected", [((), 3), (("--ensemble", "1"), 1)])
def test_cli_runs_a_checkpoint_as_deployed_unless_told(tiny_policy, tmp_path, capsys, flag, expected):
    deployed = save_policy(tmp_path / "record.safetensors", tiny_policy,
                           extra={"conditioning": "onehot", "deploy": {"ensemble": 3}})
    out = tmp_path / "results.json"
    assert commands.main(["eval", "--checkpoint", str(deployed), "--tasks", TASKS[0], "--episodes", "1",
                          "--max-steps", "2", "--n-envs", "1", "--out", str(out), "--no-progress", *flag]) == 0
    assert json.loads(out.read_text())["config"]["ensemble"] == expected
    assert ("deployment setting" in capsys.readouterr().out) == (not flag)


def test_cli_refuses_a_bad_deployment_setting(tiny_policy, tmp_path, capsys):
    bad = save_policy(tmp_path / "bad.safetensors", tiny_policy, extra={"deploy": {"ensemble": 0}})
    assert commands.main(["eval", "--checkpoint", str(bad), "--tasks", TASKS[0], "--episodes", "1"]) == 2
    assert "deploy.ensemble must be a positive integer" in capsys.readouterr().err
    from bcz_lib.policy import CheckpointError, deployed_ensemble

    with pytest.raises(CheckpointError, match="or pass --ensemble K"):
        deployed_ensemble({"deploy": "ten"})
    assert deployed_ensemble({"deploy": {"ensemble": 10}}) == 10 and deployed_ensemble({}) == 1


def test_cli_missing_default_checkpoint_names_the_command(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("BCZ_DATA", str(tmp_path))
    assert commands.main(["eval", "--tasks", TASKS[0], "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "policy100_language.safetensors" in err and "bcz reproduce --stage train-100-language" in err
    assert "bcz train" in err


def test_cli_missing_explicit_checkpoint(tmp_path, capsys):
    assert commands.main(["eval", "--checkpoint", str(tmp_path / "nope.safetensors"), "--tasks", TASKS[0]]) == 2
    assert "bcz train" in capsys.readouterr().err


def test_cli_unknown_sentence_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("BCZ_DATA", str(tmp_path))  # no checkpoint either: the task is checked first
    assert commands.main(["eval", "--tasks", "pick up the unicorn", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "unknown task" in err and "bcz tasks" in err


class HalfClosed:
    """Predicts no motion and a closure of 0.6 (or 0.4) everywhere."""

    def __init__(self, closure: float) -> None:
        self.closure = closure

    def predict(self, images, z):
        out = np.zeros((len(images), 10, 7), np.float32)
        out[..., 6] = self.closure
        return out


@pytest.mark.parametrize("closure, binary", [(0.6, 1.0), (0.4, 0.0)])
def test_binary_gripper_thresholds_the_executed_closure(closure, binary):
    from bcz_lib.evaluate import _trajectories, executed_action
    from bcz_lib.temporal_ensemble import TemporalEnsemble

    predict, _ = _trajectories(HalfClosed(closure))
    trajectory = predict(np.zeros((1, 32, 32, 3), np.uint8), np.zeros((1, 100)))[0]
    assert executed_action(TemporalEnsemble(1), trajectory, binary_gripper=True)[6] == binary
    assert executed_action(TemporalEnsemble(1), trajectory)[6] == pytest.approx(closure)
    r = evaluate_policy(HalfClosed(closure), TASKS[:1], episodes=1, distractors=1, seed=3, conditioning="onehot",
                        image_size=32, max_steps=8, gripper="binary")
    assert r.config["gripper"] == "binary"
    expected = 0.5 if binary else 0.0  # the hand closes (measured closure rises) only when commanded 1
    assert (r.episodes[0].final_gripper > expected) == bool(binary)
    with pytest.raises(ValueError, match="gripper"):
        evaluate_policy(HalfClosed(closure), TASKS[:1], episodes=1, conditioning="onehot", gripper="soft")


def test_cli_paraphrase_reads_the_reworded_command(tmp_path, capsys):
    from bcz_lib.language import EMBEDDING_DIM
    from bcz_lib.tasks import heldout_tasks
    from bcz_lib.zeroshot import PARAPHRASES

    torch.manual_seed(0)
    lang = save_policy(tmp_path / "lang.safetensors", Policy(PolicyConfig(width=4, image_size=32,
                                                                          embedding_dim=EMBEDDING_DIM)).eval(),
                       extra={"conditioning": "language"})
    task = heldout_tasks()[0].sentence
    out = tmp_path / "para.json"
    rc = commands.main(["eval", "--checkpoint", str(lang), "--tasks", task, "--episodes", "1", "--max-steps", "2",
                   "--n-envs", "1", "--paraphrase", "close", "--no-progress", "--out", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc["episodes"][0]["task"] == task  # the task's scene and detector ...
    assert doc["paraphrase"] == {"which": "close", "commands": {task: PARAPHRASES[task][0]}}  # ... its rewording read
    assert PARAPHRASES[task][0] != task
    # a one-hot policy, or a training task, has no paraphrase to read
    rc = commands.main(["eval", "--checkpoint", str(lang), "--tasks", TASKS[0], "--episodes", "1", "--paraphrase", "far"])
    assert rc == 2 and "--paraphrase needs" in capsys.readouterr().err


class LateMover:
    """Predicts standing still now and moving +x (half a step limit) at every later step of its trajectory."""

    def predict(self, images, z):
        out = np.zeros((len(images), 10, 7), np.float32)
        out[:, 1:, 0] = 0.5
        return out


def test_ensemble_executes_what_earlier_trajectories_said_about_now():
    def run(ensemble: int):
        r = evaluate_policy(LateMover(), TASKS[:1], episodes=1, distractors=1, seed=3, conditioning="onehot",
                            image_size=32, max_steps=6, record=1, ensemble=ensemble)
        return r, r.recordings[0].qpos
    paper, still = run(1)
    mean, moved = run(10)
    assert paper.config["ensemble"] == 1 and mean.config["ensemble"] == 10
    assert np.allclose(still[0], still[-1], atol=1e-3)  # step 0 alone says "stand still" every frame
    assert not np.allclose(moved[0], moved[-1], atol=1e-3)  # from frame 1 on, earlier plans say "move"


def test_ensemble_needs_a_policy_that_predicts_trajectories():
    class ActOnly:
        def act(self, image, embedding):
            return np.zeros(7, np.float32)

    with pytest.raises(ValueError, match="ensemble=10 needs a policy that predicts trajectories"):
        evaluate_policy(ActOnly(), TASKS[:1], episodes=1, conditioning="onehot", ensemble=10)
