"""Tests of the oracle that labels any state, DART/DAgger episodes and the state policy (chapter 3-4; App. C).

The oracle's labels are App. C's: on the states of an episode the resumed expert
drives, they match :func:`bcz_lib.labels.labels_for_episode` on the recording
(except at the few timer-driven phase switches); executed one step at a time
they solve the task, also under DART noise; the same state always gets the
same label (the property a learner needs).
"""

from __future__ import annotations

import copy
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bcz_lib.corrective import oracle_episode  # noqa: E402
from bcz_lib.labels import labels_for_episode  # noqa: E402
from bcz_lib.oracle import Oracle, compose  # noqa: E402
from bcz_lib.sim.env import make_env  # noqa: E402
from bcz_lib.state_policy import StatePolicy, state_features, train_state_policy  # noqa: E402

TASK = "place the bottle in the ceramic bowl"


def _expert_run(seed: int) -> tuple[dict, list, bool]:
    """An episode driven by the resumed expert's own machine, its recording and the oracle's label per state."""
    env = make_env(TASK, distractors=1, robot=0, seed=seed, render_images=False)
    obs, _ = env.reset(seed=seed)
    oracle = Oracle(env)
    expert = copy.copy(oracle.expert)
    expert.resume(env)
    rec = {k: [] for k in ("ee_pos", "ee_quat", "gripper", "joints", "actions")}
    labels, info = [], {"success": False}
    for _ in range(env.max_steps):
        labels.append(oracle.label(env))
        for k in ("ee_pos", "ee_quat", "gripper", "joints"):
            rec[k].append(np.asarray(obs[k], float))
        action = expert.act(env)
        rec["actions"].append(np.asarray(action, float))
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    for k in ("ee_pos", "ee_quat", "gripper", "joints"):
        rec[k].append(np.asarray(obs[k], float))
    env.close()
    episode = {k: np.array(v) for k, v in rec.items()}
    episode["gripper"] = episode["gripper"][:, 0]
    return episode, labels, bool(info["success"])


def test_oracle_reproduces_the_recorded_labels() -> None:
    agree = []
    for seed in (1, 2, 3, 4):  # pooled: single episodes range from 78 % to 95 %
        episode, labels, success = _expert_run(seed)
        assert success
        targets = labels_for_episode(episode)
        pairs = [(lab, targets.action[i]) for i, lab in enumerate(labels) if lab is not None and targets.keep[i]]
        assert len(pairs) > 20
        agree += [np.abs(a[:3] - b[:3]).max() < 1e-3 and abs(a[6] - b[6]) < 1e-3 for a, b in pairs]
    assert np.mean(agree) >= 0.8, f"only {np.mean(agree):.0%} of the recorded labels reproduced"


def test_the_same_state_gets_the_same_label() -> None:
    env = make_env(TASK, distractors=1, robot=0, seed=3, render_images=False)
    env.reset(seed=3)
    oracle = Oracle(env)
    for _ in range(6):
        env.step(oracle.label(env))
    first, again = oracle.trajectory(env), oracle.trajectory(env)
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])
    assert first[1][0]  # it has something to do
    env.close()


def test_oracle_executed_step_by_step_solves_the_task_under_noise() -> None:
    wins = [oracle_episode(TASK, s, noise=0.008).success for s in (11, 12, 13)]
    assert all(wins)


def test_dart_episode_records_clean_labels_of_noisy_states() -> None:
    rec = oracle_episode(TASK, 5, noise=0.01, rng=np.random.default_rng(0))
    assert rec.success and len(rec.features) == len(rec.trajectories) == len(rec.masks) > 20
    assert rec.oracle_steps == rec.steps
    assert np.abs(rec.labels[:, :3]).max() <= 0.1 + 1e-6  # commanded sums of at most two full steps


def test_compose_adds_translations_and_keeps_the_last_gripper() -> None:
    a = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0])
    b = np.array([0.0, 0.02, 0.0, 0.0, 0.0, 0.1, 1.0])
    out = compose([a, b])
    np.testing.assert_allclose(out[:3], [0.01, 0.02, 0.0])
    np.testing.assert_allclose(out[3:6], [0.0, 0.0, 0.2], atol=1e-9)
    assert out[6] == 1.0


