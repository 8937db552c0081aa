"""What a training step of the policy costs, and what this CPU can do (chapter 4; ``bcz bench train``).

Three measurements, made in the same process so that their ratio means something
on a shared, noisy machine:

1. :func:`synthetic_train_throughput` -- train-step samples/s on in-memory
   tensors (forward, App. D's loss, backward, Adam): the ceiling for the real
   data pipeline (``bcz bench loader`` divides its own samples/s by it).
2. :func:`train_flops_per_sample` -- the floating-point operations one training
   sample costs: twice the multiply-adds of every convolution and linear layer
   of the forward pass, times 3 for forward plus backward (the usual rule: the
   backward pass costs about twice the forward).
3. :func:`matmul_gflops` -- what a large fp32 matrix product reaches on the same
   threads: the compute ceiling a convolutional network's training can approach.

``samples/s x FLOPs/sample / ceiling`` is the share of the CPU's arithmetic the
training loop uses (issue: "training throughput towards the CPU's limit").
"""

from __future__ import annotations

import time

import torch
from torch import nn

from bcz_lib.policy import Policy, PolicyConfig, bc_loss

BACKWARD_FACTOR = 3.0  # forward + backward ~ 3x the forward's arithmetic


def synthetic_train_throughput(config: PolicyConfig = PolicyConfig(), batch: int = 32, steps: int = 10,
                               warmup: int = 2, seed: int = 0, lr: float = 1e-3,
                               memory_format: torch.memory_format = torch.channels_last) -> float:
    """Train-step samples/s on fixed in-memory tensors: the ceiling for the real data pipeline.

    One step = forward on float ``(batch, 3, S, S)`` images already at the model's
    size + :func:`bc_loss` + backward + Adam; no data loading, no augmentation.
    The loader benchmark divides its own samples/s by this.
    """
    from bcz_lib.policy import MIN_CHANNELS_LAST_WIDTH

    if memory_format == torch.channels_last and config.width < MIN_CHANNELS_LAST_WIDTH:
        raise ValueError(f"a width-{config.width} network cannot be timed channels-last (oneDNN's NHWC kernels "
                         f"corrupt memory below {MIN_CHANNELS_LAST_WIDTH} channels); pass --width "
                         f"{MIN_CHANNELS_LAST_WIDTH} or more")
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    model = Policy(config).set_memory_format(memory_format).train()
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    s, L = config.image_size, config.trajectory_length
    images = torch.rand(batch, 3, s, s, generator=g)
    z = torch.randn(batch, config.embedding_dim, generator=g)
    targets = torch.cat([torch.randn(batch, L, 6, generator=g) * 0.02,
                         torch.randint(0, 2, (batch, L, 1), generator=g).float()], dim=-1)
    mask = torch.ones(batch, L, dtype=torch.bool)

    def step() -> None:
        opt.zero_grad(set_to_none=True)
        bc_loss(model(images, z), targets, mask)["loss"].backward()
        opt.step()

    for _ in range(warmup):
        step()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return batch * steps / (time.perf_counter() - t0)


def train_flops_per_sample(config: PolicyConfig = PolicyConfig()) -> float:
    """FLOPs of one training sample of a :class:`~bcz_lib.policy.Policy` with ``config`` (see the module docstring).

    Counts the convolutions and linear layers (batch norm, activations and the
    optimiser are a few per cent and left out), by running one forward pass with hooks.
    """
    model = Policy(config).eval()
    macs = [0]

    def count(module: nn.Module, inputs: tuple, output: torch.Tensor) -> None:
        if isinstance(module, nn.Conv2d):
            per_output = module.in_channels // module.groups * module.kernel_size[0] * module.kernel_size[1]
            macs[0] += output[0].numel() * per_output
        elif isinstance(module, nn.Linear):
            macs[0] += output[0].numel() * module.in_features

    hooks = [m.register_forward_hook(count) for m in model.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
    try:
        with torch.no_grad():
            s = config.image_size
            model(torch.zeros(1, 3, s, s), torch.zeros(1, config.embedding_dim) if config.film else None)
    finally:
        for h in hooks:
            h.remove()
    return 2.0 * macs[0] * BACKWARD_FACTOR


def matmul_gflops(n: int = 2048, repeats: int = 5) -> float:
    """GFLOP/s of the best of ``repeats`` fp32 ``n x n`` matrix products on this process's torch threads."""
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(n, n, generator=g), torch.randn(n, n, generator=g)
    a @ b  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2.0 * n**3 / best / 1e9


__all__ = ["BACKWARD_FACTOR", "matmul_gflops", "synthetic_train_throughput", "train_flops_per_sample"]
