"""App. B's single-task check, end to end: collect, train, evaluate (chapter 4; ``bcz bench learn``).

The paper checked its learner in simulation on one task, "place the bottle in
the ceramic bowl": 97.2 % with 37 demonstrations in a fixed scene, 56 % with 40
over random layouts. This module runs that protocol on the book's simulator,
robot variant 0 and one distractor, from nothing, in three arms:

* ``state``: the perception-free policy of :mod:`bcz_lib.state_policy`, random layouts;
* ``random``: the book's FiLM ResNet-18 on camera images, random layouts;
* ``fixed``: the same on one layout (App. B's fixed scene).

App. B's simulation had one robot; the book's has 12 variants (camera pose,
colours, lighting: :mod:`bcz_lib.sim.variation`). An arm's name with the suffix
``-all-robots`` (``fixed-all-robots``, ...) is the same arm with the episodes'
robots taken in turn from all 12 (:func:`episode_robot`): the 12-variant version.

Each arm:

1. **Demonstrations** (:func:`bcz_lib.corrective.oracle_episode`): ``demos``
   episodes driven by the oracle with DART noise (a fresh scale per episode,
   uniform in 0..``noise``), every state labelled by the oracle. Failed
   demonstrations are dropped, as in the paper's collection.
2. **DAgger rounds**: ``iterations`` rounds of ``dagger_episodes`` episodes in
   which the latest policy drives and the oracle takes a share ``beta`` of the
   steps, shrinking by ``beta_decay`` each round; every visited state before the
   object is lost is labelled by the oracle and aggregated (at most
   ``dagger_labels[k]`` in round k, drawn uniformly, when that is set), and the policy
   is refitted. The states they add are the ``corrective_states`` of the result:
   the labels the supervisor was asked for. With ``supervision="hg"`` the rounds
   are HG-DAgger's instead (chapter 5): the policy drives, the oracle's gate
   (:func:`bcz_lib.shared_autonomy.make_supervisor`, ``"oracle"``) takes over when
   it is about to fail, and only the take-over states are labelled.
   With ``final_steps`` the evaluated pixel policy is then trained from scratch on
   the whole aggregate (the paper's ablation trains each dataset's model afresh, App. K)
   rather than being the last round's fine-tune.
3. **Evaluation**: ``episodes`` layouts the training never saw (random arms) or
   the fixed layout from a jittered arm start (fixed arm), the policy alone
   driving; success with its Wilson interval and how the failures failed.

A pixel policy drives (in DAgger and in evaluation) through a temporal ensemble
(:mod:`bcz_lib.temporal_ensemble`): each executed action is the mean of what the
last ``ensemble`` predicted trajectories say about that step; ``ensemble=1`` is
the paper's rule, the predicted step 0 alone. :func:`evaluate_saved` re-evaluates
a policy saved by ``bench learn --save`` under another rule.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from bcz_lib.corrective import LOST_TILT, Recording, oracle_episode
from bcz_lib.evaluate import executed_action, wilson_interval
from bcz_lib.modes import IMAGE_SIZE, RENDER_SIZE
from bcz_lib.sim.variation import CAMERA_FOVY, N_ROBOTS
from bcz_lib.state_policy import state_features, train_state_policy
from bcz_lib.temporal_ensemble import TemporalEnsemble

TASK = "place the bottle in the ceramic bowl"
SUPERVISION = ("dagger", "hg")  # who labels what in the rounds after the demonstrations (Recipe.supervision)
EVAL_STREAM = 99_999  # evaluation layouts come from this generator, never from a training seed's
HELDOUT_STREAM = 77_777  # held-out demonstrations (offline error) come from this one


@dataclass
class Recipe:
    """Everything that sets an arm's result besides the seed (recorded in the result)."""

    demos: int = 40
    noise: float = 0.01  # DART: per-episode std of the executed translation noise is uniform in 0..noise, metres
    iterations: int = 6  # DAgger rounds after the demonstrations (state arm, seed 1: 4 rounds 44/50, 6 rounds 47/50)
    dagger_episodes: int = 20
    beta: float = 0.5  # share of DAgger steps the oracle drives in the first round
    beta_decay: float = 0.5  # ... multiplied by this every round: the policy drives more and more alone, so the
    # oracle labels the policy's own mistakes (fixed arm, seed 271828: 45/50 against 41/50 with 1.0)
    steps: int = 4000  # state policy: training steps per fit (batch 256)
    pixel_steps: int = 4000  # pixel policy: training steps on the demonstrations (batch 32)
    pixel_finetune_steps: int = 1500  # pixel policy: fine-tuning steps after each DAgger round
    width: int = 16  # pixel policy: channels of the first ResNet stage
    ensemble: int = 10  # pixel policy: predicted trajectories averaged per executed step (1: step 0 alone, the paper's)
    episodes: int = 50  # evaluation episodes
    heldout: int = 20  # noise-free oracle demonstrations on unseen layouts, for the held-out step-0 error
    robot: int = 0
    distractors: int = 1
    camera_fovy: float = CAMERA_FOVY  # the head camera's field of view, degrees (narrower: more pixels on the table)
    loss_weights: tuple[float, float, float] = (100.0, 10.0, 0.5)  # pixel policy: xyz, axis-angle, gripper (App. D)
    supervision: str = "dagger"  # the rounds: "dagger" (beta-mixture, every state labelled) or "hg" (HG-DAgger)
    dagger_labels: tuple[int, ...] = ()  # dagger: at most this many labelled states kept in each round (equal-label arms)
    final_steps: int = 0  # pixel policy: after the rounds, train afresh on the aggregate this long (0: keep the last)
    hg_hold: int = 0  # hg: a take-over lasts at least this many steps before the gate hands back (0: the rule's 10)

    def __post_init__(self) -> None:
        if self.supervision not in SUPERVISION:
            raise ValueError(f"unknown supervision {self.supervision!r}; the rounds are {', '.join(SUPERVISION)}")
        if self.final_steps < 0:
            raise ValueError(f"final_steps is a number of training steps >= 0 (0: none), got {self.final_steps}")
        if self.hg_hold < 0 or (self.hg_hold and self.supervision != "hg"):
            raise ValueError(f"hg_hold is the least number of steps an HG-DAgger take-over lasts (>= 1, with "
                             f"supervision 'hg'; 0: the gate's rule), got {self.hg_hold} with {self.supervision!r}")
        self.dagger_labels = tuple(int(n) for n in self.dagger_labels)
        if self.dagger_labels and (self.supervision != "dagger" or len(self.dagger_labels) != self.iterations
                                   or min(self.dagger_labels) < 0):
            raise ValueError(f"dagger_labels caps each DAgger round's labels: {self.iterations} counts >= 0 with "
                             f"supervision 'dagger', got {list(self.dagger_labels)} with {self.supervision!r}")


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