def test_state_policy_fits_and_acts_with_an_open_or_closed_gripper() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(256, 5)).astype(np.float32)
    y = np.zeros((256, 7), np.float32)
    y[:, 0] = 0.02 * np.tanh(x[:, 0])
    y[:, 6] = (x[:, 1] > 0).astype(np.float32)
    fit = train_state_policy(x, y, steps=300, seed=0)
    assert isinstance(fit.policy, StatePolicy) and fit.final_loss < 0.2
    acts = np.array([fit.policy.act(v) for v in x[:64]])
    assert set(np.unique(acts[:, 6])) <= {0.0, 1.0}
    assert np.mean(acts[:, 6] == y[:64, 6]) > 0.9
    assert np.corrcoef(acts[:, 0], y[:64, 0])[0, 1] > 0.9
    with pytest.raises(ValueError, match="features"):
        train_state_policy(x, y[:10])


def test_state_features_have_a_fixed_size_across_layouts() -> None:
    sizes = set()
    for seed in (0, 1):
        env = make_env(TASK, distractors=1, robot=0, seed=seed, render_images=False)
        env.reset(seed=seed)
        sizes.add(state_features(env).shape)
        env.close()
    assert len(sizes) == 1


def test_state_features_ignore_a_round_objects_yaw_but_not_its_position() -> None:
    import mujoco

    env = make_env(TASK, distractors=1, robot=0, seed=3, render_images=False)
    env.reset(seed=3)
    before = state_features(env)
    body = env.model.body("bottle")
    adr = env.model.jnt_qposadr[body.jntadr[0]]
    turned = np.zeros(4)
    mujoco.mju_mulQuat(turned, np.array([np.cos(0.6), 0.0, 0.0, np.sin(0.6)]), env.data.qpos[adr + 3:adr + 7].copy())
    env.data.qpos[adr + 3:adr + 7] = turned  # the bottle turned 69 degrees about its axis
    mujoco.mj_forward(env.model, env.data)
    np.testing.assert_allclose(state_features(env), before, atol=1e-4)
    env.data.qpos[adr] += 0.02  # ... and moved 2 cm
    mujoco.mj_forward(env.model, env.data)
    assert np.abs(state_features(env) - before).max() > 0.019
    env.close()


def test_bench_learn_state_arm_runs_end_to_end_on_tiny_sizes() -> None:
    from bcz_lib.single_task import Recipe, run_arm

    recipe = Recipe(demos=2, iterations=1, dagger_episodes=1, steps=50, episodes=2, heldout=1)
    r = run_arm("state", 0, recipe, progress=False)
    assert r["step0_error"]["train"]["states"] == r["demo_states"] + r["corrective_states"]
    assert r["step0_error"]["heldout"]["states"] > 0 and r["step0_error"]["heldout"]["xyz_cm"] > 0
    for key in ("success", "wilson_low", "wilson_high", "demos", "corrective_states", "train_s", "eval_s"):
        assert key in r
    assert r["episodes"] == 2 and 0.0 <= r["wilson_low"] <= r["success"] <= r["wilson_high"] <= 1.0
    assert r["demos"] == 2 and r["demo_states"] > 20 and r["corrective_states"] > 0
    assert sum(r["failures"].values()) == 2 - r["successes"]
    assert r["dagger"][0]["beta"] == recipe.beta


def test_bench_learn_workers_give_the_result_of_a_run_in_turn(capsys) -> None:
    import json

    from bcz_lib.commands import main

    tiny = ["bench", "learn", "--json", "--arms", "state", "--seed", "3", "--demos", "1", "--iterations", "0",
            "--steps", "30", "--episodes", "1", "--heldout", "1"]
    results = []
    for extra in (["--threads", "1"], ["--workers", "2"]):  # in this process; in a spawned worker process
        assert main(tiny + extra) == 0
        results.append(json.loads(capsys.readouterr().out.strip().splitlines()[-1])["state"])
    keep = ("successes", "demo_states", "final_loss", "failures")
    assert {k: results[0][k] for k in keep} == {k: results[1][k] for k in keep}
    with pytest.raises(SystemExit, match="--workers must be >= 1"):
        main(tiny + ["--workers", "0"])
    with pytest.raises(SystemExit, match="--noise must be >= 0"):
        main(tiny + ["--noise", "-0.01"])
    with pytest.raises(SystemExit, match="--loss-weights takes three weights >= 0, xyz,rot,grip"):
        main(tiny + ["--loss-weights", "100,10"])
    with pytest.raises(SystemExit, match="--camera-fovy must be in 10..90 degrees, got 5"):
        main(tiny + ["--camera-fovy", "5"])


