"""Auditing a gate: false alarms on drivers that do not fail, misses on a policy that does (chapter 5; §4).

HG-DAgger's data is only as good as the moments its supervisor picks. A gate that
fires on an expert-quality driver wastes the person's time and labels states the
policy already handles; one that stays silent while a policy fails records no
correction at all. :func:`audit_gate` measures both in *shadow mode*: a driver
drives whole episodes while :class:`~bcz_lib.supervisor.Supervisor` watchers
record every step's :class:`~bcz_lib.gate.Situation` without ever taking over
(:meth:`~bcz_lib.supervisor.Supervisor.watch`). Each gating rule is then replayed
over the recorded situations (:func:`shadow_fires`), so every rule is judged on
the very same episodes.

Drivers (:data:`DRIVERS`):

* ``oracle``: the oracle's label of the current state plus N(0, :data:`ORACLE_NOISE`)
  on each translation axis, noise the expert shrugs off (chapter 3): an
  expert-quality policy. A rule that fires in one of its successful episodes
  raised a false alarm.
* ``operator``: chapter 2's recording expert, one of the 7 operator styles in turn
  (raw 10 Hz commands, path noise, pauses): the expert's own demonstrations.
* ``policy``: a trained checkpoint, executing step 0 of its trajectory. Its
  failures are what a gate must catch; a failure in which a rule never fired is
  that rule's miss.

Plans (:data:`PLANS`), what the driver is judged against: ``oracle``, the
oracle's App. C label of the current state (:class:`~bcz_lib.oracle.OraclePlanner`,
the label a policy learns to predict); ``expert``, the recording expert's own next
raw command (chapter 5's first gate).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bcz_lib.gate import DEFAULT_RULE, ORACLE_RULE, GatingRule, Situation, intervention_reason
from bcz_lib.stats import wilson_interval

ORACLE_NOISE = 0.006  # metres per axis and step: the oracle driven with it succeeds as often as without (chapter 3)
DRIVERS = ("oracle", "operator", "policy")
PLANS = ("oracle", "expert")
RULES: dict[str, tuple[str, GatingRule]] = {  # name: (what the driver is judged against, the thresholds)
    "oracle": ("oracle", GatingRule()),  # chapter 5's thresholds, judged against the oracle's label
    "oracle-strict": ("oracle", GatingRule(max_angle_deg=45.0, patience=3)),
    "oracle-lenient": ("oracle", GatingRule(max_angle_deg=90.0, patience=8)),
    "oracle-progress": ("oracle", ORACLE_RULE),  # the shipped rule: lenient per step, plus no progress (d)
    "expert": ("expert", DEFAULT_RULE),  # chapter 5's first gate: the recording expert's raw command
}


def _never(recent: Sequence[Situation]) -> bool:  # a watcher's gate: record, never take over
    return False


def shadow_fires(stream: Sequence[Situation], rule: GatingRule) -> list[tuple[int, str]]:
    """``(step, reason)`` of each moment ``rule`` would take over, replayed over one episode's situations.

    Shadow mode: the driver drove on after every such moment, so after a fire the rule
    starts judging afresh (no hand-back to wait for).
    """
    fires, recent = [], []
    for t, s in enumerate(stream):
        recent.append(s)
        reason = intervention_reason(recent, rule)
        if reason is not None:
            fires.append((t, reason))
            recent = []
    return fires


@dataclass
class ShadowEpisode:
    """One driven episode and what each plan's watcher saw at every step."""

    task: str
    seed: int
    driver: str
    success: bool
    steps: int
    streams: dict[str, list[Situation]]


def _driver(kind: str, env: Any, index: int, seed: int, policy: Any, embedding: np.ndarray | None,
            noise: float = ORACLE_NOISE) -> Any:
    """``obs -> action`` of one episode's driver (see the module docstring)."""
    from bcz_lib.experts import expert_for
    from bcz_lib.operators import OPERATORS
    from bcz_lib.oracle import Oracle

    if kind == "oracle":
        oracle, rng = Oracle(env), np.random.default_rng([seed, index])

        def noisy(obs: dict) -> np.ndarray:
            label = oracle.label(env)
            action = np.zeros(7) if label is None else label.astype(np.float64)
            action[:3] += rng.normal(0.0, noise, 3)
            return action
        return noisy
    if kind == "operator":
        expert = expert_for(env.task, OPERATORS[index % len(OPERATORS)].name, seed)
        expert.reset(env)
        return lambda obs: expert.act(env)
    if kind == "policy":
        if policy is None or embedding is None:
            raise ValueError("the policy driver needs a checkpoint: pass policy= and embedding=")
        model = getattr(policy, "policy", policy)
        return lambda obs: model.act(obs["image"], embedding)
    raise ValueError(f"unknown driver {kind!r}; the drivers are {', '.join(DRIVERS)}")


