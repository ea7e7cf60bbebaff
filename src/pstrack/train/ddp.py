"""Multi-process training helpers (PyTorch DDP under ``torchrun``).

``torchrun --nproc_per_node N -m pstrack.cli train ...`` starts N processes with ``RANK``,
``WORLD_SIZE`` and ``LOCAL_RANK`` set; :func:`init_distributed` joins them (NCCL on CUDA,
gloo on CPU). Without those variables everything here is a no-op for one process.
Rank 0 writes every file; the other ranks only train.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class DistInfo:
    """Where this process sits: ``rank`` of ``world`` processes, ``local_rank`` on its machine."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1


def env_dist_info() -> DistInfo:
    """The :class:`DistInfo` that ``torchrun``'s environment variables describe."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    return DistInfo(int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0")))


def init_distributed(device: str) -> tuple[DistInfo, bool]:
    """Join the process group when launched by ``torchrun`` (``device`` ``'cuda'`` -> NCCL and
    this process's GPU ``cuda:LOCAL_RANK``; ``'cpu'`` -> gloo). Returns the :class:`DistInfo`
    and whether this call created the group (then :func:`shutdown` should end it)."""
    info = env_dist_info()
    created = False
    if info.distributed and not dist.is_initialized():
        if device.startswith("cuda"):
            torch.cuda.set_device(info.local_rank)
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
        created = True
    return info, created


def shutdown() -> None:
    """Leave the process group, if one was joined."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def barrier() -> None:
    """Wait for every process (no-op for one process)."""
    if dist.is_available() and dist.is_initialized():
        dist.barrier()


def mean_over_ranks(values: torch.Tensor) -> torch.Tensor:
    """Element-wise mean of ``values`` over all processes (``values`` itself for one process)."""
    if dist.is_available() and dist.is_initialized():
        values = values.clone()
        dist.all_reduce(values, op=dist.ReduceOp.SUM)
        values /= dist.get_world_size()
    return values


def gather_objects(obj) -> list:
    """Every process's ``obj`` (picklable), in rank order; ``[obj]`` for one process."""
    if dist.is_available() and dist.is_initialized():
        out = [None] * dist.get_world_size()
        dist.all_gather_object(out, obj)
        return out
    return [obj]


def broadcast_object(obj, src: int = 0):
    """``obj`` of rank ``src`` on every process."""
    if dist.is_available() and dist.is_initialized():
        box = [obj]
        dist.broadcast_object_list(box, src=src)
        return box[0]
    return obj