def failure_kind(lifted: float, tipped: bool) -> str:
    """How an unsuccessful pick episode failed: ``tipped`` (the object fell over before it was ever lifted),
    ``dropped`` (lifted, then lost) or ``missed`` (neither: never picked, or placed wrong)."""
    if tipped and lifted < LIFTED:
        return "tipped"
    if lifted >= LIFTED:
        return "dropped"
    return "missed"


LIFTED = 0.05  # metres: an object raised this far above its start was picked up
START_JITTER_STEPS = 3  # fixed-scene episodes start after this many random arm moves (else all would be equal)
START_JITTER = 0.015  # metres, std per axis of each of those moves


def jitter_start(env, rng: np.random.Generator) -> None:  # noqa: ANN001
    """Move the arm a few random steps from home (the fixed arm's episodes differ only by this)."""
    for _ in range(START_JITTER_STEPS):
        env.step(np.r_[rng.normal(0.0, START_JITTER, 3), 0.0, 0.0, 0.0, 0.0])


def evaluate_arm(actor, seeds: list[int], recipe: Recipe, task: str = TASK, *, images: bool = False,  # noqa: ANN001
                 jitter: bool = False, every_robot: bool = False, camera=None,  # noqa: ANN001
                 progress: bool = True) -> list[dict]:
    """Closed-loop episodes on each layout of ``seeds``, ``act(observation, features)`` alone driving.

    ``actor()`` makes each episode's fresh ``act`` (an actor may remember its episode, see :func:`actor_for`).
    One record per episode: ``success``, for a failure its :func:`failure_kind`, and where the
    hand first closed: ``close_step`` (the first step whose action closes the gripper, None if
    it never did) and ``close_offset_cm`` (grip point minus the object's centre then, x y z).
    ``jitter`` starts each episode after :func:`jitter_start` (seeded by the episode's index);
    ``every_robot`` takes the episodes' robots in turn from all 12 (:func:`episode_robot`, recorded as ``robot``).
    """
    from bcz_lib.sim.env import make_env

    records = []
    for i, s in enumerate(tqdm(seeds, desc="evaluate", disable=not progress, leave=False)):
        robot = episode_robot(recipe, every_robot, i)
        env = make_env(task, distractors=recipe.distractors, robot=robot, seed=s, render_images=images,
                       image_size=RENDER_SIZE, camera=camera, camera_fovy=recipe.camera_fovy)
        try:
            act = actor()
            obs, _ = env.reset(seed=s)
            if jitter:
                jitter_start(env, np.random.default_rng([s, i]))
                obs = env._obs()
            name = env.task.objects[0]
            start = env.world_state().objects[name]
            ok, lifted, tipped, close_step, close_offset = False, 0.0, False, None, None
            for t in range(env.max_steps - env.steps):
                action = act(obs, state_features(env))
                if close_step is None and action[6] > 0.5:
                    close_step = t
                    close_offset = [round(float(v) * 100, 2)
                                    for v in obs["ee_pos"] - env.world_state().objects[name].pos]
                obs, _, term, trunc, info = env.step(action)
                now = env.world_state().objects[name]
                lifted = max(lifted, float(now.pos[2] - start.pos[2]))
                tipped |= now.tilt - start.tilt > LOST_TILT
                ok |= bool(info["success"])
                if term or trunc:
                    break
        finally:
            env.close()
        records.append({"seed": s, "robot": robot, "success": ok,
                        "failure": None if ok else failure_kind(lifted, tipped), "close_step": close_step, "close_offset_cm": close_offset})
    return records


