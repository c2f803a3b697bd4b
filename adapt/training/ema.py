"""EMA teacher update and the two gradient tweaks DINO applies to the student."""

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


def cancel_last_layer_grads(head: nn.Module, epoch: int, freeze_epochs: int) -> None:
    """Drop the gradients of every ``last_layer`` parameter during the first ``freeze_epochs``
    epochs; DINO does this because the prototypes are unstable before the MLP has settled.
    Call between ``backward()`` and ``optimizer.step()``."""
    if epoch >= freeze_epochs:
        return
    for name, p in head.named_parameters():
        if "last_layer" in name:
            p.grad = None


@torch.no_grad()
def clip_gradients(model: nn.Module, clip: float) -> torch.Tensor:
    """DINO's per-parameter clipping: each gradient whose norm exceeds ``clip`` is scaled
    down to ``clip`` on its own. Returns the norms before clipping, one per gradient (a
    tensor, so logging them costs one host sync rather than one per parameter)."""
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    if not grads:
        return torch.zeros(0)
    norms = torch._foreach_norm(grads)
    torch._foreach_mul_(grads, [torch.clamp(clip / (n + 1e-6), max=1.0) for n in norms])
    return torch.stack(norms)
