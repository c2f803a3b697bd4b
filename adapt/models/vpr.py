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

    def fingerprint(self) -> str:
        """Hash of every parameter and buffer: the descriptor cache key for these weights."""
        h = hashlib.sha1()
        for name, t in self.state_dict().items():
            h.update(name.encode())
            h.update(t.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
        return h.hexdigest()