ARMS = ("fixed", "random", "state")
ALL_ROBOTS = "-all-robots"  # an arm's suffix: its episodes' robots taken in turn from all 12 variants


def hg_rule(hold: int = 0):  # noqa: ANN201
    """The oracle's gate (:data:`bcz_lib.gate.ORACLE_RULE`); ``hold`` > 0: a take-over lasts at least ``hold``
    steps before it hands back on a sub-goal (and at most ``max(hold, the rule's max_control)``)."""
    from dataclasses import replace

    from bcz_lib.gate import ORACLE_RULE

    if not hold:
        return ORACLE_RULE
    hold = max(int(hold), ORACLE_RULE.hand_back_after)  # "at least": never shorter than the rule's own
    return replace(ORACLE_RULE, hand_back_after=hold, max_control=max(hold, ORACLE_RULE.max_control))


def _hg_supervisor(task: str, seed: int, hold: int = 0):  # noqa: ANN202
    """Chapter 5's oracle at the clutch for one HG-DAgger episode (its gate, its labels; ``hold``: :func:`hg_rule`)."""
    from bcz_lib.oracle import SUPERVISOR
    from bcz_lib.shared_autonomy import make_supervisor

    return make_supervisor("oracle", task, SUPERVISOR, seed, hg_rule(hold))


def labels_per_round(result: dict) -> tuple[int, ...]:
    """The states a ``bench learn`` arm's result labelled in each of its rounds (another arm's label budget)."""
    return tuple(int(r["states"]) for r in result["dagger"])


def keep_labels(recs: list[Recording], n: int, rng: np.random.Generator) -> list[Recording]:
    """The round's recordings with at most ``n`` of their labelled states, drawn uniformly without
    replacement over the whole round (a DAgger arm held to another arm's label budget)."""
    sizes = [len(r.trajectories) for r in recs]
    if sum(sizes) <= n:
        return recs
    kept = set(rng.choice(sum(sizes), n, replace=False).tolist())
    out, offset = [], 0
    for r, size in zip(recs, sizes):
        rows = [j for j in range(size) if offset + j in kept]
        offset += size
        out.append(replace(r, **{f: [getattr(r, f)[j] for j in rows] if getattr(r, f) else []
                                 for f in ("features", "images", "trajectories", "masks", "grip_positions")}))
    return out


