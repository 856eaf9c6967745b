"""Data-parallel training with torch DistributedDataParallel, in processes started by torchrun.

    torchrun --nproc-per-node 2 -m vo_model.train --data DIR --out DIR ...

torchrun sets RANK, WORLD_SIZE and LOCAL_RANK in each process; `init_from_env` joins the process
group (gloo on the CPU, nccl on CUDA, where rank r takes GPU LOCAL_RANK). Every rank holds the
same collection and draws the same per-epoch permutation and per-step randomness (modality
subset, mirror mask) from the seed, and takes its own contiguous part of each global batch
(`rank_part`): this is what a DistributedSampler does, with the global batch size kept, so a run
on N processes takes the same optimisation steps on the same samples as one process would, and
its loss curve has the same shape (equal up to float reduction order when the loss is a
per-sample mean; the inverse-consistency term is averaged per rank).
Only rank 0 writes the log and checkpoints.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import timedelta

import numpy as np
import torch
import torch.distributed as dist

__all__ = ["DistContext", "context_from_env", "init_from_env", "shutdown", "rank_part",
           "mean_over_ranks", "decision_of_rank0"]

# Rank 0 validates and writes checkpoints while the other ranks wait in their next collective;
# a validation pass on a large set on the CPU can take longer than the default timeout.
PROCESS_GROUP_TIMEOUT = timedelta(hours=2)


@dataclass(frozen=True)
class DistContext:
    """This process's place in the job (a single process: rank 0 of 1)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str = ""  # "gloo" or "nccl" once the process group is up, "" for a single process

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0: the process that logs, validates and saves."""
        return self.rank == 0


def _env_int(name: str, default: int) -> int:
    text = os.environ.get(name)
    if text is None:
        return default
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"environment variable {name}={text!r} is not an integer") from None


def context_from_env() -> DistContext:
    """RANK / WORLD_SIZE / LOCAL_RANK as torchrun sets them (absent: a single process)."""
    world = _env_int("WORLD_SIZE", 1)
    rank = _env_int("RANK", 0)
    if world < 1 or not 0 <= rank < world:
        raise ValueError(f"RANK={rank} and WORLD_SIZE={world} do not describe a process of the job")
    return DistContext(rank=rank, world_size=world, local_rank=_env_int("LOCAL_RANK", rank))


def init_from_env(device: str) -> tuple[DistContext, str]:
    """Join the process group when started by torchrun; returns the context and the device this
    rank trains on ("cuda" becomes "cuda:LOCAL_RANK")."""
    ctx = context_from_env()
    if not ctx.enabled:
        return ctx, device
    cuda = str(device).startswith("cuda")
    if cuda:
        if not torch.cuda.is_available():
            raise ValueError(f"--device {device}: CUDA is not available on this machine")
        device = f"cuda:{ctx.local_rank}"
        torch.cuda.set_device(device)
    backend = "nccl" if cuda else "gloo"
    dist.init_process_group(backend, timeout=PROCESS_GROUP_TIMEOUT)
    return DistContext(ctx.rank, ctx.world_size, ctx.local_rank, backend), device


def shutdown(ctx: DistContext) -> None:
    """Wait for every rank, then leave the process group."""
    if ctx.enabled and dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()


def rank_part(values: np.ndarray, ctx: DistContext) -> np.ndarray:
    """This rank's contiguous part of a global batch (its length must divide by world_size)."""
    n = len(values)
    if n % ctx.world_size:
        raise ValueError(f"a batch of {n} does not split evenly over {ctx.world_size} processes")
    per = n // ctx.world_size
    return values[ctx.rank * per:(ctx.rank + 1) * per]


def mean_over_ranks(values: dict[str, float], ctx: DistContext, device: str | torch.device) -> dict[str, float]:
    """The mean of each value over all ranks (the values themselves for a single process)."""
    if not ctx.enabled:
        return dict(values)
    keys = sorted(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return {k: float(v) / ctx.world_size for k, v in zip(keys, t.tolist())}


def decision_of_rank0(flag: bool, ctx: DistContext, device: str | torch.device) -> bool:
    """Rank 0's `flag` on every rank, so that all ranks stop at the same step."""
    if not ctx.enabled:
        return flag
    t = torch.tensor([1 if flag else 0], dtype=torch.int32, device=device)
    dist.broadcast(t, src=0)
    return bool(t.item())
