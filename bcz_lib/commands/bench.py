"""``bcz bench``: speed and stability benchmarks of the simulator (chapter 1; paper App. B).

Sub-commands (each a ``(arguments, main, help)`` entry of :data:`BENCHES`; add
yours there):

* ``bcz bench env`` -- control steps per second of the environment with
  rendering at 64, 96 and 128 px, against the same-run *ceiling*: raw
  ``mj_step`` x substeps plus one render on the same model, replaying the
  env's own joint targets from the same state (so physics does the same
  work), i.e. what a step would cost with zero Python overhead. Env and
  ceiling alternate in :data:`ROUNDS` rounds and the best round of each is
  kept, so the slow drifts of a shared machine cancel. ``--json`` prints one JSON object as
  the last line with ``steps_per_s``, ``ceiling_steps_per_s`` and
  ``ratio_to_ceiling`` per size. Targets: ratio >= 0.8 and >= 80
  steps/s per core at 96 px. Figures are single-threaded ("per core"): the
  benchmark sets ``LP_NUM_THREADS=1`` for Mesa's software rasteriser unless
  you set it yourself.
* ``bcz bench stability --steps 10000`` -- random actions across all 128
  tasks (1 and 4-5 distractors alternating); counts non-finite states,
  unstable (exploding) states and objects that left the table.
* ``bcz bench collect`` -- episodes/s and steps/s of ``bcz collect`` with 1
  and 2 workers and their ratio (target >= 1.8; chapter 2, see
  :func:`bcz_lib.commands.collect.bench_collect`).
* ``bcz bench infer`` -- batch-1 latency (ms) of :meth:`bcz_lib.policy.Policy.act`
  for the default policy (``--json`` keys ``latency_ms``, ``p90_ms``, ...);
  target <= 10 ms (chapter 4; 10x headroom over the 10 Hz control loop).
* ``bcz bench train`` -- train-step samples/s at batch 32 on in-memory tensors
  (:func:`bcz_lib.throughput.synthetic_train_throughput`, the ceiling the data
  loader is compared with), its ``ratio_to_ceiling`` (samples/s x FLOPs per
  sample against a fp32 matmul's GFLOP/s in the same run), the same step in
  PyTorch's default NCHW layout (``channels_last_speedup``) and the cost of
  augmenting one batch; ``--sweep``
  measures widths 32 and 64 at 64 and 96 px (chapter 4).
* ``bcz bench loader`` -- samples/s of the training-set input pipeline
  (gather + augmentation + embedding noise) and train-step samples/s fed by
  it, against the same model on synthetic tensors; ``--json`` key
  ``ratio_to_synthetic``, target >= 0.9 (chapter 3, see
  :func:`bcz_lib.commands.train.bench_loader`).

* ``bcz bench oracle --episodes 40`` -- the oracle of :mod:`bcz_lib.oracle`
  executed one label at a time (optionally with ``--noise``): success per
  task with its Wilson interval (chapter 3; target >= 95 %).
* ``bcz bench learn --seed S`` -- App. B's single-task check end to end
  (:mod:`bcz_lib.single_task`): oracle-labelled DART demonstrations, DAgger
  rounds with the scripted supervisor, training, and evaluation on fresh
  layouts; per arm ``success``, ``wilson_low``/``wilson_high``, ``demos``,
  ``corrective_states``, ``train_s``, ``eval_s`` (chapter 4). ``--workers 3``
  runs the arms side by side, one process and one torch thread each; a result
  is the same whether its arm ran alone or beside the others.

* ``bcz bench gate --checkpoint CKPT`` -- every gating rule of
  :mod:`bcz_lib.gate_audit` replayed over the same shadow episodes: its
  false-alarm rate on drivers that do not fail (the noisy oracle, the
  operators; goal <= 2 %) and its miss rate on the policy's failures (chapter 5,
  :mod:`bcz_lib.commands.bench_gate`).

Torch benchmarks run on ``--threads`` intra-op threads (default
``$BCZ_TORCH_THREADS``, else 2; :func:`bcz_lib.policy.set_threads`).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import time
from typing import Callable

import numpy as np

from bcz_lib import runs
from bcz_lib.commands.bench_gate import gate_arguments, gate_main
from bcz_lib.commands.bench_learn import learn_arguments, learn_main
from bcz_lib.modes import IMAGE_SIZE

DEFAULT_TASK = "place the bottle in the ceramic bowl"


def _setup_gl() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("LP_NUM_THREADS", "1")


ROUNDS = 4  # env / ceiling alternations per image size; the best round of each is reported


def bench_env(sizes: tuple[int, ...] = (64, 96, 128), steps: int = 200, task: str = DEFAULT_TASK,
              seed: int = 0) -> dict:
    """Measure env steps/s and the ceiling per image size (see the module docstring)."""
    _setup_gl()
    import mujoco

    from bcz_lib.sim.env import SUBSTEPS, make_env

    out: dict = {"task": task, "steps": steps, "substeps": SUBSTEPS, "steps_per_s": {}, "ceiling_steps_per_s": {},
                 "ratio_to_ceiling": {}, "lp_num_threads": os.environ.get("LP_NUM_THREADS")}
    for size in sizes:
        env = make_env(task, seed=seed, image_size=size, max_steps=10**9)
        env.reset()
        rng = np.random.default_rng(seed)
        actions = [env.action_space.low + rng.random(7) * (env.action_space.high - env.action_space.low)
                   for _ in range(steps)]
        for a in actions[:5]:  # warm-up
            env.step(a)
        env.render_frame(size)
        m = env.model
        env_best = ceiling_best = 0.0
        chunk = max(1, steps // ROUNDS)
        for r in range(ROUNDS):  # alternate env and ceiling so slow drifts of a shared machine cancel
            start = copy.deepcopy(env.data)  # the ceiling replays the same motion from the same state
            ctrls = []
            t0 = time.perf_counter()
            for a in actions[r * chunk:(r + 1) * chunk]:
                env.step(a)
                ctrls.append(env.data.ctrl.copy())
            env_best = max(env_best, len(ctrls) / (time.perf_counter() - t0))
            d = start
            t0 = time.perf_counter()
            for ctrl in ctrls:  # same joint targets, so physics does the same work as in the env
                d.ctrl[:] = ctrl
                for _ in range(SUBSTEPS):
                    mujoco.mj_step(m, d)
                env._camera.render(m, d, size, size)
            ceiling_best = max(ceiling_best, len(ctrls) / (time.perf_counter() - t0))
        env_rate, ceiling = env_best, ceiling_best
        env.close()
        key = str(size)
        out["steps_per_s"][key] = round(env_rate, 1)
        out["ceiling_steps_per_s"][key] = round(ceiling, 1)
        out["ratio_to_ceiling"][key] = round(env_rate / ceiling, 3)
    return out


def bench_stability(steps: int = 10_000, episode_steps: int = 40, seed: int = 0, image_size: int = IMAGE_SIZE,
                    progress: bool = True) -> dict:
    """Random actions across every task; count NaN / unstable states (see the module docstring)."""
    _setup_gl()
    from tqdm import tqdm

    from bcz_lib.sim.env import make_env
    from bcz_lib.tasks import all_tasks

    tasks = all_tasks()
    rng = np.random.default_rng(seed)
    counts = {"nan": 0, "unstable": 0, "fell_off_table": 0, "reset_errors": 0}
    max_speed, done, episodes = 0.0, 0, 0
    t0 = time.perf_counter()
    bar = tqdm(total=steps, disable=not progress, desc="stability")
    while done < steps:
        task = tasks[episodes % len(tasks)]
        env = make_env(task, distractors=1 if episodes % 2 == 0 else "4-5", seed=int(rng.integers(2**31)),
                       image_size=image_size, robot=episodes % 12, max_steps=episode_steps)
        episodes += 1
        try:
            env.reset()
        except Exception:  # noqa: BLE001 - counted and reported
            counts["reset_errors"] += 1
            env.close()
            continue
        low, high = env.action_space.low, env.action_space.high
        for _ in range(episode_steps):
            _, _, term, trunc, info = env.step(low + rng.random(7) * (high - low))
            done += 1
            bar.update(1)
            d = env.data
            if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
                counts["nan"] += 1
            elif info["unstable"]:
                counts["unstable"] += 1
            else:
                max_speed = max(max_speed, float(np.abs(d.qvel).max()))
            if term or trunc or done >= steps:
                break
        ws = env.world_state()
        counts["fell_off_table"] += sum(1 for o in ws.objects.values() if o.pos[2] < ws.table_height - 0.05)
        env.close()
    bar.close()
    return {"steps": done, "episodes": episodes, **counts, "max_dof_speed": round(max_speed, 3),
            "steps_per_s": round(done / (time.perf_counter() - t0), 1), "seed": seed}


def expert_episode(sentence: str, seed: int, distractors: int | str = "4-5") -> tuple[bool, int, str]:
    """One seeded expert episode (operator ``seed % 7``, robot ``seed % 12``): (success, length, error)."""
    _setup_gl()
    from bcz_lib.experts import expert_for
    from bcz_lib.operators import OPERATORS
    from bcz_lib.sim.env import make_env

    try:
        env = make_env(sentence, distractors=distractors, robot=seed % 12, seed=seed, render_images=False)
        expert = expert_for(sentence, OPERATORS[seed % len(OPERATORS)], seed)
        env.reset(seed=seed)
        expert.reset(env)
        steps, success = 0, False
        while True:
            _, _, terminated, truncated, info = env.step(expert.act(env))
            steps += 1
            success = bool(info["success"])
            if terminated or truncated:
                break
        env.close()
        return success, steps, ""
    except Exception as e:  # noqa: BLE001 - reported per task
        return False, 0, f"{type(e).__name__}: {e}"


def _expert_job(job: tuple[str, int, int | str]) -> tuple[str, int, bool, int, str]:
    sentence, seed, distractors = job
    return (sentence, seed, *expert_episode(sentence, seed, distractors))


def bench_experts(tasks: list[str] | None = None, episodes: int = 20, distractors: int | str = "4-5",
                  workers: int = 2, progress: bool = True) -> dict:
    """Success rate and mean length of the scripted expert of every task (see the module docstring)."""
    _setup_gl()
    from multiprocessing import get_context

    from tqdm import tqdm

    from bcz_lib.tasks import all_tasks, get_task

    sentences = [get_task(t).sentence for t in tasks] if tasks else [t.sentence for t in all_tasks()]
    jobs = [(s, k, distractors) for s in sentences for k in range(episodes)]
    t0 = time.perf_counter()
    results: list[tuple[str, int, bool, int, str]] = []
    bar = tqdm(total=len(jobs), disable=not progress, desc="experts")
    if workers > 1:
        with get_context("spawn").Pool(workers) as pool:
            for r in pool.imap_unordered(_expert_job, jobs, chunksize=2):
                results.append(r)
                bar.update(1)
    else:
        for job in jobs:
            results.append(_expert_job(job))
            bar.update(1)
    bar.close()
    per: dict = {}
    for s in sentences:
        rows = sorted((r for r in results if r[0] == s), key=lambda r: r[1])
        ok = [r[2] for r in rows]
        errors = sorted({r[4] for r in rows if r[4]})
        per[s] = {"skill": get_task(s).skill, "success_rate": float(np.mean(ok)), "episodes": len(rows),
                  "std_of_mean": float(np.std(ok) / np.sqrt(len(rows))),
                  "mean_length": float(np.mean([r[3] for r in rows])),
                  "failed_seeds": [r[1] for r in rows if not r[2]], "errors": errors}
    return {"episodes": episodes, "distractors": str(distractors), "tasks": per,
            "seconds": round(time.perf_counter() - t0, 1)}


def _experts_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tasks", nargs="+", default=None, help="task sentences (default: all 128)")
    p.add_argument("--episodes", type=int, default=20, help="seeded episodes per task (default 20)")
    p.add_argument("--distractors", default="4-5", help="1, 4-5 or an int 0-5 (default 4-5)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")


def _experts_main(args: argparse.Namespace) -> dict:
    distractors = int(args.distractors) if str(args.distractors).isdigit() else args.distractors
    res = bench_experts(args.tasks, args.episodes, distractors, args.workers, progress=not args.json)
    width = max(len(s) for s in res["tasks"])
    print(f"{'task':<{width}}  {'skill':<13} {'success':>7} {'mean len':>8}  failed seeds")
    for s, r in res["tasks"].items():
        mark = "" if r["success_rate"] >= 0.9 else "  <-- below 0.9"
        err = f"  {r['errors'][0]}" if r["errors"] else ""
        print(f"{s:<{width}}  {r['skill']:<13} {r['success_rate']:>7.2f} {r['mean_length']:>8.1f}  "
              f"{r['failed_seeds']}{mark}{err}")
    rates = [r["success_rate"] for r in res["tasks"].values()]
    below = sum(r < 0.9 for r in rates)
    print(f"{len(rates)} tasks x {res['episodes']} episodes, distractors {res['distractors']}: mean success "
          f"{np.mean(rates):.3f}, {below} below 0.9 ({res['seconds']} s)")
    return {s: r["success_rate"] for s, r in res["tasks"].items()}


def _env_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=200, help="control steps timed per size (default 200)")
    p.add_argument("--sizes", type=int, nargs="+", default=[64, 96, 128], help="image sizes (default 64 96 128)")
    p.add_argument("--task", default=DEFAULT_TASK, help="task sentence to benchmark")


def _env_main(args: argparse.Namespace) -> dict:
    res = bench_env(tuple(args.sizes), args.steps, args.task)
    print(f"task: {res['task']!r}, {res['steps']} steps per size, LP_NUM_THREADS={res['lp_num_threads']}")
    print(f"{'size':>6} {'env steps/s':>12} {'ceiling':>10} {'ratio':>7}")
    for k in res["steps_per_s"]:
        print(f"{k:>6} {res['steps_per_s'][k]:>12.1f} {res['ceiling_steps_per_s'][k]:>10.1f} "
              f"{res['ratio_to_ceiling'][k]:>7.3f}")
    return res


def _stability_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=10_000, help="random-action control steps in all (default 10000)")
    p.add_argument("--episode-steps", type=int, default=40, help="steps per episode before the next task")
    p.add_argument("--seed", type=int, default=0)


def _stability_main(args: argparse.Namespace) -> dict:
    res = bench_stability(args.steps, args.episode_steps, args.seed, progress=not args.json)
    print(f"{res['steps']} steps over {res['episodes']} episodes: nan={res['nan']} unstable={res['unstable']} "
          f"fell_off_table={res['fell_off_table']} reset_errors={res['reset_errors']} "
          f"max dof speed={res['max_dof_speed']} ({res['steps_per_s']} steps/s)")
    return res


def _collect_args(p: argparse.ArgumentParser) -> None:
    from bcz_lib.commands.collect import bench_arguments  # chapter 2's benchmark lives with `bcz collect`

    bench_arguments(p)


def _collect_main(args: argparse.Namespace) -> dict:
    from bcz_lib.commands.collect import bench_main

    return bench_main(args)


def _policy_args(p: argparse.ArgumentParser) -> None:
    from bcz_lib.policy import PolicyConfig

    d = PolicyConfig()
    p.add_argument("--width", type=int, default=d.width, help=f"base channels (default {d.width}; 64 = paper)")
    p.add_argument("--image-size", type=int, default=d.image_size, help=f"model input pixels (default {d.image_size})")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default $BCZ_TORCH_THREADS or 2)")


def _infer_args(p: argparse.ArgumentParser) -> None:
    _policy_args(p)
    p.add_argument("--iters", type=int, default=100, help="timed act() calls (default 100)")
    p.add_argument("--render-size", type=int, default=None, help="camera image side fed to act() (default: model size)")


def _infer_main(args: argparse.Namespace) -> dict:
    from bcz_lib.policy import PolicyConfig, inference_latency_ms, set_threads

    threads = set_threads(args.threads)
    config = PolicyConfig(width=args.width, image_size=args.image_size)
    res = {"width": config.width, "image_size": config.image_size, "threads": threads,
           **{k: round(v, 3) for k, v in inference_latency_ms(config, args.iters, render_size=args.render_size).items()},
           "target_ms": 10.0}
    res["meets_target"] = res["latency_ms"] <= res["target_ms"]
    print(f"policy width {config.width} at {config.image_size} px, {threads} threads: batch-1 act() "
          f"median {res['latency_ms']:.2f} ms, p90 {res['p90_ms']:.2f} ms (target <= 10 ms)")
    return res


def _train_args(p: argparse.ArgumentParser) -> None:
    _policy_args(p)
    p.add_argument("--batch", type=int, default=32, help="batch size (default 32)")
    p.add_argument("--steps", type=int, default=10, help="timed train steps per configuration (default 10)")
    p.add_argument("--sweep", action="store_true", help="also measure widths 32, 64 at 64, 96 px")


def _train_main(args: argparse.Namespace) -> dict:
    import torch

    from bcz_lib.augment import augment_batch
    from bcz_lib.policy import PolicyConfig, set_threads
    from bcz_lib.throughput import matmul_gflops, synthetic_train_throughput, train_flops_per_sample

    threads = set_threads(args.threads)
    config = PolicyConfig(width=args.width, image_size=args.image_size)
    try:
        rate = synthetic_train_throughput(config, args.batch, args.steps)
    except ValueError as err:
        raise SystemExit(f"bcz bench train: {err}") from None
    nchw = synthetic_train_throughput(config, args.batch, args.steps, memory_format=torch.contiguous_format)
    raw = torch.randint(0, 256, (args.batch, 96, 96, 3), dtype=torch.uint8)
    g = torch.Generator().manual_seed(0)
    augment_batch(raw, config.augment_config(), generator=g)
    t0 = time.perf_counter()
    for _ in range(5):
        augment_batch(raw, config.augment_config(), generator=g)
    augment_ms = (time.perf_counter() - t0) / 5 * 1e3
    res: dict = {"width": config.width, "image_size": config.image_size, "batch": args.batch, "threads": threads,
                 "samples_per_s": round(rate, 1), "samples_per_s_nchw": round(nchw, 1),
                 "channels_last_speedup": round(rate / nchw, 3), "augment_ms_per_batch_from_96px": round(augment_ms, 2)}
    flops, ceiling = train_flops_per_sample(config), matmul_gflops()
    res.update(gflop_per_sample=round(flops / 1e9, 4), matmul_gflops=round(ceiling, 1),
               ratio_to_ceiling=round(rate * flops / 1e9 / ceiling, 3))
    print(f"policy width {config.width} at {config.image_size} px, batch {args.batch}, {threads} threads: "
          f"{rate:.1f} samples/s (synthetic in-memory ceiling); augmenting a batch from 96 px: {augment_ms:.1f} ms")
    print(f"channels-last layout (the policy's): {rate:.1f} samples/s; PyTorch's default NCHW layout: {nchw:.1f} "
          f"samples/s ({rate / nchw:.2f}x)")
    print(f"a training sample costs {flops / 1e9:.3f} GFLOP; a 2048^2 fp32 matmul reaches {ceiling:.0f} GFLOP/s on "
          f"these threads, so training uses {res['ratio_to_ceiling']:.0%} of that ceiling")
    if args.sweep:
        res["sweep"] = {}
        print(f"{'width':>6} {'px':>4} {'samples/s':>10}")
        for width in (32, 64):
            for size in (64, 96):
                r = synthetic_train_throughput(PolicyConfig(width=width, image_size=size), args.batch, args.steps)
                res["sweep"][f"w{width}_{size}px"] = round(r, 1)
                print(f"{width:>6} {size:>4} {r:>10.1f}")
    return res


def _loader_args(p: argparse.ArgumentParser) -> None:
    from bcz_lib.commands.train import bench_arguments  # chapter 3's benchmark lives with `bcz train`

    bench_arguments(p)


def _loader_main(args: argparse.Namespace) -> dict:
    from bcz_lib.commands.train import bench_main

    return bench_main(args)


def _labels_args(p: argparse.ArgumentParser) -> None:
    """Flags of ``bcz bench labels`` (chapter 3's retrace check)."""
    p.add_argument("--catalog", default="runs/demos21x80/catalog.sqlite", help="catalog of recorded demos")
    p.add_argument("--episodes", type=int, default=42, help="successful expert demos replayed, spread over tasks")
    p.add_argument("--out", default=None, help="also write the table with its provenance to this JSON file")


def _labels_main(args: argparse.Namespace) -> dict:
    """Replay ``--episodes`` demos under every labelling of :data:`LABELLINGS`; print and return the table."""
    from bcz_lib.catalog import Catalog
    from bcz_lib.dataset import select_episodes
    from bcz_lib.episodes import read_episode
    from bcz_lib.replay import LABELLINGS, retrace_table
    from bcz_lib.runs import stamp, write_json

    if not os.path.exists(args.catalog):
        raise SystemExit(f"no catalog at {args.catalog}: collect demos first (bcz reproduce --stage demos-21)")
    t0 = time.perf_counter()
    cat = Catalog(args.catalog, create=False)
    try:
        rows = select_episodes(cat, kind="expert", success=True, split=None)
    finally:
        cat.close()
    if not rows:
        raise SystemExit(f"{args.catalog} holds no successful expert demos to replay")
    pick = np.linspace(0, len(rows) - 1, min(int(args.episodes), len(rows))).round().astype(int)
    episodes = [read_episode(rows[i]["abspath"]) for i in pick]
    table = retrace_table(episodes, progress=not args.json)
    width = max(len(k) for k in table)
    print(f"{'labels replayed':<{width}}  success        final error")
    for name, r in table.items():
        print(f"{name:<{width}}  {100 * r['success']:5.1f}% ± {100 * r['std']:4.1f}  {100 * r['final_error_m']:6.2f} cm")
    doc = stamp({"command": "bcz bench labels " + " ".join(f"--{k} {v}" for k, v in
                                                            (("catalog", args.catalog), ("episodes", args.episodes))),
                 "catalog": args.catalog, "episode_ids": [int(rows[i]["id"]) for i in pick], "labellings": LABELLINGS,
                 "results": table, "wall_time_s": round(time.perf_counter() - t0, 1)})
    if args.out:
        write_json(args.out, doc)
        print(f"wrote {args.out}")
    return doc


def bench_oracle(tasks: list[str], episodes: int = 40, noise: float = 0.0, seed: int = 0,
                 distractors: int | str = 1) -> dict:
    """The oracle executed one label at a time (chapter 3): success per task over seeded layouts.

    Every step executes only the oracle's App. C label for the current state
    (plus N(0, ``noise``) metres per translation axis), as a perfect closed-loop
    learner of those labels would.
    """
    _setup_gl()
    from tqdm.auto import tqdm

    from bcz_lib.corrective import oracle_episode
    from bcz_lib.evaluate import wilson_interval

    out: dict = {"episodes": episodes, "noise": noise, "seed": seed, "distractors": distractors, "tasks": {}}
    rng = np.random.default_rng(seed)
    for task in tasks:
        seeds = [int(rng.integers(2**31 - 1)) for _ in range(episodes)]
        t0 = time.perf_counter()
        recs = [oracle_episode(task, s, robot=s % 12, distractors=distractors, noise=noise, trajectory_length=1)
                for s in tqdm(seeds, desc=task[:40], leave=False)]
        k = sum(r.success for r in recs)
        lo, hi = wilson_interval(k, episodes)
        out["tasks"][task] = {"success": k / episodes, "successes": k, "wilson_low": lo, "wilson_high": hi,
                              "mean_steps": float(np.mean([r.steps for r in recs])),
                              "wall_s": round(time.perf_counter() - t0, 1)}
        print(f"{task}: {k}/{episodes} [{lo:.0%}, {hi:.0%}]", flush=True)
    return out


def _oracle_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tasks", nargs="+", default=[DEFAULT_TASK], help="task sentences (pick skills)")
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--noise", type=float, default=0.0, help="std of executed translation noise, metres")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="also write the result JSON (with its command and commit) here")


def _oracle_main(args: argparse.Namespace) -> dict:
    from bcz_lib.tasks import get_task

    tasks = [get_task(t).sentence for t in args.tasks]
    result = bench_oracle(tasks, args.episodes, args.noise, args.seed)
    runs.write_result(args, result)
    return result


#: The paper's scale (§4, App. D): its robot episodes, and the multi-task policy's batch.
PAPER_EPISODES, PAPER_BATCH = 25_877, 4096


def _scale_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=int, default=9, help="episodes collected to time one (default 9)")
    p.add_argument("--width", type=int, default=32, help="policy base channels (default 32; 64 = the paper's)")
    p.add_argument("--steps", type=int, default=10, help="timed train steps of batch 32 (default 10)")
    p.add_argument("--out", default=None, help="write the result JSON here (stamped with its command and commit)")