def shadow_episode(task: str, seed: int, driver: str, *, index: int = 0, policy: Any = None,
                   embedding: np.ndarray | None = None, robot: int = 0, distractors: int | str = 1,
                   camera: Any = None, noise: float = ORACLE_NOISE) -> ShadowEpisode:
    """Drive one episode with ``driver`` while a watcher per plan records its situations (never taking over).

    ``index`` picks the operator style (``operator``) and seeds the noise (``oracle``, std ``noise``).
    """
    from bcz_lib.experts import expert_for
    from bcz_lib.oracle import OraclePlanner
    from bcz_lib.sim.env import make_env
    from bcz_lib.supervisor import Supervisor

    factories = {"oracle": OraclePlanner, "expert": expert_for}
    env = make_env(task, distractors=distractors, robot=robot, seed=seed, render_images=driver == "policy",
                   camera=camera)
    try:
        obs, _ = env.reset(seed=seed)
        watchers = {plan: Supervisor(task, seed=seed, expert_factory=factories[plan], gate=_never) for plan in PLANS}
        for w in watchers.values():
            w.reset(env)
        drive = _driver(driver, env, index, seed, policy, embedding, noise)
        streams: dict[str, list[Situation]] = {plan: [] for plan in PLANS}
        success, steps = False, 0
        for steps in range(1, env.max_steps + 1):
            action = np.asarray(drive(obs), np.float64)
            for plan, w in watchers.items():
                w.watch(env, action)
                streams[plan].append(w.recent[-1])
            obs, _, term, trunc, info = env.step(action)
            success |= bool(info["success"])
            if term or trunc:
                break
    finally:
        env.close()
    return ShadowEpisode(str(env.task.sentence), seed, driver, success, steps, streams)


def rule_report(episodes: Sequence[ShadowEpisode], rules: dict[str, tuple[str, GatingRule]] = RULES) -> dict:
    """Per rule and driver: how often it fired, its false-alarm rate (``oracle`` and ``operator`` drivers:
    successful episodes in which it fired at least once) and its miss rate (``policy``: failed episodes in
    which it never fired), each with its Wilson interval and counts."""
    report: dict[str, dict] = {}
    for name, (plan, rule) in rules.items():
        per_driver = {}
        for driver in DRIVERS:
            eps = [e for e in episodes if e.driver == driver]
            if not eps:
                continue
            fires = [shadow_fires(e.streams[plan], rule) for e in eps]
            cell: dict[str, Any] = {"episodes": len(eps), "successes": sum(e.success for e in eps),
                                    "takeovers_per_episode": round(sum(map(len, fires)) / len(eps), 3),
                                    "reasons": _reasons(fires)}
            good = [f for e, f in zip(eps, fires) if e.success]
            bad = [f for e, f in zip(eps, fires) if not e.success]
            if driver != "policy":
                k = sum(bool(f) for f in good)
                cell["false_alarm"] = _rate(k, len(good))
            else:
                k = sum(not f for f in bad)
                cell["miss"] = _rate(k, len(bad))
                cell["fired_in_successes"] = _rate(sum(bool(f) for f in good), len(good))
                first = [f[0][0] for f in bad if f]
                cell["first_fire_step_in_failures"] = float(np.median(first)) if first else None
            per_driver[driver] = cell
        report[name] = {"plan": plan, "rule": {k: v for k, v in vars(rule).items()}, **per_driver}
    return report


def _rate(k: int, n: int) -> dict:
    lo, hi = wilson_interval(k, n) if n else (float("nan"), float("nan"))
    return {"count": k, "of": n, "rate": k / n if n else float("nan"), "wilson_low": lo, "wilson_high": hi}


