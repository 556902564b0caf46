"""Multi-process data-parallel training through ``torch.distributed`` (torchrun-compatible).

Launch as usual; ``train_policy`` finds the launcher's environment (RANK, WORLD_SIZE,
LOCAL_RANK, MASTER_ADDR, MASTER_PORT) and joins the process group itself::

    torchrun --standalone --nproc_per_node 2 .venv/bin/mavp train DATA --policy dp ...

Backend: gloo on the CPU, nccl on CUDA (one GPU per process, ``cuda:LOCAL_RANK``). How the
work is split: every rank draws the same global batch of ``batch_size`` samples (same seed,
same generator), keeps its ``batch_size / world_size`` slice, and DistributedDataParallel
averages the gradients, so the optimiser sees the gradient of the whole batch. Noise that the
objective draws (diffusion timesteps and noise, ACT's latent) comes from a per-rank generator.
Only rank 0 writes the run folder.
"""

from __future__ import annotations

import atexit
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class DistContext:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    def shard(self, batch_size: int) -> slice:
        """This rank's slice of a global batch."""
        if batch_size % self.world_size:
            raise ValueError(f"batch_size={batch_size} is not divisible by the "
                             f"{self.world_size} training processes")
        n = batch_size // self.world_size
        return slice(self.rank * n, (self.rank + 1) * n)

    def device(self, requested: str) -> torch.device:
        """cuda -> cuda:LOCAL_RANK when several processes share a machine."""
        if self.enabled and requested == "cuda":
            return torch.device("cuda", self.local_rank)
        return torch.device(requested)


def setup(device: str) -> DistContext:
    """Join (or find) the process group the launcher describes; a single process otherwise."""
    if dist.is_available() and dist.is_initialized():
        return DistContext(dist.get_rank(), dist.get_world_size(),
                           int(os.environ.get("LOCAL_RANK", 0)))
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistContext()
    if not dist.is_available():
        raise RuntimeError(f"WORLD_SIZE={world} but this torch build lacks torch.distributed")
    backend = "nccl" if device.startswith("cuda") else "gloo"
    dist.init_process_group(backend)  # env:// rendezvous, from the launcher's variables
    # Kept until the process exits: a second train_policy call in the same processes (a
    # resume) reuses it; re-creating a group against torchrun's store hangs.
    atexit.register(_destroy)
    return DistContext(dist.get_rank(), dist.get_world_size(),
                       int(os.environ.get("LOCAL_RANK", 0)))


def _destroy() -> None:
    if dist.is_initialized():
        dist.destroy_process_group()


def barrier(ctx: DistContext) -> None:
    if ctx.enabled:
        dist.barrier()


class LossModule(nn.Module):
    """forward(batch, generator) = policy.compute_loss(...): DDP syncs gradients only for what
    runs through its own forward."""

    def __init__(self, policy: nn.Module):
        super().__init__()
        self.policy = policy

    def forward(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        return self.policy.compute_loss(batch, generator)


def loss_fn(model: nn.Module, ctx: DistContext, device: torch.device):
    """The callable that computes the training losses: DDP-wrapped when distributed."""
    if not ctx.enabled:
        return model.compute_loss
    ids = [device.index] if device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(LossModule(model), device_ids=ids)


def gather_states(ctx: DistContext, state: torch.Tensor) -> list[torch.Tensor]:
    """Every rank's generator state (uint8, equal lengths), in rank order."""
    if not ctx.enabled:
        return [state]
    out = [torch.empty_like(state) for _ in range(ctx.world_size)]
    dist.all_gather(out, state.contiguous())
    return out