def _scale_main(args: argparse.Namespace) -> dict:
    """What the paper's scale would cost, from one episode's and one training sample's cost measured here (the
    training rate is :func:`~bcz_lib.throughput.synthetic_train_throughput`'s, without the input pipeline: a
    lower bound on the time)."""
    from bcz_lib.commands.collect import bench_collect
    from bcz_lib.policy import PolicyConfig, set_threads
    from bcz_lib.throughput import synthetic_train_throughput

    collected = bench_collect(args.episodes, (1,))
    per_episode = 1.0 / collected["episodes_per_s"]["1"]  # wall s of one episode on one core
    threads = set_threads(None)
    rate = synthetic_train_throughput(PolicyConfig(width=args.width), 32, args.steps)  # samples/s, `threads` cores
    res = {"episode_s_one_core": round(per_episode, 3), "collect": collected, "width": args.width,
           "train_samples_per_s": round(rate, 1), "train_threads": threads,
           "paper_episodes": PAPER_EPISODES, "paper_batch": PAPER_BATCH,
           "paper_episodes_core_hours": round(PAPER_EPISODES * per_episode / 3600, 2),
           "hours_per_1000_steps_of_paper_batch": round(1000 * PAPER_BATCH / rate / 3600, 2)}
    print(f"one episode: {per_episode:.2f} s on one core ({collected['expert']} experts, "
          f"{collected['episodes']} timed); the paper's {PAPER_EPISODES:,} episodes: "
          f"{res['paper_episodes_core_hours']:.1f} core-hours (divide by the cores: `--backend ray`)")
    print(f"training (width {args.width}, 64 px, train steps on in-memory tensors: no loading or augmentation, a "
          f"ceiling): {rate:.0f} samples/s on {threads} threads; 1,000 steps of the "
          f"paper's batch of {PAPER_BATCH:,}: {res['hours_per_1000_steps_of_paper_batch']:.1f} h here (divide by the "
          f"processes: torchrun)")
    runs.write_result(args, res)
    return res