def split_arm(arm: str) -> tuple[str, bool]:
    """``(base arm, every robot?)`` of an arm's name: ``"fixed-all-robots"`` is ``("fixed", True)``."""
    base = arm.removesuffix(ALL_ROBOTS)
    if base not in ARMS:
        raise ValueError(f"unknown arm {arm!r}; the arms are {', '.join(ARMS)}, each also with the suffix "
                         f"{ALL_ROBOTS} (its episodes on all {N_ROBOTS} robot variants)")
    return base, base != arm


def episode_robot(recipe: Recipe, every_robot: bool, index: int) -> int:
    """The robot variant of an arm's ``index``-th episode (of its demonstrations, DAgger rollouts or tests):
    ``recipe.robot``, or with ``every_robot`` the 12 variants in turn (each seen as often as the others)."""
    return index % N_ROBOTS if every_robot else recipe.robot


def step0_error(arm: str, policy, recs: list[Recording], embed: dict[str, np.ndarray] | None = None) -> dict:  # noqa: ANN001
    """How far the policy's step-0 action is from the oracle's on recorded states (offline, no rollout).

    ``xyz_cm``: mean distance between predicted and labelled translation, centimetres;
    ``gripper``: share of states where the executed closure (open or closed) agrees.
    On the training states this is the fit; on held-out demonstrations it is how the fit
    carries to layouts the policy never saw (chapter 4, "fit or generalisation?"). ``embed``: each
    task's embedding (:func:`task_embeddings`; default the one task's).
    """
    if not recs:
        return {"xyz_cm": float("nan"), "gripper": float("nan"), "states": 0}
    labels = np.array([t[0] for r in recs for t in r.trajectories], np.float32)
    if split_arm(arm)[0] == "state":
        pred = np.array([policy.act(f) for f in _stack(recs)[0]], np.float32)
    else:  # the features of several tasks differ in length: a pixel arm reads only images
        images, _, _, z = _inputs(recs, True, embed)
        cuts = range(256, len(images), 256)
        pred = np.concatenate([policy.predict(batch, zb)[:, 0]
                               for batch, zb in zip(np.array_split(images, cuts), np.array_split(z, cuts))])
    err = np.linalg.norm(pred[:, :3] - labels[:, :3], axis=1) * 100
    grip = (pred[:, 6] > 0.5) == (labels[:, 6] > 0.5)
    return {"xyz_cm": round(float(err.mean()), 3), "gripper": round(float(grip.mean()), 4), "states": len(labels)}


def _inputs(recs: list[Recording], pixels: bool, embed: dict[str, np.ndarray] | None = None) -> tuple:
    """The training arrays of ``recs``: (features, labels) for the state policy; for the pixel policy
    (images, trajectories, masks, task embeddings), one row per labelled state."""
    if pixels:
        embed = embed or {r.task: ONE_TASK[0] for r in recs}
        return (np.array([im for r in recs for im in r.images], np.uint8),
                np.array([t for r in recs for t in r.trajectories], np.float32),
                np.array([m for r in recs for m in r.masks], bool),
                np.array([embed[r.task] for r in recs for _ in r.trajectories], np.float32).reshape(
                    -1, len(next(iter(embed.values()), ONE_TASK[0]))))
    return _stack(recs)


def task_embeddings(tasks: Sequence[str]) -> dict[str, np.ndarray]:
    """Each task's embedding in a pixel arm: one-hot over ``tasks`` (a single task's is :data:`ONE_TASK`)."""
    return {t: np.eye(len(tasks), dtype=np.float32)[j] for j, t in enumerate(tasks)}


def task_seed(seed: int, index: int) -> int:
    """The seed of a multi-task arm's ``index``-th task (the first keeps ``seed``: one task is the old arm)."""
    return seed if index == 0 else int(np.random.SeedSequence([seed, index]).generate_state(1)[0] >> 1)


def _fit(arm: str, data: tuple, recipe: Recipe, seed: int, init=None):  # noqa: ANN001, ANN202
    if split_arm(arm)[0] == "state":
        return train_state_policy(*data, steps=recipe.steps, seed=seed)
    steps = recipe.pixel_steps if init is None else recipe.pixel_finetune_steps
    weights = dict(zip(("xyz", "axis_angle", "gripper"), recipe.loss_weights))
    images, trajectories, masks, z = data
    return train_pixel_policy(images, trajectories, masks, embeddings=z, steps=steps, width=recipe.width, seed=seed,
                              init=init, loss_weights=weights)


