"""The EMA teacher update: the teacher follows the student with a scheduled momentum."""

from __future__ import annotations

import torch
from torch import nn


@torch.no_grad()
def ema_update(teacher: nn.Module, student: nn.Module, momentum: float) -> None:
    """``t <- momentum * t + (1 - momentum) * s`` for every teacher parameter, paired with the
    student parameter of the same name (the student may hold more, e.g. a retrieval head;
    pass the module inside a DistributedDataParallel wrapper, whose names carry ``module.``).

    Buffers are left alone: ViTs have no running statistics. Index ``momentum`` from a
    precomputed ``cosine_schedule(0.996, 1.0, epochs, iters_per_epoch)`` by global step.
    """
    student_params = dict(student.named_parameters())
    names = [n for n, _ in teacher.named_parameters()]
    missing = [n for n in names if n not in student_params]
    if missing:
        raise ValueError(f"student has no parameters named {missing[:5]} (of {len(missing)} missing)")
    t = [p for _, p in teacher.named_parameters()]
    s = [student_params[n].detach() for n in names]
    torch._foreach_mul_(t, momentum)
    torch._foreach_add_(t, s, alpha=1 - momentum)
