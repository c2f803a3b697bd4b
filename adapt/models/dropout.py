"""Dropout with a cheap mask on CPU.

PyTorch's CPU ``bernoulli_`` draws one random number per element through a scalar loop: on
SALAD's (B * n, 512) hidden activations it took 47 % of a cached head-training step and ran
about 60x slower than the multiply it gates (reports/bench/training.md). Here four mask
elements come from one 64-bit draw of the same generator, cut into 16-bit lanes and compared
against a threshold, so the drop probability is p rounded to a multiple of 1/65536.
Determinism under ``torch.manual_seed`` and exact resume (the generator state is checkpointed)
are unchanged. CUDA keeps ``F.dropout``, whose Philox kernel is already fast.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

_LANES = 65536  # values of one 16-bit lane


class Dropout(nn.Module):
    def __init__(self, p: float):
        super().__init__()
        if not 0 <= p < 1:
            raise ValueError(f"dropout probability must lie in [0, 1), got {p}")
        self.p = p
        dropped = round(p * _LANES)
        # lanes are uniform int16 values; the lowest ``dropped`` of them drop
        self.threshold = dropped - _LANES // 2
        self.scale = _LANES / (_LANES - dropped)

    def extra_repr(self) -> str:
        return f"p={self.p}"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0:
            return x
        if x.device.type != "cpu":
            return F.dropout(x, self.p, training=True)
        n = x.numel()
        bits = torch.empty((n + 3) // 4, dtype=torch.int64).random_(-(2**63), 2**63 - 1)
        keep = bits.view(torch.int16)[:n].view(x.shape) >= self.threshold
        # bool -> float conversion is a scalar loop on CPU; uint8 -> float is vectorised
        return x * keep.view(torch.uint8).to(x.dtype).mul_(self.scale)
