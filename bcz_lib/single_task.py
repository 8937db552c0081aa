"""App. B's single-task check, end to end: collect, train, evaluate (chapter 4; ``bcz bench learn``).

The paper checked its learner in simulation on one task, "place the bottle in
the ceramic bowl": 97.2 % with 37 demonstrations in a fixed scene, 56 % with 40
over random layouts. This module runs that protocol on the book's simulator,
robot variant 0 and one distractor, from nothing:

1. **Demonstrations** (:func:`bcz_lib.corrective.oracle_episode`): ``demos``
   episodes on layouts drawn from ``seed``, driven by the oracle with DART noise
   (a fresh scale per episode, uniform in 0..``noise``), every state labelled by
   the oracle. Failed demonstrations are dropped, as in the paper's collection.
2. **DAgger iterations**: ``iterations`` rounds of ``dagger_episodes`` episodes in
   which the latest policy drives (the oracle takes a ``beta`` share of the
   steps); every visited state before the object is lost is labelled by the
   oracle and aggregated; the policy is retrained from scratch on the aggregate.
   The states they add are the ``corrective_states`` of the result.
3. **Evaluation**: ``episodes`` fresh layouts from a generator disjoint from the
   training ones, the policy alone; success with its Wilson interval.

The arm built so far is ``state`` (the perception-free policy of
:mod:`bcz_lib.state_policy`); the pixel arms ``fixed`` and ``random`` of the
issue are still to come (chapter 4 says so).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
from tqdm.auto import tqdm

from bcz_lib.corrective import Recording, oracle_episode
from bcz_lib.evaluate import wilson_interval
from bcz_lib.state_policy import StatePolicy, state_features, train_state_policy

TASK = "place the bottle in the ceramic bowl"
EVAL_STREAM = 99_999  # evaluation layouts come from this generator, never from a training seed's


@dataclass
class Recipe:
    """Everything that sets an arm's result besides the seed (recorded in the result)."""

    demos: int = 40
    noise: float = 0.01  # DART: per-episode std of the executed translation noise is uniform in 0..noise, metres
    iterations: int = 4  # DAgger rounds after the demonstrations
    dagger_episodes: int = 20
    beta: float = 0.5  # share of DAgger steps the oracle drives
    steps: int = 4000  # training steps per fit (batch 256)
    episodes: int = 50  # evaluation episodes
    robot: int = 0
    distractors: int = 1


def layout_seeds(seed: int, n: int) -> list[int]:
    """``n`` episode seeds drawn from ``seed`` (training layouts)."""
    rng = np.random.default_rng(seed)
    return [int(rng.integers(2**31 - 1)) for _ in range(n)]


def evaluation_seeds(n: int, seed: int = EVAL_STREAM) -> list[int]:
    """``n`` evaluation layouts, from a stream no training seed is drawn from."""
    return layout_seeds(seed + 1_000_003, n)


def _stack(recs: list[Recording]) -> tuple[np.ndarray, np.ndarray]:
    feats = [f for r in recs for f in r.features]
    labels = [t[0] for r in recs for t in r.trajectories]
    return np.array(feats, np.float32), np.array(labels, np.float32)


def evaluate_state_policy(policy: StatePolicy, seeds: list[int], recipe: Recipe, task: str = TASK,
                          progress: bool = True) -> list[bool]:
    """Closed-loop success of ``policy`` on each layout of ``seeds`` (the policy alone drives)."""
    from bcz_lib.sim.env import make_env

    wins = []
    for s in tqdm(seeds, desc="evaluate", disable=not progress, leave=False):
        env = make_env(task, distractors=recipe.distractors, robot=recipe.robot, seed=s, render_images=False)
        try:
            env.reset(seed=s)
            ok = False
            for _ in range(env.max_steps):
                _, _, term, trunc, info = env.step(policy.act(state_features(env)))
                ok |= bool(info["success"])
                if term or trunc:
                    break
        finally:
            env.close()
        wins.append(ok)
    return wins


def run_state_arm(seed: int, recipe: Recipe = Recipe(), task: str = TASK, progress: bool = True) -> dict:
    """The ``state`` arm of ``bcz bench learn`` (see the module docstring); a JSON-able result."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    demos = []
    for s in tqdm(layout_seeds(seed, recipe.demos), desc="demonstrations", disable=not progress, leave=False):
        rec = oracle_episode(task, s, robot=recipe.robot, distractors=recipe.distractors,
                             noise=recipe.noise * float(rng.random()), rng=rng)
        if rec.success:
            demos.append(rec)
    x, y = _stack(demos)
    demo_states = len(x)
    fit = train_state_policy(x, y, steps=recipe.steps, seed=seed)
    history = []
    dagger_seeds = layout_seeds(seed + 1, recipe.iterations * recipe.dagger_episodes)
    aggregated: list[Recording] = list(demos)
    for it in range(recipe.iterations):
        policy = fit.policy
        batch = dagger_seeds[it * recipe.dagger_episodes:(it + 1) * recipe.dagger_episodes]
        recs = [oracle_episode(task, s, robot=recipe.robot, distractors=recipe.distractors,
                               driver=lambda obs, f: policy.act(f), beta=recipe.beta, rng=rng)
                for s in tqdm(batch, desc=f"DAgger {it + 1}/{recipe.iterations}", disable=not progress, leave=False)]
        aggregated += recs
        history.append({"iteration": it + 1, "states": sum(len(r.features) for r in recs),
                        "rollout_success": sum(r.success for r in recs), "rollouts": len(recs)})
        x, y = _stack(aggregated)
        fit = train_state_policy(x, y, steps=recipe.steps, seed=seed + it + 1)
    train_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    wins = evaluate_state_policy(fit.policy, evaluation_seeds(recipe.episodes), recipe, task, progress)
    k = int(sum(wins))
    lo, hi = wilson_interval(k, len(wins))
    return {"success": k / len(wins), "successes": k, "episodes": len(wins), "wilson_low": lo, "wilson_high": hi,
            "demos": len(demos), "demos_attempted": recipe.demos, "demo_states": demo_states,
            "corrective_states": len(x) - demo_states, "final_loss": fit.final_loss, "dagger": history,
            "train_s": round(train_s, 1), "eval_s": round(time.perf_counter() - t1, 1),
            "recipe": asdict(recipe), "seed": seed, "task": task}


__all__ = ["EVAL_STREAM", "Recipe", "TASK", "evaluate_state_policy", "evaluation_seeds", "layout_seeds",
           "run_state_arm"]