def actor_for(arm: str, policy, ensemble: int = 1, embedding: np.ndarray | None = None):  # noqa: ANN001, ANN201
    """A maker of fresh per-episode ``act(observation, features)`` for ``arm``'s trained ``policy``.

    The state policy reads the features; the pixel policy the camera image, through a
    :class:`~bcz_lib.temporal_ensemble.TemporalEnsemble` of ``ensemble`` trajectories
    (1: its step 0 alone, the paper's rule), its gripper closed or open
    (:func:`bcz_lib.evaluate.executed_action`), conditioned on ``embedding`` (default the one task's).
    """
    z = ONE_TASK if embedding is None else np.asarray(embedding, np.float32).reshape(1, -1)
    if split_arm(arm)[0] == "state":
        return lambda: (lambda obs, feats: policy.act(feats))

    def make():  # noqa: ANN202
        memory = TemporalEnsemble(ensemble)
        return lambda obs, feats: executed_action(memory, policy.predict(obs["image"][None], z)[0],
                                                  binary_gripper=True)
    return make


def run_arm(arm: str, seed: int, recipe: Recipe = Recipe(), task: str | Sequence[str] = TASK, progress: bool = True,
            save: str | None = None) -> dict:
    """One arm of ``bcz bench learn`` (see the module docstring); a JSON-able result.

    ``state``: the perception-free policy; ``random``: the pixel policy, random layouts; ``fixed``:
    the pixel policy, every demonstration, DAgger round and evaluation episode on one layout (the
    episodes differ by DART noise, the oracle's share of DAgger steps, and :func:`jitter_start` in
    evaluation). The state policy predicts the step-0 action only, so its oracle labels one step
    per state; the pixel policy learns the 10-step trajectory (§5.3). DAgger retrains the state
    policy from scratch (a minute) and fine-tunes the pixel policy on the aggregate. Any arm with
    the suffix ``-all-robots`` takes its episodes' robots in turn from all 12 variants (:func:`episode_robot`).
    ``save``: a folder; a pixel arm's final policy is written there as ``<arm>.safetensors``.
    ``task``: one sentence, or several (a pixel arm only): then one policy conditioned on a one-hot of
    the task (:func:`task_embeddings`) learns them all, every count of the recipe (demos, DAgger
    episodes, evaluation episodes) is per task, and the result adds each task's outcome under ``tasks``
    (chapter 5's equal-data ablation on the 8-task subset); a ``dagger_labels`` cap is on the round's labels
    over all tasks together (the supervisor's effort), drawn uniformly, not per task.
    """
    from bcz_lib.sim.render import Camera

    tasks = (task,) if isinstance(task, str) else tuple(task)
    base, every_robot = split_arm(arm)
    pixels, fixed = base != "state", base == "fixed"
    if len(tasks) > 1 and not pixels:
        raise ValueError(f"the state arm learns one task (its features do not say which); got {len(tasks)} tasks")
    if recipe.final_steps and not pixels:
        raise ValueError("final_steps retrains a pixel policy; the state arm is refitted from scratch every round "
                         "already")
    embed = task_embeddings(tasks)
    length = 10 if pixels else 1
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    camera = Camera() if pixels else None
    try:
        # Fixed scene: every episode starts from a jittered arm, in training as in evaluation (episodes
        # that all began at the exact home pose taught nothing about the starts evaluation draws).
        start = (lambda env: jitter_start(env, rng)) if fixed else None
        kw = dict(distractors=recipe.distractors, rng=rng, images=pixels, image_size=RENDER_SIZE,
                  trajectory_length=length, camera=camera, start=start, camera_fovy=recipe.camera_fovy)

        def robot(i: int) -> int:
            return episode_robot(recipe, every_robot, i)

        seeds = [task_seed(seed, j) for j in range(len(tasks))]
        demos = []
        for t, ts in zip(tasks, seeds):
            train_seeds = layout_seeds(ts, 1) * recipe.demos if fixed else layout_seeds(ts, recipe.demos)
            demos += [r for r in (oracle_episode(t, s, robot=robot(i), noise=recipe.noise * float(rng.random()), **kw)
                                  for i, s in enumerate(tqdm(train_seeds, desc=f"{arm}: demonstrations",
                                                             disable=not progress, leave=False))) if r.success]
            if not any(r.task == t for r in demos):
                raise RuntimeError(f"no demonstration of {t!r} succeeded; the oracle cannot solve these layouts")
        demo_states = sum(len(r.trajectories) for r in demos)
        fit = _fit(arm, _inputs(demos, pixels, embed), recipe, seed)
        history = []
        n = recipe.iterations * recipe.dagger_episodes
        dagger_seeds = {t: layout_seeds(ts, 1) * n if fixed else layout_seeds(ts + 1, n) for t, ts in zip(tasks, seeds)}
        aggregated: list[Recording] = list(demos)
        for it in range(recipe.iterations):
            first = it * recipe.dagger_episodes
            beta = recipe.beta * recipe.beta_decay ** it if recipe.supervision == "dagger" else 0.0
            recs = []
            for t in tasks:
                actor = actor_for(arm, fit.policy, recipe.ensemble, embed[t])
                batch = dagger_seeds[t][first:first + recipe.dagger_episodes]
                recs += [oracle_episode(t, s, robot=robot(first + i), driver=actor(), beta=beta,
                                        supervisor=_hg_supervisor(t, s, recipe.hg_hold) if recipe.supervision == "hg" else None, **kw)
                         for i, s in enumerate(tqdm(batch, desc=f"{arm}: {recipe.supervision} {it + 1}/"
                                                                f"{recipe.iterations}", disable=not progress, leave=False))]
            if recipe.dagger_labels:
                recs = keep_labels(recs, recipe.dagger_labels[it], rng)
            aggregated += recs
            history.append({"iteration": it + 1, "beta": beta, "states": sum(len(r.trajectories) for r in recs),
                            "rollout_success": sum(r.success for r in recs), "rollouts": len(recs),
                            "takeovers": sum(r.takeovers for r in recs),
                            "autonomous_success": sum(r.success and not r.oracle_steps for r in recs),
                            "train_loss_before": fit.final_loss})
            fit = _fit(arm, _inputs(aggregated, pixels, embed), recipe, seed + it + 1,
                       init=fit.policy if pixels else None)
        if recipe.final_steps:
            fit = _fit(arm, _inputs(aggregated, pixels, embed), replace(recipe, pixel_steps=recipe.final_steps),
                       seed + recipe.iterations + 1)
        train_s = time.perf_counter() - t0
        if save and pixels:
            from bcz_lib.policy import save_policy

            save_policy(Path(save) / f"{arm}.safetensors", fit.policy,
                        extra={"arm": arm, "seed": seed, "task": task, "recipe": asdict(recipe)})
        heldout = []
        for t, ts in zip(tasks, seeds):
            heldout_seeds = (layout_seeds(ts, 1) * recipe.heldout if fixed
                             else layout_seeds(HELDOUT_STREAM + ts, recipe.heldout))
            heldout += [r for r in (oracle_episode(t, s, robot=robot(i), **kw) for i, s in enumerate(heldout_seeds))
                        if r.success]
        offline = {"train": step0_error(arm, fit.policy, aggregated, embed),
                   "heldout": step0_error(arm, fit.policy, heldout, embed)}
        t1 = time.perf_counter()
        per_task = {t: evaluate_trained(arm, fit.policy, ts, recipe, t, camera=camera, progress=progress,
                                        embedding=embed[t]) for t, ts in zip(tasks, seeds)}
    finally:
        if camera is not None:
            camera.close()
    outcome = per_task[tasks[0]] if len(tasks) == 1 else pooled_outcome(per_task)
    states = sum(len(r.trajectories) for r in aggregated)
    return {**outcome, "demos": len(demos), "demos_attempted": recipe.demos * len(tasks), "demo_states": demo_states,
            "corrective_states": states - demo_states, "final_loss": fit.final_loss,
            "loss_shares": fit.loss_shares if pixels else None, "dagger": history,
            "step0_error": offline, "train_s": round(train_s, 1), "eval_s": round(time.perf_counter() - t1, 1),
            "recipe": asdict(recipe), "arm": arm, "seed": seed, "task": task if isinstance(task, str) else list(tasks)}