def test_bench_learn_noise_zero_gives_plain_demonstrations(capsys) -> None:
    import json

    from bcz_lib.commands import main

    tiny = ["bench", "learn", "--json", "--arms", "state", "--seed", "3", "--demos", "1", "--iterations", "0",
            "--steps", "30", "--episodes", "1", "--heldout", "1", "--threads", "1"]
    runs = {}
    for noise in ("0", "0.05"):
        assert main(tiny + ["--noise", noise]) == 0
        runs[noise] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["state"]
    assert runs["0"]["recipe"]["noise"] == 0.0 and runs["0.05"]["recipe"]["noise"] == 0.05
    assert runs["0"]["step0_error"]["train"] != runs["0.05"]["step0_error"]["train"]  # other states were visited


def test_step0_error_is_zero_for_the_oracle_and_the_label_size_for_a_still_policy() -> None:
    from bcz_lib.corrective import Recording
    from bcz_lib.single_task import step0_error

    labels = np.array([[0.03, -0.04, 0.0, 0, 0, 0, 1.0], [0.0, 0.0, -0.02, 0, 0, 0, 0.0]], np.float32)
    rec = Recording(True, 2, features=[np.array([0.0]), np.array([1.0])],
                    trajectories=[np.repeat(lab[None], 10, 0) for lab in labels])

    class Lookup:  # answers each state with its own label
        def act(self, f: np.ndarray) -> np.ndarray:
            return labels[int(f[0])]

    class Still:  # never moves, gripper open
        def act(self, f: np.ndarray) -> np.ndarray:
            return np.zeros(7, np.float32)

    assert step0_error("state", Lookup(), [rec]) == {"xyz_cm": 0.0, "gripper": 1.0, "states": 2}
    still = step0_error("state", Still(), [rec])
    assert still["xyz_cm"] == pytest.approx((5.0 + 2.0) / 2, abs=1e-3) and still["gripper"] == 0.5
    assert step0_error("state", Still(), [])["states"] == 0


def test_train_pixel_policy_fits_seeded_and_continues_from_init() -> None:
    import torch

    from bcz_lib.single_task import train_pixel_policy

    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (8, 72, 72, 3), dtype=np.uint8)
    trajectories = np.zeros((8, 10, 7), np.float32)
    trajectories[:, :, 0] = 0.01 * (np.arange(8) % 2)[:, None]  # two kinds of states: stay or move +x
    trajectories[:, :, 6] = (np.arange(8) % 2)[:, None]
    masks = np.ones((8, 10), bool)
    torch.set_num_threads(1)
    first = train_pixel_policy(images, trajectories, masks, steps=2, width=4, seed=5)
    again = train_pixel_policy(images, trajectories, masks, steps=2, width=4, seed=5)
    assert first.final_loss == again.final_loss and first.states == 8
    assert first.policy.config.render_size == 72 and not first.policy.training
    assert set(first.loss_shares) == {"xyz", "axis_angle", "gripper"}
    assert sum(first.loss_shares.values()) == pytest.approx(1.0, abs=1e-3) and first.loss_shares["gripper"] > 0
    grip_only = train_pixel_policy(images, trajectories, masks, steps=2, width=4, seed=5,
                                   loss_weights={"xyz": 0.0, "axis_angle": 0.0, "gripper": 1.0})
    assert grip_only.loss_shares == {"xyz": 0.0, "axis_angle": 0.0, "gripper": 1.0}
    from bcz_lib.policy import LOSS_WEIGHTS
    from bcz_lib.single_task import Recipe

    assert Recipe().loss_weights == tuple(LOSS_WEIGHTS.values())  # the recipe's default is App. D's
    longer = train_pixel_policy(images, trajectories, masks, steps=60, width=4, seed=5)
    assert longer.final_loss < first.final_loss
    before = longer.policy.stem.weight.detach().clone()
    tuned = train_pixel_policy(images, trajectories, masks, steps=1, width=4, seed=6, init=longer.policy)
    assert torch.equal(longer.policy.stem.weight, before)  # a copy is fine-tuned; the init is left as it was
    assert not torch.equal(tuned.policy.stem.weight, before)


def test_bench_learn_saves_a_pixel_arms_policy(tmp_path) -> None:
    from bcz_lib.policy import load_policy
    from bcz_lib.single_task import Recipe, run_arm

    recipe = Recipe(demos=1, iterations=0, pixel_steps=2, episodes=1, heldout=0)
    r = run_arm("random", 0, recipe, progress=False, save=str(tmp_path))
    loaded = load_policy(tmp_path / "random.safetensors")
    assert loaded.extra["arm"] == "random" and loaded.extra["recipe"]["pixel_steps"] == 2
    assert loaded.config.render_size == 72 and r["episodes"] == 1
    assert sum(r["loss_shares"].values()) == pytest.approx(1.0, abs=1e-3)


