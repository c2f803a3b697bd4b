"""Data parallelism under ``torchrun``: one process per device, gloo on CPU and NCCL on CUDA.

Gradients are averaged with one all-reduce over a flat buffer after each backward pass, so
the training step stays a plain module call (several forward passes, one backward) and every
rank applies the same update to the same weights.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch._utils import _flatten_dense_tensors, _unflatten_dense_tensors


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


def average_gradients(params: list[torch.nn.Parameter], world: World) -> None:
    if world.size == 1:
        return
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    flat = _flatten_dense_tensors(grads)
    dist.all_reduce(flat)
    flat /= world.size
    for g, synced in zip(grads, _unflatten_dense_tensors(flat, grads)):
        g.copy_(synced)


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
