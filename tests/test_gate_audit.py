"""The gate audit of chapter 5: shadow episodes, rules replayed over them, false alarms and misses."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bcz_lib.gate import GatingRule, Situation  # noqa: E402
from bcz_lib.gate_audit import ShadowEpisode, rule_report, shadow_episode, shadow_fires  # noqa: E402

TASK = "place the bottle in the ceramic bowl"


def _step(moved: float) -> Situation:  # the plan moves 1 cm along x; the policy the same way
    return Situation(policy_move=np.array([0.01, 0, 0]), expert_move=np.array([0.01, 0, 0]), moved=moved)


def test_shadow_fires_restart_judging_after_each_fire() -> None:
    stalled = [_step(0.0)] * 9
    rule = GatingRule(patience=4)
    assert shadow_fires(stalled, rule) == [(3, "stalled"), (7, "stalled")]
    assert shadow_fires([_step(0.01)] * 9, rule) == []
    assert shadow_fires(stalled[:3] + [_step(0.01)] + stalled[:3], rule) == []  # never 4 wrong steps in a row


def test_rule_report_counts_false_alarms_on_good_drivers_and_misses_on_failures() -> None:
    quiet, noisy = [_step(0.01)] * 6, [_step(0.0)] * 6
    episodes = [ShadowEpisode(TASK, 0, "oracle", True, 6, {"oracle": quiet}),
                ShadowEpisode(TASK, 1, "oracle", True, 6, {"oracle": noisy}),
                ShadowEpisode(TASK, 2, "oracle", False, 6, {"oracle": noisy}),  # a failure: not a false alarm
                ShadowEpisode(TASK, 3, "policy", False, 6, {"oracle": quiet}),  # missed
                ShadowEpisode(TASK, 4, "policy", False, 6, {"oracle": noisy}),  # caught at step 3
                ShadowEpisode(TASK, 5, "policy", True, 6, {"oracle": noisy})]
    report = rule_report(episodes, {"r": ("oracle", GatingRule(patience=4))})["r"]
    assert report["oracle"]["false_alarm"]["count"] == 1 and report["oracle"]["false_alarm"]["of"] == 2
    assert report["policy"]["miss"]["count"] == 1 and report["policy"]["miss"]["of"] == 2
    assert report["policy"]["fired_in_successes"]["count"] == 1
    assert report["policy"]["first_fire_step_in_failures"] == 3.0
    assert report["oracle"]["reasons"] == {"stalled": 2} and "operator" not in report


def test_an_oracle_judged_gate_is_quiet_on_the_oracle_and_the_raw_command_gate_is_not() -> None:
    ep = shadow_episode(TASK, 11, "oracle", noise=0.0)
    assert ep.success and len(ep.streams["oracle"]) == len(ep.streams["expert"]) == ep.steps
    assert shadow_fires(ep.streams["oracle"], GatingRule()) == []  # judged against its own labels: nothing to fault
    s = ep.streams["oracle"][5]
    np.testing.assert_allclose(s.policy_move, s.expert_move, atol=1e-6)  # the driver executed the plan exactly


def test_the_audit_refuses_tasks_the_oracle_cannot_label(monkeypatch) -> None:
    from bcz_lib.commands import main
    from bcz_lib.experts.wiping import WipeExpert
    from bcz_lib.oracle import OraclePlanner

    monkeypatch.setattr(WipeExpert, "can_resume", False)  # every skill resumes now: pretend one does not
    with pytest.raises(NotImplementedError, match="cannot plan 'wipe the white sponge on the table' yet: its wipe expert"):
        OraclePlanner("wipe the white sponge on the table")
    with pytest.raises(SystemExit, match="the oracle cannot label 'wipe the white sponge on the table' \\(wipe\\)"):
        main(["bench", "gate", "--tasks", "wipe the white sponge on the table"])
    with pytest.raises(SystemExit, match="checkpoint runs/none/policy.safetensors does not exist"):
        main(["bench", "gate", "--episodes", "1", "--checkpoint", "runs/none/policy.safetensors"])


def test_a_takeover_keeps_the_oracle_planner_and_the_episodes_plan() -> None:
    """The oracle planner is built once per episode: a take-over mid-episode must not re-plan the push."""
    from bcz_lib.oracle import OraclePlanner
    from bcz_lib.sim.env import make_env
    from bcz_lib.supervisor import Supervisor

    task = "push the eraser across the table"
    env = make_env(task, distractors=0, seed=3, render_images=False)
    try:
        obs, _ = env.reset(seed=3)
        sup = Supervisor(task, seed=3, expert_factory=OraclePlanner, gate=lambda recent: len(recent) >= 3)
        sup.reset(env)
        planner = sup.expert
        goal, direction = planner.oracle.expert.goal.copy(), planner.oracle.expert.direction.copy()
        push = np.array([0.0, 0.03, 0.0, 0.0, 0.0, 0.0, 0.0])  # the "policy" slides the arm sideways
        held = []
        for _ in range(8):
            action, intervening = sup.step(env, obs, lambda o: push)
            held.append(intervening)
            obs, *_ = env.step(action)
        assert held[:2] == [False, False] and held[2] and len(sup.takeovers) == 1
        assert sup.expert is planner  # the same planner, not a fresh one reset at the take-over
        np.testing.assert_array_equal(planner.oracle.expert.goal, goal)
        np.testing.assert_array_equal(planner.oracle.expert.direction, direction)
    finally:
        env.close()


def test_saved_shadow_episodes_replay_to_the_same_report(tmp_path) -> None:
    from bcz_lib.commands import main
    from bcz_lib.gate_audit import load_shadow_episodes, save_shadow_episodes

    rough = [Situation(policy_move=np.array([0.0, 0.01, 0]), expert_move=np.array([0.01, 0, 0]), moved=0.0,
                       policy_grip=0.2, expert_grip=0.9, phase="descend")] * 5
    episodes = [ShadowEpisode(TASK, 0, "oracle", True, 6, {"oracle": [_step(0.01)] * 6, "expert": rough[:2]}),
                ShadowEpisode(TASK, 1, "policy", False, 5, {"oracle": rough, "expert": [_step(float("nan"))]})]
    path = str(tmp_path / "streams.npz")
    save_shadow_episodes(path, episodes, {"tasks": [TASK], "episodes_per_task": 1, "checkpoint": "x"})
    again, meta = load_shadow_episodes(path)
    assert meta == {"tasks": [TASK], "episodes_per_task": 1, "checkpoint": "x"}
    assert [(e.task, e.seed, e.driver, e.success, e.steps) for e in again] == \
        [(e.task, e.seed, e.driver, e.success, e.steps) for e in episodes]
    s = again[1].streams["oracle"][2]
    np.testing.assert_array_equal(s.policy_move, [0.0, 0.01, 0])
    assert (s.policy_grip, s.expert_grip, s.phase) == (0.2, 0.9, "descend") and np.isnan(again[1].streams["expert"][0].moved)
    same = json.dumps(rule_report(episodes), sort_keys=True)  # as text: a rate of 0 of 0 is NaN
    assert json.dumps(rule_report(again), sort_keys=True) == same
    out = tmp_path / "report.json"
    main(["bench", "gate", "--replay", path, "--out", str(out)])
    result = json.loads(out.read_text())
    assert json.dumps(result["rules"], sort_keys=True) == same and result["replayed"] == path and out.is_file()
    with pytest.raises(SystemExit, match="no shadow episodes at .*--save-episodes"):
        main(["bench", "gate", "--replay", str(tmp_path / "none.npz")])
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(SystemExit, match="is not a file of shadow episodes"):
        main(["bench", "gate", "--replay", str(tmp_path / "bad.npz")])


def test_no_progress_fires_once_the_plan_sits_in_one_phase_too_long() -> None:
    from bcz_lib.gate import intervention_reason, phase_steps

    def at(phase: str) -> Situation:  # on course and moving: no step fault at all
        return Situation(policy_move=np.array([0.01, 0, 0]), expert_move=np.array([0.01, 0, 0]), moved=0.01,
                         phase=phase)

    rule = GatingRule(max_phase_steps=5, patience=100)
    stream = [at("approach")] * 5 + [at("lift")] * 6
    assert phase_steps(stream) == 6 and phase_steps([]) == 0
    assert intervention_reason(stream[:5], rule) is None  # 5 steps in approach: not more than 5
    assert intervention_reason(stream[:-1], rule) is None  # the phase changed: counting starts again
    assert intervention_reason(stream, rule) == "no-progress"
    assert intervention_reason(stream, GatingRule(patience=100)) is None  # off by default
    assert shadow_fires([at("approach")] * 13, rule) == [(5, "no-progress"), (11, "no-progress")]
    with pytest.raises(ValueError, match="max_phase_steps must be >= 0"):
        GatingRule(max_phase_steps=-1)
