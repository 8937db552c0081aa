"""One pool of simulator workers for every collection (chapters 2, 5 and 6; paper §4, App. B).

BC-Z's data came from three kinds of sessions -- expert teleoperation, human
videos and shared autonomy (§4) -- and all three are collected here the same
way: a seeded schedule of jobs (one episode, or one recording), run by
``workers`` processes that each write their files atomically, while the parent
alone writes the catalog as each job finishes. This module is that pool, used
by :func:`bcz_lib.collect.collect` (``bcz collect``),
:func:`bcz_lib.human_videos.collect_human_videos` (``bcz human-videos``) and
:func:`bcz_lib.shared_autonomy.collect_iteration` (HG-DAgger's rollouts):

* :func:`run_jobs`: run ``worker(job)`` for every job, in-process for one
  worker or in a pool of spawned processes, and hand each result to the parent's
  ``record`` as it arrives; ``backend="ray"`` schedules the same jobs as Ray
  tasks instead (:func:`ray_session`: a local Ray instance, or a cluster's
  ``address``), for collections larger than one machine;
* :func:`init_worker` and :func:`warm`: what every spawned worker does first
  (headless GL, one thread each, die with the parent; the simulator imported),
  so that start-up is timed apart from collection;
* :func:`shared_camera`: the one offscreen camera a worker process reuses for
  every episode it runs;
* :func:`remove_debris`: delete the temporary files a killed writer left behind.

Which job runs where never changes a result: every job is a pure function of
its seeds, so a collection is the same with 1 worker or 8, or on a Ray cluster.
On a cluster, the output folder must be on storage every node mounts at the
same path (the workers write the episode files; the parent the catalog).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from bcz_lib.episodes import is_temp_file


#: What a worker process sets (unless the caller has) before it imports the simulator: headless GL, one thread.
WORKER_ENV = {"MUJOCO_GL": "egl", "LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def init_worker() -> None:
    """A spawned worker's set-up: headless GL, one thread, and exit when the parent dies (even by ``SIGKILL``)."""
    for key, value in WORKER_ENV.items():
        os.environ.setdefault(key, value)
    if sys.platform.startswith("linux"):  # die with the parent, even when it is SIGKILLed
        try:
            import ctypes
            import signal

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
            if os.getppid() == 1:  # the parent is already gone
                os._exit(1)
        except OSError:
            pass


def warm(_: int) -> int:
    """Import the simulator in a fresh worker (timed as start-up, not as collection); the worker's pid."""
    import bcz_lib.sim.env  # noqa: F401
    import bcz_lib.teleop  # noqa: F401

    time.sleep(0.05)  # so that every worker receives one warm-up call
    return os.getpid()


_CAMERA: Any = None


def shared_camera() -> Any:
    """One offscreen camera (one GL context) per process, reused by every episode it runs.

    A fresh GL context per episode costs about 0.2 s of context and scene
    upload on Mesa's software GL; sharing one makes episode start-up ~0.05 s.
    """
    global _CAMERA
    if _CAMERA is None:
        from bcz_lib.sim.render import Camera

        _CAMERA = Camera(cache_size=8)
    return _CAMERA


def remove_debris(folder: str | os.PathLike) -> None:
    """Delete the temporary files a killed writer left in ``folder`` (:func:`bcz_lib.episodes.write_episode`)."""
    for p in Path(folder).iterdir():
        if is_temp_file(p):
            p.unlink(missing_ok=True)


BACKENDS: tuple[str, ...] = ("local", "ray")
#: A Ray worker's environment: a local worker's (:data:`WORKER_ENV`), and one torch thread (it may load a policy).
RAY_ENV = {**WORKER_ENV, "BCZ_TORCH_THREADS": "1"}


def ray_session(address: str | None = None, num_cpus: int | None = None) -> Any:
    """Connect to Ray: the cluster at ``address`` (``ray://host:10001`` or ``auto``), else a local instance
    with ``num_cpus`` CPUs. Returns the ``ray`` module; an error names the extra to install."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("--backend ray needs Ray: pip install -e '.[ray]'") from None
    if not ray.is_initialized():
        env = {k: os.environ.get(k, v) for k, v in RAY_ENV.items()}  # defaults, as init_worker sets them
        kw: dict[str, Any] = {"runtime_env": {"env_vars": env}, "log_to_driver": False}
        if address is not None:
            ray.init(address=address, **kw)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, **kw)
    return ray


def add_backend_arguments(parser: Any) -> None:
    """``--backend local|ray`` and ``--address`` (``bcz collect``, ``bcz eval``)."""
    parser.add_argument("--backend", choices=BACKENDS, default="local",
                        help="local: this machine's worker processes (default); ray: Ray tasks, on a local Ray "
                             "instance with --workers CPUs, or on the cluster at --address (pip install -e '.[ray]')")
    parser.add_argument("--address", default=None,
                        help="--backend ray: the cluster to join (e.g. ray://head:10001, or auto inside one); "
                             "its nodes must all mount the output folder")


def _call(worker: Callable[[Any], tuple], job: Any) -> tuple:
    return worker(job)


def run_ray_jobs(jobs: Sequence[Any], worker: Callable[[Any], tuple], record: Callable[..., None],
                 workers: int | None = None, address: str | None = None) -> tuple[int, float, float, float]:
    """:func:`run_jobs` on Ray: one task (1 CPU) per job; ``record(*result)`` in the parent as each finishes."""
    t_start = time.perf_counter()
    ray = ray_session(address, workers)
    task = ray.remote(num_cpus=1)(_call)
    startup = time.perf_counter() - t_start
    t0, parent_cpu0 = time.perf_counter(), time.process_time()
    pending = [task.remote(worker, job) for job in jobs]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        record(*ray.get(done[0]))
    n = int(ray.cluster_resources().get("CPU", 1))
    return n, startup, time.perf_counter() - t0, time.process_time() - parent_cpu0


def run_jobs(jobs: Sequence[Any], worker: Callable[[Any], tuple], record: Callable[..., None],
             workers: int, backend: str = "local", address: str | None = None) -> tuple[int, float, float, float]:
    """Run ``worker(job)`` for every job and ``record(*result)`` as each finishes (chapters 2, 5 and 6).

    One worker runs in-process; more run in a pool of spawned processes,
    warmed first (imports done, EGL ready) so start-up is measured apart.
    ``backend="ray"``: Ray tasks instead (:func:`run_ray_jobs`; ``address``: a
    cluster, else a local instance with ``workers`` CPUs).
    Returns ``(workers used, start-up s, elapsed s, parent CPU s)``; with one
    worker the parent's CPU includes the work itself.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "ray":
        return run_ray_jobs(jobs, worker, record, workers, address)
    t_start = time.perf_counter()
    n_workers = max(1, min(int(workers), len(jobs)))
    if n_workers == 1:
        startup = 0.0
        t0 = time.perf_counter()
        parent_cpu0 = time.process_time()
        for job in jobs:
            record(*worker(job))
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(n_workers, initializer=init_worker) as pool:
            pool.map(warm, range(n_workers), chunksize=1)
            startup = time.perf_counter() - t_start
            t0 = time.perf_counter()
            parent_cpu0 = time.process_time()
            for result in pool.imap_unordered(worker, jobs, chunksize=1):
                record(*result)
    return n_workers, startup, time.perf_counter() - t0, time.process_time() - parent_cpu0


__all__ = ["BACKENDS", "RAY_ENV", "WORKER_ENV", "add_backend_arguments", "init_worker", "ray_session", "remove_debris", "run_jobs", "run_ray_jobs",
           "shared_camera", "warm"]
