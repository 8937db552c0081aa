"""Training on several processes: ``torchrun`` and DistributedDataParallel (chapter 4's ``bcz train``; paper App. D).

The paper trained its policy with batches of 4,096 states on many accelerators.
``bcz train`` does the same on any number of processes: ``torchrun
--nproc_per_node N -m bcz_lib.commands train ...`` starts ``N`` copies of it,
which read ``torchrun``'s environment (:func:`context`) and then:

1. **Draw the same global batch.** Every process runs the same
   :class:`~bcz_lib.batches.Loader` (batch ``k`` is a pure function of the seed
   and ``k``), so the global batch is exactly the single-process one, and
   process ``i`` keeps its rows ``i, i + N, i + 2N, ...`` (:func:`shard_batch`:
   every process gets its share of rows drawn by any quota, such as the
   HG-DAgger take-over states that come last in a batch).
2. **Average the gradients.** The policy is wrapped in
   :class:`~torch.nn.parallel.DistributedDataParallel` (:func:`wrap`): after
   ``backward`` every process holds the mean of the processes' gradients, and
   all of them take the same Adam step. The communication is ``gloo`` on the
   CPU and ``nccl`` on GPUs (``--device cuda``: process ``i`` of a machine
   uses its GPU ``i``).
3. **One writer.** Only process 0 (:attr:`Context.lead`) writes the run
   folder: the config, the metrics (each step's loss averaged over the
   processes, :func:`mean_over_processes`), checkpoints and the policy. A
   resumed run is read by every process from the same checkpoint. A Ctrl-C
   stops every process after the same step (:func:`any_process`), so the
   checkpoint of that step is whole.

What differs from one process with the same global batch: on the CPU,
batch norm normalises each process's rows by their own statistics (on GPUs
the batch-norm layers are made ``SyncBatchNorm``, which torch offers only
there), and the masked mean of the loss is taken
per process before the average. So the loss curve matches a single process
closely but not bit for bit; ``tests/test_distributed.py`` measures how
closely.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from datetime import timedelta
from typing import Any

import torch

DEVICES: tuple[str, ...] = ("cpu", "cuda")


@dataclass(frozen=True)
class Context:
    """Where this process stands: its ``rank`` of ``world`` processes, and the ``device`` it trains on."""

    rank: int = 0
    world: int = 1
    device: torch.device = torch.device("cpu")
    started_group: bool = False  # this process initialised the process group (and so closes it)

    @property
    def lead(self) -> bool:
        """Process 0: the one that writes the run folder."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1


def context(device: str = "cpu") -> Context:
    """This process's :class:`Context`, from ``torchrun``'s ``RANK`` / ``WORLD_SIZE`` / ``LOCAL_RANK``.

    Without them, one process (rank 0 of 1). With ``WORLD_SIZE`` > 1 the
    process group is initialised (``gloo`` on the CPU, ``nccl`` on CUDA).
    ``device="cuda"`` takes the machine's GPU ``LOCAL_RANK``; it is an error
    where no GPU exists.
    """
    if device not in DEVICES:
        raise ValueError(f"device must be one of {DEVICES}, got {device!r}")
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if device == "cuda":
        if not torch.cuda.is_available():
            raise ValueError("--device cuda: this machine has no CUDA GPU (torch.cuda.is_available() is False); "
                             "train on the CPU (--device cpu) or install a CUDA build of torch where a GPU exists")
        torch.cuda.set_device(local)
        dev = torch.device("cuda", local)
    else:
        dev = torch.device("cpu")
    started = False
    if world > 1 and not torch.distributed.is_initialized():
        if "MASTER_ADDR" not in os.environ:
            raise ValueError(f"WORLD_SIZE={world} is set but MASTER_ADDR is not: start several processes with "
                             f"`torchrun --nproc_per_node N -m bcz_lib.commands train ...`, or unset WORLD_SIZE")
        # a process that fails (in rank 0's checkpoint, say) frees the others in minutes, not gloo's half hour
        torch.distributed.init_process_group("nccl" if device == "cuda" else "gloo", timeout=timedelta(minutes=10))
        started = True
    return Context(rank, world, dev, started)


def check_batch(batch_size: int, ctx: Context) -> None:
    """Each process takes an equal share of the global batch: ``batch_size`` must divide by the processes."""
    if batch_size % ctx.world:
        raise ValueError(f"batch size {batch_size} does not split over {ctx.world} processes: use a multiple of "
                         f"{ctx.world} (every process trains on batch_size / processes states of the global batch)")


def wrap(model: torch.nn.Module, ctx: Context) -> torch.nn.Module:
    """``model`` on ``ctx.device``, wrapped in DistributedDataParallel when there are several processes.

    The returned module is the one to call in training; checkpoints, validation and
    evaluation use ``model`` itself.
    """
    model.to(ctx.device)
    if not ctx.distributed:
        return model
    from torch.nn.parallel import DistributedDataParallel

    if ctx.device.type == "cuda":  # GPUs can share batch-norm statistics over the whole global batch
        torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
        return DistributedDataParallel(model, device_ids=[ctx.device.index])
    return DistributedDataParallel(model)


def shard_batch(batch: Any, ctx: Context) -> Any:
    """This process's rows ``rank, rank + world, ...`` of a global :class:`~bcz_lib.batches.Batch`, on ``ctx.device``."""
    rows = slice(ctx.rank, None, ctx.world)
    move = lambda t: t[rows].to(ctx.device, non_blocking=True)  # noqa: E731
    return replace(batch, images=move(batch.images), embedding=move(batch.embedding), targets=move(batch.targets),
                   mask=move(batch.mask), task_id=move(batch.task_id), index=move(batch.index))


def mean_over_processes(values: dict[str, float], ctx: Context) -> dict[str, float]:
    """Each value averaged over the processes (the step's loss as the whole global batch saw it)."""
    if not ctx.distributed:
        return values
    keys = sorted(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=ctx.device)
    torch.distributed.all_reduce(t)
    return {k: float(v) / ctx.world for k, v in zip(keys, t.tolist())}


def any_process(flag: bool, ctx: Context) -> bool:
    """True when ``flag`` is true in any process (all of them call this at the same point of a step)."""
    if not ctx.distributed:
        return bool(flag)
    t = torch.tensor([1.0 if flag else 0.0], device=ctx.device)
    torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MAX)
    return bool(t.item() > 0)


def close(ctx: Context) -> None:
    """Leave the process group this process started (a no-op otherwise)."""
    if ctx.started_group and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()


__all__ = ["Context", "DEVICES", "any_process", "check_batch", "close", "context", "mean_over_processes", "shard_batch", "wrap"]