def test_the_dagger_driver_sees_every_frame_also_those_the_oracle_drives() -> None:
    from bcz_lib.corrective import oracle_episode

    calls = []

    def driver(obs, feats):  # noqa: ANN001, ANN202 - records, and would stand still
        calls.append(feats)
        return np.zeros(7)

    rec = oracle_episode("place the bottle in the ceramic bowl", 4, driver=driver, beta=1.0)
    assert rec.success and rec.oracle_steps == rec.steps == len(calls)
    assert len(rec.grip_positions) == len(rec.trajectories)  # the hand's path, one point per labelled state
    moved = np.linalg.norm(np.diff(np.array(rec.grip_positions), axis=0), axis=1)
    assert moved.max() < 0.1 and moved.sum() > 0.3  # a continuous path of the hand across the table


def test_pixel_actors_are_fresh_per_episode_and_ensemble_one_is_step_zero(tmp_path) -> None:
    import torch

    from bcz_lib.policy import Policy, PolicyConfig, save_policy
    from bcz_lib.single_task import ONE_TASK, actor_for, evaluate_saved

    def executed(step: np.ndarray) -> np.ndarray:  # step 0 as the paper executes it, the gripper thresholded
        action = step.astype(np.float64)
        action[6] = float(action[6] > 0.5)
        return action

    torch.manual_seed(0)
    policy = Policy(PolicyConfig(width=4, embedding_dim=1)).eval()
    frames = [{"image": np.full((72, 72, 3), v, np.uint8)} for v in (0, 90, 180)]
    step0 = [executed(policy.predict(f["image"][None], ONE_TASK)[0, 0]) for f in frames]
    paper = actor_for("random", policy, ensemble=1)()
    assert all(np.array_equal(paper(f, None), a) for f, a in zip(frames, step0))
    make = actor_for("random", policy, ensemble=10)
    first, second = make(), make()
    assert np.array_equal(first(frames[0], None), step0[0])  # nothing remembered yet: step 0
    first(frames[1], None)
    assert np.array_equal(second(frames[0], None), step0[0])  # a new episode starts afresh
    save_policy(tmp_path / "random.safetensors", policy, extra={"seed": 1})
    with pytest.raises(ValueError, match="trained with --seed 1, not 2; pass --seed 1"):
        evaluate_saved("random", str(tmp_path), 2)
    with pytest.raises(ValueError, match="only a pixel arm's policy is saved"):
        evaluate_saved("state", str(tmp_path), 1)


def test_bench_learn_rejects_an_unknown_arm() -> None:
    from bcz_lib.single_task import run_arm

    with pytest.raises(ValueError, match="unknown arm 'pixels'; the arms are fixed, random, state"):
        run_arm("pixels", 0)


def test_fixed_arm_episodes_differ_only_by_the_jittered_start() -> None:
    from bcz_lib.single_task import jitter_start

    poses = []
    for i in range(2):
        env = make_env(TASK, distractors=1, robot=0, seed=4, render_images=False)
        env.reset(seed=4)
        jitter_start(env, np.random.default_rng([4, i]))
        poses.append((env.data.site_xpos[env.scene.grip_site].copy(), env.world_state().objects["bottle"].pos))
        env.close()
    assert np.linalg.norm(poses[0][0] - poses[1][0]) > 0.005  # the arm starts elsewhere
    np.testing.assert_allclose(poses[0][1], poses[1][1], atol=1e-4)  # the bottle does not


def test_evaluate_arm_records_where_and_when_the_hand_first_closed() -> None:
    from bcz_lib.sim.env import make_env
    from bcz_lib.single_task import TASK, Recipe, evaluate_arm

    def closes_at(step: int):  # noqa: ANN202 - an actor maker: stand still, close from ``step`` on
        def make():  # noqa: ANN202
            seen = []

            def act(obs, feats):  # noqa: ANN001, ANN202
                seen.append(obs)
                return np.r_[np.zeros(6), float(len(seen) > step)]
            return act
        return make

    recipe = Recipe(episodes=1)
    env = make_env(TASK, distractors=1, robot=0, seed=5)
    obs, _ = env.reset(seed=5)
    offset = (obs["ee_pos"] - env.world_state().objects["bottle"].pos) * 100
    env.close()
    (now,) = evaluate_arm(closes_at(0), [5], Recipe(episodes=1))
    assert now["close_step"] == 0 and now["close_offset_cm"] == pytest.approx(offset.tolist(), abs=0.01)
    assert not now["success"] and now["failure"] == "missed"
    (later,) = evaluate_arm(closes_at(4), [5], recipe)
    assert later["close_step"] == 4
    (never,) = evaluate_arm(closes_at(10_000), [5], recipe)
    assert never["close_step"] is None and never["close_offset_cm"] is None