def _reasons(fires: Sequence[list[tuple[int, str]]]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for f in fires:
        for _, reason in f:
            counts[reason] = counts.get(reason, 0) + 1
    return dict(sorted(counts.items()))


_VECTORS = ("policy_move", "expert_move")
_SCALARS = ("policy_grip", "expert_grip", "moved")
_FLAGS = ("dropped", "out_of_reach")


def save_shadow_episodes(path: str, episodes: Sequence[ShadowEpisode], meta: dict | None = None) -> None:
    """Write shadow episodes to one ``.npz`` (every plan's situations, flattened), so that a new rule can be
    scored on them later without driving a single episode again (:func:`load_shadow_episodes`); ``meta``
    (JSON-able: the command's settings) travels with them."""
    import json
    from pathlib import Path

    streams = [(i, plan, e.streams[plan]) for i, e in enumerate(episodes) for plan in sorted(e.streams)]
    flat = [s for _, _, st in streams for s in st]
    arrays: dict[str, np.ndarray] = {
        "task": np.array([e.task for e in episodes]), "seed": np.array([e.seed for e in episodes], np.int64),
        "driver": np.array([e.driver for e in episodes]), "success": np.array([e.success for e in episodes]),
        "steps": np.array([e.steps for e in episodes], np.int64),
        "stream_episode": np.array([i for i, _, _ in streams], np.int64),
        "stream_plan": np.array([plan for _, plan, _ in streams]),
        "stream_length": np.array([len(st) for _, _, st in streams], np.int64),
        "phase": np.array([s.phase for s in flat] or [""])[:len(flat)], "meta": np.array(json.dumps(meta or {}))}
    for name in _VECTORS:
        arrays[name] = np.array([getattr(s, name) for s in flat], np.float64).reshape(-1, 3)
    for name in _SCALARS:
        arrays[name] = np.array([getattr(s, name) for s in flat], np.float64)
    for name in _FLAGS:
        arrays[name] = np.array([getattr(s, name) for s in flat], bool)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    tmp = f"{path}.part.npz"
    np.savez_compressed(tmp, **arrays)
    Path(tmp).replace(path)


def load_shadow_episodes(path: str) -> tuple[list[ShadowEpisode], dict]:
    """The shadow episodes :func:`save_shadow_episodes` wrote and their ``meta`` (a clear error for a missing
    or corrupt file)."""
    import json
    from pathlib import Path

    if not Path(path).is_file():
        raise FileNotFoundError(f"no shadow episodes at {path}: write them with `bcz bench gate --save-episodes {path}`")
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
        episodes = [ShadowEpisode(str(t), int(sd), str(d), bool(ok), int(n), {})
                    for t, sd, d, ok, n in zip(a["task"], a["seed"], a["driver"], a["success"], a["steps"])]
        start = 0
        for ep, plan, length in zip(a["stream_episode"], a["stream_plan"], a["stream_length"]):
            rows = range(start, start + int(length))
            episodes[int(ep)].streams[str(plan)] = [
                Situation(policy_move=a["policy_move"][i].copy(), expert_move=a["expert_move"][i].copy(),
                          policy_grip=float(a["policy_grip"][i]), expert_grip=float(a["expert_grip"][i]),
                          moved=float(a["moved"][i]), dropped=bool(a["dropped"][i]),
                          out_of_reach=bool(a["out_of_reach"][i]), phase=str(a["phase"][i])) for i in rows]
            start += int(length)
        meta = json.loads(str(a["meta"]))
    except (KeyError, ValueError, IndexError, OSError) as err:
        raise ValueError(f"{path} is not a file of shadow episodes ({err}); write it again with "
                         "`bcz bench gate --save-episodes`") from None
    return episodes, meta


def audit_gate(tasks: Sequence[str], episodes: int, *, policy_path: str | None = None, seed: int = 0,
               distractors: int | str = 1, progress: bool = True) -> tuple[dict, list[ShadowEpisode]]:
    """``episodes`` shadow episodes per task and driver (the ``policy`` driver only with ``policy_path``),
    robots in turn; :func:`rule_report` of them and the episodes themselves."""
    from tqdm.auto import tqdm

    from bcz_lib.conditioning import embedding_table, infer_conditioning
    from bcz_lib.sim.render import Camera
    from bcz_lib.sim.variation import N_ROBOTS

    drivers = [d for d in DRIVERS if d != "policy" or policy_path]
    policy, embeddings = None, {}
    if policy_path:
        from bcz_lib.policy import load_policy

        policy = load_policy(policy_path)
        table = embedding_table(list(tasks), infer_conditioning(policy.config, policy.extra))
        embeddings = dict(zip(tasks, np.asarray(table, np.float32)))
    rng = np.random.default_rng(seed)
    jobs = [(task, driver, i, int(rng.integers(2**31 - 1))) for task in tasks for driver in drivers
            for i in range(episodes)]
    camera = Camera() if policy_path else None
    try:
        done = [shadow_episode(task, s, driver, index=i, policy=policy, embedding=embeddings.get(task),
                               robot=i % N_ROBOTS, distractors=distractors, camera=camera)
                for task, driver, i, s in tqdm(jobs, desc="gate audit", disable=not progress)]
    finally:
        if camera is not None:
            camera.close()
    return rule_report(done), done


__all__ = ["DRIVERS", "ORACLE_NOISE", "PLANS", "RULES", "ShadowEpisode", "audit_gate", "load_shadow_episodes",
           "rule_report", "save_shadow_episodes", "shadow_episode", "shadow_fires"]
