"""Data parallelism under ``torchrun``: one process per device, gloo on CPU and NCCL on CUDA.

Each stage trains the student through ``torch.nn.parallel.DistributedDataParallel``
(``data_parallel``): its gradients are averaged in buckets all-reduced during the backward
pass, each as soon as its gradients are ready, so communication overlaps the rest of the
backward and every rank applies the same update to the same weights. A step calls the
student once (``Student.forward``), as DDP expects one forward pass per backward.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel


@dataclass(frozen=True)
class World:
    rank: int = 0
    size: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def init(device_type: str) -> World:
    """Join the process group that torchrun describes in the environment (if any)."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size == 1:
        return World()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device_type == "cuda" else "gloo")
    world = World(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))
    if device_type == "cuda":
        torch.cuda.set_device(world.local_rank)
    return world


def data_parallel(module: nn.Module, world: World, device: torch.device) -> nn.Module:
    """``module`` itself in one process, else wrapped in DDP. Build it after the stage has set
    which parameters train: DDP hooks those that require grad when it is built."""
    if world.size == 1:
        return module
    return DistributedDataParallel(
        module,
        device_ids=[world.local_rank] if device.type == "cuda" else None,
        # every parameter a stage trains gets a gradient at every step of it (each step runs the
        # stage's branches, and each branch uses all of its parts), so DDP need not search the
        # graph for unused ones after each forward pass; should one ever miss its gradient,
        # DDP stops the next step with an error that lists it
        find_unused_parameters=False,
        # per stage the graph is the same at every step, but static_graph buys little here:
        # nothing is checkpointed re-entrantly and no parameter is unused
        static_graph=False,
    )


def backend() -> str:
    return dist.get_backend() if dist.is_initialized() else "none"


def mean(t: torch.Tensor, world: World) -> torch.Tensor:
    """Average of ``t`` over ranks (the DINO centre must be the same on every rank)."""
    if world.size == 1:
        return t
    t = t.clone()
    dist.all_reduce(t)
    return t / world.size


def all_gather_strings(s: str, world: World) -> list[str]:
    if world.size == 1:
        return [s]
    out: list = [None] * world.size
    dist.all_gather_object(out, s)
    return out


def barrier(world: World) -> None:
    if world.size > 1:
        dist.barrier()


def shutdown(world: World) -> None:
    if world.size > 1 and dist.is_initialized():
        dist.destroy_process_group()