def test_an_all_robots_arm_takes_its_episodes_robots_in_turn_from_all_twelve() -> None:
    from bcz_lib.single_task import Recipe, episode_robot, evaluate_arm, split_arm

    assert split_arm("fixed") == ("fixed", False) and split_arm("random-all-robots") == ("random", True)
    with pytest.raises(ValueError, match="unknown arm 'state-all'; the arms are fixed, random, state, each also "
                                         "with the suffix -all-robots"):
        split_arm("state-all")
    recipe = Recipe(robot=3)
    assert [episode_robot(recipe, False, i) for i in range(3)] == [3, 3, 3]
    assert [episode_robot(recipe, True, i) for i in (0, 1, 11, 12, 25)] == [0, 1, 11, 0, 1]

    def still():  # noqa: ANN202 - an actor maker that never moves
        return lambda obs, feats: np.zeros(7)

    episodes = evaluate_arm(still, [5, 5, 5], Recipe(episodes=3), every_robot=True, images=True)
    assert [e["robot"] for e in episodes] == [0, 1, 2]
    assert [e["robot"] for e in evaluate_arm(still, [5], Recipe(episodes=1))] == [0]


def test_bench_learn_robots_all_runs_the_twelve_variant_arm_beside(capsys) -> None:
    import json

    from bcz_lib.commands import main

    tiny = ["bench", "learn", "--json", "--arms", "state", "--seed", "3", "--demos", "2", "--iterations", "0",
            "--steps", "30", "--episodes", "2", "--heldout", "1", "--threads", "1"]
    assert main(tiny + ["--robots", "all"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert list(result) == ["state", "state-all-robots"]
    assert [e["robot"] for e in result["state"]["per_episode"]] == [0, 0]
    assert [e["robot"] for e in result["state-all-robots"]["per_episode"]] == [0, 1]
    assert result["state-all-robots"]["arm"] == "state-all-robots"
    with pytest.raises(SystemExit, match="unknown arm 'pixel'"):
        main(tiny[:4] + ["pixel"] + tiny[5:])


@pytest.mark.parametrize(("task", "phase"), [("push the eraser across the table", "push"),
                                             ("knock the bottle over", "push"),
                                             ("drag the pepper across the table", "slide"),
                                             ("drag the ceramic bowl in a circle", "circle"),
                                             ("stand the bottle upright", "lower"),
                                             ("wipe the white sponge on the table", "stroke")])
def test_a_contact_expert_resumes_mid_motion_and_the_oracle_solves_its_task(task, phase) -> None:
    import copy

    from bcz_lib.experts import expert_for
    from bcz_lib.oracle import Oracle, resumable

    assert resumable(task)
    env = make_env(task, distractors=1, robot=0, seed=3, render_images=False)
    env.reset(seed=3)
    expert = expert_for(task, "ada", 0)
    expert.reset(env)
    for _ in range(env.max_steps):  # the recording expert drives until it is pushing (sliding)
        env.step(expert.act(env))
        if expert.phase == phase:
            break
    resumed = copy.copy(expert)
    resumed.resume(env)
    assert expert.phase == resumed.phase == phase  # read off the scene, not remembered
    env.close()
    seed = 4 if task == "stand the bottle upright" else 3  # (layout 3 is among the ~6 % the oracle fails there)
    env = make_env(task, distractors=1, robot=0, seed=seed, render_images=False)
    env.reset(seed=seed)
    oracle, ok = Oracle(env), False
    for _ in range(env.max_steps):  # one oracle label per step, closed loop
        label = oracle.label(env)
        *_, info = env.step(np.zeros(7) if label is None else label)
        ok |= info["success"]
        if ok:
            break
    env.close()
    assert ok


def test_the_oracle_opens_a_hand_closed_on_nothing_at_the_grasp_point() -> None:
    """A policy that closed the hand at the grasp point with the object not between the fingers: the oracle's
    label opens it to approach again (a resumed "close" would hold the empty fist still for ever)."""
    from bcz_lib.experts import expert_for
    from bcz_lib.experts.contact_base import EMPTY_CLOSURE, MIN_GRIP_Z, grasp_pose

    task = "drag the pepper across the table"
    env = make_env(task, distractors=1, robot=0, seed=3, render_images=False)
    try:
        env.reset(seed=3)
        name = env.task.objects[0]
        expert = expert_for(task, "ada", 0)
        expert.reset(env)
        obj = env.world_state().objects[name]
        point, _ = grasp_pose(obj)
        point = point + np.r_[expert.grasp_offset, 0.0]
        goal = np.r_[point[:2] + [0.0, 0.12], max(float(point[2]), MIN_GRIP_Z)]  # grip height, beside the pepper
        for _ in range(60):  # a closed hand down there
            env.step(np.r_[np.clip(goal - expert.grip_pos(env), -0.02, 0.02), 0.0, 0.0, 0.0, 1.0])
        assert expert.closure(env) >= EMPTY_CLOSURE and np.linalg.norm(expert.grip_pos(env) - goal) < 0.003
        env.set_object_pose(name, obj.pos + np.r_[expert.grip_pos(env)[:2] - point[:2], 0.0], obj.quat)
        oracle = Oracle(env)
        label = oracle.label(env)
        assert oracle.resumed.grasp_phase == "above" and label[6] == 0.0  # open the hand (was: "close", still, shut)
        phases, done = [], False
        for _ in range(60):  # and from there, closed loop, it grasps again and drags the pepper
            *_, info = env.step(oracle.label(env))
            phases.append(oracle.resumed.grasp_phase)
            if info["success"]:
                done = True
                break
        assert done and "descend" in phases and "close" in phases
    finally:
        env.close()


def test_an_hg_dagger_episode_labels_only_the_take_overs_and_the_driver_sees_every_frame() -> None:
    from bcz_lib.corrective import oracle_episode
    from bcz_lib.single_task import _hg_supervisor

    calls = []

    def still(obs, feats):  # noqa: ANN001, ANN202 - a driver that never moves: the gate must take over
        calls.append(feats)
        return np.zeros(7)

    task = "place the bottle in the ceramic bowl"
    rec = oracle_episode(task, 4, driver=still, supervisor=_hg_supervisor(task, 4))
    assert rec.takeovers >= 1 and 0 < rec.oracle_steps < rec.steps  # it took over and handed back
    assert len(rec.trajectories) <= rec.oracle_steps and len(rec.trajectories) > 0  # only the take-over states
    assert len(calls) == rec.steps  # the driver's memory sees consecutive frames
    with pytest.raises(ValueError, match="needs a driver"):
        oracle_episode(task, 4, supervisor=_hg_supervisor(task, 4))
    from bcz_lib.shared_autonomy import make_supervisor

    for kind in ("expert", "oracle-dagger"):  # one cannot label any state; the other labels the policy's too
        with pytest.raises(ValueError, match="needs the oracle at the clutch"):
            oracle_episode(task, 4, driver=still, supervisor=make_supervisor(kind, task, "ada", 4))


def test_keep_labels_draws_a_round_budget_without_replacement_and_keeps_rows_aligned() -> None:
    from bcz_lib.corrective import Recording
    from bcz_lib.single_task import keep_labels

    def rec(n: int, start: int) -> Recording:
        return Recording(True, n, features=[np.full(3, start + i, np.float32) for i in range(n)],
                         trajectories=[np.full((10, 7), start + i, np.float32) for i in range(n)],
                         masks=[np.ones(10, bool)] * n, grip_positions=[np.full(3, start + i, float) for i in range(n)])

    recs = [rec(5, 0), rec(7, 100)]
    assert keep_labels(recs, 20, np.random.default_rng(0)) is recs  # under budget: untouched
    kept = keep_labels(recs, 4, np.random.default_rng(0))
    assert sum(len(r.trajectories) for r in kept) == 4 and [r.steps for r in kept] == [5, 7]
    for r in kept:
        assert [f[0] for f in r.features] == [t[0, 0] for t in r.trajectories] == [g[0] for g in r.grip_positions]
        assert len(set(f[0] for f in r.features)) == len(r.features)


def test_bench_learn_hg_supervision_counts_take_overs_and_dagger_can_be_held_to_its_labels(capsys, tmp_path) -> None:
    import json

    from bcz_lib.commands import main
    from bcz_lib.single_task import Recipe

    tiny = ["bench", "learn", "--json", "--arms", "state", "--seed", "3", "--demos", "1", "--iterations", "1",
            "--dagger-episodes", "1", "--steps", "30", "--episodes", "1", "--heldout", "1", "--threads", "1"]
    assert main(tiny + ["--supervision", "hg"]) == 0
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["state"]
    (round1,) = r["dagger"]
    assert r["recipe"]["supervision"] == "hg" and round1["beta"] == 0.0
    assert round1["takeovers"] >= 1 and round1["states"] == r["corrective_states"] > 0  # a 30-step policy fails
    hg = tmp_path / "hg.json"
    hg.write_text(json.dumps({"state": r, "command": "bcz bench learn ..."}))
    with pytest.raises(SystemExit, match="applies to --supervision dagger, not hg"):
        main(tiny + ["--supervision", "hg", "--dagger-labels-like", str(hg)])
    with pytest.raises(SystemExit, match=r"differs from this run in its rounds \(1 there, 2 here\)"):
        main([*tiny, "--dagger-labels-like", str(hg), "--iterations", "2"])
    two = tmp_path / "two.json"
    two.write_text(json.dumps({"state": r, "random": r}))
    with pytest.raises(SystemExit, match="holds 2 bench learn arms"):
        main(tiny + ["--dagger-labels-like", str(two)])
    assert main(tiny + ["--dagger-labels-like", str(hg)]) == 0  # DAgger held to the HG arm's labels
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["state"]
    assert d["recipe"]["dagger_labels"] == [round1["states"]] and d["corrective_states"] <= round1["states"]
    with pytest.raises(SystemExit, match="no result .*missing.json"):
        main(tiny + ["--dagger-labels-like", str(tmp_path / "missing.json")])
    with pytest.raises(ValueError, match="unknown supervision 'human'"):
        Recipe(supervision="human")


def test_a_multi_task_pixel_arm_conditions_one_policy_on_a_one_hot_and_reports_each_task(capsys) -> None:
    import json

    from bcz_lib.commands import main
    from bcz_lib.single_task import task_embeddings, task_seed

    tasks = ["knock the bottle over", "push the eraser across the table"]
    emb = task_embeddings(tasks)
    assert emb[tasks[1]].tolist() == [0.0, 1.0] and task_embeddings(tasks[:1])[tasks[0]].tolist() == [1.0]
    assert task_seed(7, 0) == 7 and task_seed(7, 1) != task_seed(7, 2)  # the first task keeps the arm's seed
    tiny = ["bench", "learn", "--json", "--arms", "random", "--seed", "3", "--demos", "1", "--iterations", "1",
            "--dagger-episodes", "1", "--pixel-steps", "2", "--pixel-finetune-steps", "2", "--episodes", "1",
            "--heldout", "0", "--threads", "1", "--supervision", "hg", "--tasks", *tasks]
    assert main(tiny) == 0
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["random"]
    assert r["task"] == tasks and list(r["tasks"]) == tasks and r["episodes"] == 2
    assert r["demos_attempted"] == 2 and r["dagger"][0]["rollouts"] == 2
    assert sorted(e["task"] for e in r["per_episode"]) == sorted(tasks)
    assert r["successes"] == sum(o["successes"] for o in r["tasks"].values())
    with pytest.raises(SystemExit, match="the state arm learns one task"):
        main([*tiny[:4], "state", *tiny[5:]])
    with pytest.raises(SystemExit, match="bcz bench learn: .*pick up the ceramic kettle"):
        main([*tiny[:-2], "pick up the ceramic kettle"])


def test_final_steps_trains_the_evaluated_pixel_policy_afresh_on_the_aggregate(capsys) -> None:
    import json

    from bcz_lib.commands import main
    from bcz_lib.single_task import Recipe

    tiny = ["bench", "learn", "--json", "--arms", "random", "--seed", "3", "--demos", "1", "--iterations", "1",
            "--dagger-episodes", "1", "--pixel-steps", "2", "--pixel-finetune-steps", "2", "--episodes", "1",
            "--heldout", "0", "--threads", "1", "--supervision", "hg"]
    out = {}
    for final in ("0", "3"):
        assert main(tiny + ["--final-steps", final]) == 0
        out[final] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["random"]
    assert out["3"]["recipe"]["final_steps"] == 3 and out["0"]["dagger"] == out["3"]["dagger"]  # the same rounds
    assert out["0"]["final_loss"] != out["3"]["final_loss"]  # ... and another evaluated policy
    from bcz_lib import single_task

    fits = []
    real = single_task._fit

    def spy(arm, data, recipe, seed, init=None):  # noqa: ANN001, ANN202
        fits.append((init is None, recipe.pixel_steps if init is None else recipe.pixel_finetune_steps, len(data[0])))
        return real(arm, data, recipe, seed, init)

    single_task._fit = spy
    try:
        assert main(tiny + ["--final-steps", "3"]) == 0
    finally:
        single_task._fit = real
    capsys.readouterr()
    assert [f[:2] for f in fits] == [(True, 2), (False, 2), (True, 3)]  # demos, the round's fine-tune, afresh
    assert fits[2][2] == fits[1][2] > fits[0][2]  # the fresh fit reads the whole aggregate
    with pytest.raises(SystemExit, match="--final-steps retrains a pixel policy"):
        main([*tiny[:4], "state", *tiny[5:], "--final-steps", "3"])
    with pytest.raises(ValueError, match="final_steps is a number of training steps"):
        Recipe(final_steps=-1)


def test_pixel_inputs_carry_each_states_own_task_one_hot_and_ones_train_as_no_embedding() -> None:
    import torch

    from bcz_lib.corrective import Recording
    from bcz_lib.single_task import _inputs, actor_for, task_embeddings, train_pixel_policy

    def rec(task: str, n: int, value: int) -> Recording:
        return Recording(True, n, task=task, images=[np.full((72, 72, 3), value + i, np.uint8) for i in range(n)],
                         trajectories=[np.full((10, 7), value + i, np.float32) for i in range(n)],
                         masks=[np.arange(10) < value % 10 + i for i in range(n)])

    tasks = ["knock the bottle over", "push the eraser across the table"]
    recs = [rec(tasks[1], 2, 50), rec(tasks[0], 3, 10)]
    images, trajs, masks, z = _inputs(recs, True, task_embeddings(tasks))
    assert z.tolist() == [[0, 1]] * 2 + [[1, 0]] * 3
    assert [int(im[0, 0, 0]) for im in images] == [int(t[0, 0]) for t in trajs] == [50, 51, 10, 11, 12]
    assert [int(m.sum()) for m in masks] == [0, 1, 0, 1, 2]
    fits = [train_pixel_policy(images, trajs, masks, embeddings=e, steps=3, width=4, seed=0)
            for e in (None, np.ones((5, 1), np.float32))]
    for a, b in zip(fits[0].policy.state_dict().values(), fits[1].policy.state_dict().values()):
        assert torch.equal(a, b)  # a column of ones is the single-task policy exactly: old results reproduce

    class Fake:
        def __init__(self) -> None:
            self.seen = []

        def predict(self, images, z):  # noqa: ANN001, ANN202
            self.seen.append(np.asarray(z).tolist())
            return np.zeros((1, 10, 7), np.float32)

    fake = Fake()
    actor_for("random", fake, 1, task_embeddings(tasks)[tasks[1]])()({"image": images[0]}, None)
    assert fake.seen == [[[0.0, 1.0]]]


def test_hg_hold_keeps_the_oracle_at_the_clutch_longer_and_only_for_hg() -> None:
    from bcz_lib.gate import ORACLE_RULE, should_hand_back
    from bcz_lib.reproduce_dagger import EQUAL_HOLD, _equal_data_argv
    from bcz_lib.single_task import Recipe, hg_rule

    assert hg_rule() is ORACLE_RULE and hg_rule(40).hand_back_after == 40 and hg_rule(40).max_control == 60
    assert hg_rule(90).max_control == 90 and hg_rule(40).max_angle_deg == ORACLE_RULE.max_angle_deg
    assert hg_rule(5).hand_back_after == ORACLE_RULE.hand_back_after  # at least: never below the rule's own
    # 20 steps in, a sub-goal reached: the oracle's rule hands back, a 40-step hold does not (until 40)
    assert should_hand_back(20, "approach", "descend", ORACLE_RULE)
    assert not should_hand_back(20, "approach", "descend", hg_rule(40))
    assert should_hand_back(40, "approach", "descend", hg_rule(40))
    assert Recipe(supervision="hg", hg_hold=40).hg_hold == 40
    for bad in ({"hg_hold": 40}, {"supervision": "hg", "hg_hold": -1}):
        with pytest.raises(ValueError, match="hg_hold"):
            Recipe(**bad)
    argv = _equal_data_argv("1task", "hgdagger-hold40")
    assert argv[argv.index("--hg-hold") + 1] == str(EQUAL_HOLD) and "hg" in argv