#: name -> (add arguments, run and return a JSON-able dict, help)
BENCHES: dict[str, tuple[Callable, Callable, str]] = {
    "env": (_env_args, _env_main, "env control steps/s with rendering vs the physics+render ceiling"),
    "stability": (_stability_args, _stability_main, "random actions across all tasks: NaN / unstable counts"),
    "collect": (_collect_args, _collect_main, "episodes/s and steps/s of `bcz collect` with 1 and 2 workers (ch 2)"),
    "infer": (_infer_args, _infer_main, "batch-1 latency (ms) of the policy's act() (ch 4; target <= 10 ms)"),
    "train": (_train_args, _train_main, "policy train-step samples/s on in-memory tensors, batch 32 (ch 4)"),
    "experts": (_experts_args, _experts_main, "scripted experts: success rate and length per task (ch 2)"),
    "labels": (_labels_args, _labels_main, "demos replayed from their labels: success per labelling (ch 3)"),
    "loader": (_loader_args, _loader_main, "training-set loader: samples/s and train steps fed by it vs synthetic (ch 3)"),
    "oracle": (_oracle_args, _oracle_main, "the oracle executed one App. C label at a time: success per task (ch 3)"),
    "learn": (learn_arguments, learn_main, "App. B's single-task check from nothing: demos, DAgger, training, 50 episodes"),
    "gate": (gate_arguments, gate_main, "a gating rule's false alarms on good drivers and misses on a policy (ch 5)"),
    "scale": (_scale_args, _scale_main, "one episode's and one training sample's cost here, and the paper's scale "
                                        "(25,877 episodes, batch 4,096) at those costs"),
}


def arguments(parser: argparse.ArgumentParser) -> None:
    """Sub-commands of ``bcz bench`` (one per entry of :data:`BENCHES`)."""
    sub = parser.add_subparsers(dest="bench", metavar="<benchmark>")
    for name, (add_args, _, help_text) in BENCHES.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
        add_args(p)


def main(args: argparse.Namespace) -> int:
    """Run the chosen benchmark; with ``--json`` its result is the last line."""
    if not getattr(args, "bench", None):
        print("usage: bcz bench {" + ",".join(BENCHES) + "} [--json] ...")
        return 2
    result = BENCHES[args.bench][1](args)
    if args.json:
        print(json.dumps(result))
    return 0
