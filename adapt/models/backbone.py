"""ViT backbones from timm, returning the CLS token and the patch-token grid at any input size."""

from __future__ import annotations

import torch
from torch import nn


class ViTBackbone(nn.Module):
    """A timm VisionTransformer built with ``dynamic_img_size`` so any H x W divisible by the
    patch size works (positional embeddings are interpolated on the fly)."""

    def __init__(self, vit: nn.Module):
        super().__init__()
        self.vit = vit
        self.embed_dim: int = vit.embed_dim
        self.patch_size: int = vit.patch_embed.patch_size[0]
        self.num_prefix_tokens: int = vit.num_prefix_tokens

    @property
    def blocks(self) -> nn.ModuleList:
        return self.vit.blocks

    def grid(self, height: int, width: int) -> tuple[int, int]:
        return height // self.patch_size, width // self.patch_size

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, tuple[int, int]]:
        """images (B, 3, H, W) -> cls (B, C), patches (B, h*w, C), grid (h, w)."""
        tokens = self.vit.forward_features(images)
        grid = self.grid(images.shape[-2], images.shape[-1])
        return tokens[:, 0], tokens[:, self.num_prefix_tokens :], grid
