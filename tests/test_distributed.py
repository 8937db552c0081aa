"""`bcz train` under torchrun (issue 23; :mod:`bcz_lib.distributed`): two CPU processes, gloo, one global batch.

Two processes share a batch of 8 states, 4 each, and average their gradients.
Their loss curve is set beside one process trained on the same batch of 8,
and one trained on 4: the stated tolerance is that every one of the 10 steps
is within 5% of the single process with the same global batch and the mean
within 2%, while the half-batch run is off by more than twice the two
processes' mean. (Not bit for bit: batch norm normalises each process's rows
by their own statistics on the CPU, see the module's docstring.)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from bcz_lib import distributed  # noqa: E402
from bcz_lib.batches import Batch  # noqa: E402
from bcz_lib.collect import collect  # noqa: E402
from bcz_lib.commands import main  # noqa: E402
from bcz_lib.train import read_metrics  # noqa: E402

FLAGS = ("--include-failures", "--conditioning", "onehot", "--width", "8", "--image-size", "32", "--steps", "10",
         "--lr", "3e-4", "--seed", "0", "--val-fraction", "0.34", "--val-every", "0", "--checkpoint-every", "0",
         "--threads", "1", "--no-progress")


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    out = tmp_path_factory.mktemp("ddp") / "demos"
    collect(["pick up the ceramic cup", "knock the bottle over"], 3, out, seed=1, expert="stand-in", max_steps=12,
            image_size=32, progress=False)
    return str(out)


def _losses(run_dir) -> np.ndarray:
    return np.array([r["loss"] for r in read_metrics(run_dir, "train")])


def test_two_processes_follow_one_process_with_the_same_global_batch(catalog, tmp_path):
    for name, batch in (("one", "8"), ("half", "4")):
        assert main(["train", "--catalog", catalog, *FLAGS, "--batch-size", batch, "--out", str(tmp_path / name)]) == 0
    proc = _torchrun("train", "--catalog", catalog, *FLAGS, "--batch-size", "8", "--val-every", "5",
                     "--checkpoint-every", "5", "--out", str(tmp_path / "two"))
    assert proc.stdout.count("trained 10/10 steps") == 1  # process 0 reports; the other is quiet
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == ["checkpoint.json", "checkpoints", "config.json",
                                                                     "metrics.jsonl", "policy.safetensors", "run.json"]
    assert [r["step"] for r in read_metrics(tmp_path / "two", "val")] == [5, 10]  # validated by process 0
    run = json.loads((tmp_path / "two" / "run.json").read_text())
    assert run["processes"] == 2 and run["status"] == "finished" and (tmp_path / "two" / "policy.safetensors").is_file()
    one, two, half = (_losses(tmp_path / n) for n in ("one", "two", "half"))
    assert len(one) == len(two) == len(half) == 10
    off_two, off_half = np.abs(two - one) / one, np.abs(half - one) / one
    assert off_two.max() < 0.05 and off_two.mean() < 0.02, off_two
    assert off_half.mean() > 2 * off_two.mean(), (off_half, off_two)
    # resumed on two processes, it continues exactly as two processes straight through
    _torchrun("train", "--resume", str(tmp_path / "two"), "--steps", "13")
    _torchrun("train", "--catalog", catalog, *FLAGS, "--batch-size", "8", "--steps", "13",
              "--out", str(tmp_path / "straight"))
    assert np.array_equal(_losses(tmp_path / "two"), _losses(tmp_path / "straight"))


def _torchrun(*argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "BCZ_TORCH_THREADS": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                           "-m", "bcz_lib.commands", *argv], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_one_process_context_shards_and_checks():
    ctx = distributed.context()
    assert (ctx.rank, ctx.world, ctx.lead, ctx.distributed) == (0, 1, True, False)
    assert distributed.mean_over_processes({"loss": 2.5}, ctx) == {"loss": 2.5}
    model = torch.nn.Linear(2, 2)
    assert distributed.wrap(model, ctx) is model
    b = Batch(images=torch.arange(8.0).reshape(8, 1), embedding=torch.zeros(8, 3), targets=torch.zeros(8, 2, 7),
              mask=torch.ones(8, 2, dtype=torch.bool), task_id=torch.arange(8), index=torch.arange(8))
    second = distributed.shard_batch(b, distributed.Context(rank=1, world=2))
    assert second.task_id.tolist() == [1, 3, 5, 7] and second.images.shape == (4, 1)  # every other row
    assert distributed.shard_batch(b, ctx).task_id.tolist() == list(range(8))
    distributed.check_batch(8, distributed.Context(world=2))
    with pytest.raises(ValueError, match="does not split over 3 processes"):
        distributed.check_batch(8, distributed.Context(world=3))
    with pytest.raises(ValueError, match="device must be one of"):
        distributed.context("tpu")
    with pytest.MonkeyPatch.context() as mp:  # WORLD_SIZE left over in a shell, without torchrun
        mp.setenv("WORLD_SIZE", "2")
        mp.delenv("MASTER_ADDR", raising=False)
        with pytest.raises(ValueError, match="start several processes with `torchrun"):
            distributed.context()
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA GPU"):
            distributed.context("cuda")
