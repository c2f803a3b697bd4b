"""The two gradient tweaks DINO applies to the student between backward and the optimiser step."""

from __future__ import annotations

import torch
from torch import nn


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