def summarise_episodes(episodes: list[dict]) -> dict:
    """Success over ``episodes`` (records of :func:`evaluate_arm`), its Wilson interval, the failure kinds,
    and the records themselves (``per_episode``)."""
    k = sum(e["success"] for e in episodes)
    lo, hi = wilson_interval(k, len(episodes))
    return {"success": k / len(episodes), "successes": k, "episodes": len(episodes), "wilson_low": lo,
            "wilson_high": hi, "failures": {kind: sum(e["failure"] == kind for e in episodes)
                                             for kind in ("tipped", "dropped", "missed")},
            "per_episode": episodes}


def pooled_outcome(per_task: dict[str, dict]) -> dict:
    """A multi-task arm's outcome: the episodes of every task pooled (:func:`summarise_episodes`), each
    task's own outcome under ``tasks`` (without its per-episode records, kept pooled)."""
    pooled = summarise_episodes([dict(e, task=t) for t, o in per_task.items() for e in o["per_episode"]])
    return {**pooled, "tasks": {t: {k: v for k, v in o.items() if k != "per_episode"} for t, o in per_task.items()}}


def evaluate_trained(arm: str, policy, seed: int, recipe: Recipe = Recipe(), task: str = TASK, *,  # noqa: ANN001
                    camera=None, progress: bool = True, embedding: np.ndarray | None = None) -> dict:  # noqa: ANN001
    """``recipe.episodes`` closed-loop episodes of ``arm``'s trained ``policy`` on the arm's evaluation layouts.

    ``success``, ``successes``, ``episodes``, the Wilson interval, the failure kinds and each
    episode's record (``per_episode``, :func:`evaluate_arm`). The fixed
    arm's layout is the one ``seed`` trained on; the other arms' layouts come from a stream no
    training seed is drawn from, so every checkpoint meets the same 50 layouts. ``embedding``: the
    task's, for a multi-task policy (:func:`task_embeddings`).
    """
    base, every_robot = split_arm(arm)
    fixed = base == "fixed"
    seeds = layout_seeds(seed, 1) * recipe.episodes if fixed else evaluation_seeds(recipe.episodes)
    episodes = evaluate_arm(actor_for(arm, policy, recipe.ensemble, embedding), seeds, recipe, task, images=base != "state",
                            jitter=fixed, every_robot=every_robot, camera=camera, progress=progress)
    return summarise_episodes(episodes)


