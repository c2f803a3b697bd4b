"""Backbone + aggregation head: images -> global place descriptors."""

from __future__ import annotations

import hashlib

import torch
from torch import nn


class VPRModel(nn.Module):
    def __init__(self, backbone: nn.Module, head: nn.Module):
        super().__init__()
        self.backbone = backbone
        self.head = head

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        cls, patches, grid = self.backbone(images)
        return self.head(patches, cls, grid)

    def head_structure(self) -> str:
        """Class and plain hyper-parameters of every head module. Weights alone do not tell
        a CLS head from mean pooling (neither has any), nor two Sinkhorn settings apart."""
        parts = []
        for name, m in self.head.named_modules():
            attrs = {k: v for k, v in sorted(vars(m).items()) if not k.startswith("_") and k != "training" and isinstance(v, (bool, int, float, str, tuple))}
            parts.append(f"{name}:{type(m).__qualname__}:{attrs!r}")
        return "\n".join(parts)

    def fingerprint(self) -> str:
        """Hash of every parameter and buffer and of the head's structure: the descriptor
        cache key for this model."""
        h = hashlib.sha1(self.head_structure().encode())
        for name, t in self.state_dict().items():
            h.update(name.encode())
            h.update(t.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
        return h.hexdigest()
