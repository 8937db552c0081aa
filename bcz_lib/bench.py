"""``bcz bench``: speed and stability benchmarks of the simulator (chapter 1; paper App. B).

Sub-commands (each a ``(arguments, main, help)`` entry of :data:`BENCHES`; add
yours there):

* ``bcz bench env`` -- control steps per second of the environment with
  rendering at 64, 96 and 128 px, against the same-run *ceiling*: raw
  ``mj_step`` x substeps plus one render on the same model, i.e. what a step
  would cost with zero Python overhead. ``--json`` prints one JSON object as
  the last line with ``steps_per_s``, ``ceiling_steps_per_s`` and
  ``ratio_to_ceiling`` per size. Targets (DESIGN §5): ratio >= 0.8 and >= 80
  steps/s per core at 96 px. Figures are single-threaded ("per core"): the
  benchmark sets ``LP_NUM_THREADS=1`` for Mesa's software rasteriser unless
  you set it yourself.
* ``bcz bench stability --steps 10000`` -- random actions across all 128
  tasks (1 and 4-5 distractors alternating); counts non-finite states,
  unstable (exploding) states and objects that left the table.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Callable

import numpy as np

DEFAULT_TASK = "place the bottle in the ceramic bowl"


def _setup_gl() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("LP_NUM_THREADS", "1")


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
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        env_rate = steps / (time.perf_counter() - t0)
        m, d = env.model, mujoco.MjData(env.model)
        d.qpos[:], d.ctrl[:] = env.data.qpos, env.data.ctrl
        env.render_frame(size)
        t0 = time.perf_counter()
        for _ in range(steps):
            for _ in range(SUBSTEPS):
                mujoco.mj_step(m, d)
            env._camera.render(m, d, size, size)
        ceiling = steps / (time.perf_counter() - t0)
        env.close()
        key = str(size)
        out["steps_per_s"][key] = round(env_rate, 1)
        out["ceiling_steps_per_s"][key] = round(ceiling, 1)
        out["ratio_to_ceiling"][key] = round(env_rate / ceiling, 3)
    return out


def bench_stability(steps: int = 10_000, episode_steps: int = 40, seed: int = 0, image_size: int = 64,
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


#: name -> (add arguments, run and return a JSON-able dict, help)
BENCHES: dict[str, tuple[Callable, Callable, str]] = {
    "env": (_env_args, _env_main, "env control steps/s with rendering vs the physics+render ceiling"),
    "stability": (_stability_args, _stability_main, "random actions across all tasks: NaN / unstable counts"),
}


def cli_arguments(parser: argparse.ArgumentParser) -> None:
    """Sub-commands of ``bcz bench`` (one per entry of :data:`BENCHES`)."""
    sub = parser.add_subparsers(dest="bench", metavar="<benchmark>")
    for name, (add_args, _, help_text) in BENCHES.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
        add_args(p)


def cli_main(args: argparse.Namespace) -> int:
    """Run the chosen benchmark; with ``--json`` its result is the last line."""
    if not getattr(args, "bench", None):
        print("usage: bcz bench {" + ",".join(BENCHES) + "} [--json] ...")
        return 2
    result = BENCHES[args.bench][1](args)
    if args.json:
        print(json.dumps(result))
    return 0