def evaluate_saved(arm: str, folder: str, seed: int, recipe: Recipe = Recipe(), task: str = TASK,
                   progress: bool = True) -> dict:
    """Evaluate the policy ``bench learn --save folder`` wrote for a pixel ``arm``, executed by ``recipe.ensemble``.

    The same checkpoint under another execution rule: ``seed`` must be the one it trained with
    (the fixed arm's layout depends on it); the checkpoint's own recipe and seed are returned beside.
    The camera is framed as it was in training (the checkpoint recipe's ``camera_fovy``).
    """
    from bcz_lib.policy import load_policy
    from bcz_lib.sim.render import Camera

    if split_arm(arm)[0] == "state":
        raise ValueError(f"only a pixel arm's policy is saved (fixed or random), not {arm!r}")
    loaded = load_policy(Path(folder) / f"{arm}.safetensors")
    if loaded.extra.get("seed") not in (None, seed):
        raise ValueError(f"{folder}/{arm}.safetensors trained with --seed {loaded.extra['seed']}, not {seed}; "
                         f"pass --seed {loaded.extra['seed']}")
    trained = loaded.extra.get("recipe") or {}
    recipe = replace(recipe, camera_fovy=float(trained.get("camera_fovy", CAMERA_FOVY)))
    camera = Camera()
    t0 = time.perf_counter()
    try:
        outcome = evaluate_trained(arm, loaded.policy, seed, recipe, task, camera=camera, progress=progress)
    finally:
        camera.close()
    return {**outcome, "eval_s": round(time.perf_counter() - t0, 1), "checkpoint": f"{arm}.safetensors",
            "trained_with": loaded.extra.get("recipe"), "recipe": asdict(recipe), "arm": arm, "seed": seed,
            "task": task}


