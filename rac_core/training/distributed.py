"""Data-parallel replicas under ``torchrun``: gloo on CPU, nccl on GPU.

``torchrun --nproc_per_node N ...`` sets ``RANK``, ``LOCAL_RANK`` and ``WORLD_SIZE`` for each
process; :func:`join` reads them and opens the process group. Without them training runs as a
single replica.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

__all__ = ["Replica", "join", "leave", "mean_over_replicas", "gather_from_replicas"]


@dataclass(frozen=True)
class Replica:
    """This process's place in the data-parallel group.

    Attributes:
        rank: 0 .. world_size - 1; rank 0 logs and writes checkpoints.
        world_size: number of replicas.
        device: the device this replica trains on.
        owns_group: True when :func:`join` opened the process group (and :func:`leave` closes it).
    """

    rank: int
    world_size: int
    device: torch.device
    owns_group: bool = False

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def join(device: str) -> Replica:
    """Join the torchrun group if there is one (opening it unless the caller already did).

    Args:
        device: ``cpu`` or ``cuda`` (each replica takes ``cuda:LOCAL_RANK``) or an explicit device.
    """
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size == 1 and not dist.is_initialized():
        return Replica(0, 1, torch.device(device))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    target = torch.device(device)
    if target.type == "cuda":
        target = torch.device("cuda", local_rank)
        torch.cuda.set_device(target)
    owns = False
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if target.type == "cuda" else "gloo")
        owns = True
    return Replica(dist.get_rank(), dist.get_world_size(), target, owns)


def leave(replica: Replica) -> None:
    """Close the process group if :func:`join` opened it."""
    if replica.owns_group and dist.is_initialized():
        dist.destroy_process_group()


def mean_over_replicas(values: torch.Tensor, replica: Replica) -> torch.Tensor:
    """Element-wise mean of ``values`` over all replicas (every replica must call it)."""
    if replica.world_size == 1:
        return values
    values = values.to(replica.device, torch.float64).clone()
    dist.all_reduce(values)
    return values / replica.world_size


def gather_from_replicas(obj: Any, replica: Replica) -> list[Any]:
    """``[obj of rank 0, obj of rank 1, ...]`` on every replica (every replica must call it)."""
    if replica.world_size == 1:
        return [obj]
    out: list[Any] = [None] * replica.world_size
    dist.all_gather_object(out, obj)
    return out
