"""Collection and evaluation as Ray tasks (issue 23; :func:`bcz_lib.pool.run_ray_jobs`, :func:`bcz_lib.evaluate.evaluate_on_ray`).

A local Ray instance with 2 CPUs, started by the test and shut down after it:
the same collection and the same evaluation as the local process pool, for the
same seeds. Skipped where Ray is not installed (it is the optional extra
``[ray]``; ``[dev]`` installs it, so CI runs these).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

ray = pytest.importorskip("ray")

from bcz_lib.catalog import Catalog  # noqa: E402
from bcz_lib.collect import collect  # noqa: E402
from bcz_lib.episodes import read_episode  # noqa: E402
from bcz_lib.evaluate import evaluate_on_ray, evaluate_policy  # noqa: E402
from bcz_lib.policy import Policy, PolicyConfig, save_policy  # noqa: E402

TASKS = ["pick up the ceramic cup", "knock the bottle over"]


@pytest.fixture(scope="module")
def local_ray():
    from bcz_lib.pool import ray_session

    yield ray_session(num_cpus=2)
    ray.shutdown()


def _rows(out) -> list[tuple]:
    cat = Catalog(out / "catalog.sqlite", create=False)
    try:
        return [tuple(r.values()) for r in cat.query("SELECT path, task, split, success, length FROM episodes "
                                                     "ORDER BY path").dicts()]
    finally:
        cat.close()


def test_ray_collects_the_same_episodes_as_the_local_pool(local_ray, tmp_path):
    kw = dict(seed=3, expert="stand-in", max_steps=10, image_size=32, progress=False)
    collect(TASKS, 2, tmp_path / "local", **kw)
    res = collect(TASKS, 2, tmp_path / "ray", backend="ray", workers=2, **kw)
    assert res.collected == 4 and _rows(tmp_path / "local") == _rows(tmp_path / "ray")
    for path, *_ in _rows(tmp_path / "local"):
        a, b = read_episode(tmp_path / "local" / path), read_episode(tmp_path / "ray" / path)
        assert np.array_equal(a.images, b.images) and np.array_equal(a.actions, b.actions)
    from bcz_lib.collect import CollectArgumentsError

    with pytest.raises(CollectArgumentsError, match="--backend must be one of"):
        collect(TASKS, 1, tmp_path / "bad", backend="slurm", **kw)
    assert not (tmp_path / "bad").exists()  # refused before any folder or catalog is made


def test_ray_evaluates_each_task_as_one_process_would(local_ray, tmp_path):
    import torch

    torch.manual_seed(0)
    policy = Policy(PolicyConfig(width=4, image_size=32, embedding_dim=100)).eval()
    ckpt = save_policy(tmp_path / "policy.safetensors", policy)
    kw = dict(episodes=2, conditioning="onehot", image_size=32, n_envs=1, max_steps=8, seed=5)
    one = evaluate_policy(policy, TASKS, **kw)
    spread = evaluate_on_ray(ckpt, TASKS, **kw)
    assert spread.config["backend"] == "ray" and list(spread.tasks) == list(one.tasks) == TASKS
    assert [e.to_dict() for e in spread.episodes] == [e.to_dict() for e in one.episodes]
    assert spread.env_steps == one.env_steps and spread.summary() == one.summary()