# --------------------------------------------------------------------------- the pixel arms
# The camera renders at modes.RENDER_SIZE for training and evaluation alike (the policy sees IMAGE_SIZE px).


@dataclass
class PixelFit:
    """A trained pixel :class:`~bcz_lib.policy.Policy` for one task and how its training went."""

    policy: object
    final_loss: float
    steps: int
    states: int
    loss_shares: dict[str, float] | None = None  # each weighted part's share of the loss over the last tenth of steps


def train_pixel_policy(images: np.ndarray, trajectories: np.ndarray, masks: np.ndarray, *, steps: int,
                       embeddings: np.ndarray | None = None,
                       width: int = 16, image_size: int = IMAGE_SIZE, batch: int = 32, lr: float = 1e-3, seed: int = 0,
                       init: object | None = None, loss_weights: dict[str, float] | None = None) -> PixelFit:
    """Fit the book's FiLM ResNet-18 (chapter 4) to images and their 10-step oracle labels (one task, or several).

    The recipe of chapter 4 (App. D's loss :func:`bcz_lib.policy.bc_loss`, crop and photometric
    augmentation, Adam with a cosine schedule) with a constant task embedding (one task), or
    ``embeddings``, one row per state (a multi-task arm's one-hot, :func:`task_embeddings`).
    ``init``: a policy to continue from (DAgger fine-tunes rather than retraining). The fit's
    ``loss_shares`` say how much of the weighted loss xyz, rotation and gripper each carried
    over the last tenth of the steps (App. D meant its weights to keep the parts comparable);
    ``loss_weights`` replaces App. D's weights (:data:`bcz_lib.policy.LOSS_WEIGHTS`).
    """
    import copy

    import torch

    from bcz_lib.augment import augment_batch
    from bcz_lib.policy import LOSS_WEIGHTS, Policy, PolicyConfig, bc_loss, normalize_actions

    torch.manual_seed(seed)
    model = copy.deepcopy(init) if init is not None else Policy(PolicyConfig(
        width=width, image_size=image_size, embedding_dim=1 if embeddings is None else int(embeddings.shape[1]),
        render_size=int(images.shape[1])))
    model.train()
    aug = model.config.augment_config()
    imgs = torch.from_numpy(np.ascontiguousarray(images))
    targets = torch.from_numpy(normalize_actions(trajectories))
    valid = torch.from_numpy(np.asarray(masks, bool))
    opt = torch.optim.Adam(model.parameters(), lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    gen = torch.Generator().manual_seed(seed)
    z_all = None if embeddings is None else torch.from_numpy(np.ascontiguousarray(embeddings, np.float32))
    z = torch.ones(batch, 1)
    loss = torch.zeros(())
    weights = LOSS_WEIGHTS if loss_weights is None else loss_weights
    weighted = dict.fromkeys(LOSS_WEIGHTS, 0.0)  # summed over the last tenth of the steps
    for step in tqdm(range(steps), desc="train", leave=False, mininterval=5):
        idx = torch.randint(0, len(imgs), (batch,), generator=gen)
        x = augment_batch(imgs[idx], aug, train=True, generator=gen)
        parts = bc_loss(model(x, z if z_all is None else z_all[idx]), targets[idx], valid[idx], weights)
        loss = parts["loss"]
        if step >= steps - max(1, steps // 10):
            for k, w in weights.items():
                weighted[k] += w * float(parts[k].detach())
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    model.eval()
    total = sum(weighted.values())
    shares = {k: round(v / total, 4) for k, v in weighted.items()} if total > 0 else None
    return PixelFit(model, float(loss.detach()), steps, len(imgs), shares)


ONE_TASK = np.ones((1, 1), np.float32)  # the single-task policy's constant task embedding


__all__ = ["ALL_ROBOTS", "ARMS", "EVAL_STREAM", "PixelFit", "RENDER_SIZE", "Recipe", "TASK", "actor_for", "evaluate_arm",
           "episode_robot", "evaluate_saved", "evaluate_trained", "evaluation_seeds", "failure_kind",
           "jitter_start", "keep_labels", "labels_per_round", "layout_seeds", "pooled_outcome", "run_arm", "split_arm",
           "step0_error", "summarise_episodes", "task_embeddings", "task_seed", "train_pixel_policy"]
