"""ViT backbones from timm, returning the CLS token and the patch-token grid at any input size."""

from __future__ import annotations

import torch
from torch import nn


def create_vit(name: str, **kwargs) -> nn.Module:
    """A timm ViT ``name`` without its pretrained weights; timm's own error for an unknown name
    (RuntimeError) and a ValueError for a model without patch tokens."""
    import timm

    vit = timm.create_model(name, pretrained=False, **kwargs)
    if not hasattr(vit, "patch_embed") or not hasattr(vit, "blocks"):
        raise ValueError(f"'{name}' is not a ViT with patch tokens")
    return vit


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

    def choose_attention(self, device: torch.device) -> None:
        """Per block: the fused ``scaled_dot_product_attention`` kernel, or timm's matmul-softmax
        path where a backward pass will run on CPU. PyTorch's CPU flash-attention backward is
        about 2x slower than autograd through two batched bf16 matmuls (197 tokens, head dim 64,
        reports/bench/compute.md), while its forward is the faster one; on CUDA the fused
        kernel wins both ways. A block runs backward when it or any block before it trains."""
        backward = torch.is_grad_enabled() and device.type == "cpu"
        upstream = backward and any(p.requires_grad for n, p in self.vit.named_parameters() if not n.startswith(("blocks.", "norm.", "fc_norm.", "head")))
        for block in self.vit.blocks:
            upstream = upstream or (backward and any(p.requires_grad for p in block.parameters()))
            if hasattr(block.attn, "fused_attn"):
                block.attn.fused_attn = not upstream

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, tuple[int, int]]:
        """images (B, 3, H, W) -> cls (B, C), patches (B, h*w, C), grid (h, w)."""
        self.choose_attention(images.device)
        tokens = self.vit.forward_features(images)
        grid = self.grid(images.shape[-2], images.shape[-1])
        return tokens[:, 0], tokens[:, self.num_prefix_tokens :], grid

    def forward_with_last_attention(
        self, images: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, tuple[int, int], torch.Tensor, torch.Tensor, torch.Tensor]:
        """``forward`` plus what DoRA tracks objects with, from the last block: the CLS token's
        attention over the patch tokens per head (B, heads, h*w) (softmax over all tokens, as the
        block computes it), and the patch tokens' queries and keys with the heads side by side
        (B, h*w, C). The last block's qkv projection is read as the normal forward computes it,
        so the only extra work is the CLS row of attention."""
        attn = self.vit.blocks[-1].attn
        captured: list[torch.Tensor] = []
        handle = attn.qkv.register_forward_hook(lambda module, inputs, output: captured.append(output))
        try:
            cls, patches, grid = self(images)
        finally:
            handle.remove()
        b, n, _ = captured[0].shape
        q, k, _ = captured[0].float().reshape(b, n, 3, attn.num_heads, -1).permute(2, 0, 3, 1, 4).unbind(0)
        q, k = attn.q_norm(q), attn.k_norm(k)
        p = self.num_prefix_tokens
        cls_attention = ((q[:, :, :1] * attn.scale) @ k.transpose(-2, -1)).softmax(dim=-1)[:, :, 0, p:]
        return cls, patches, grid, cls_attention, q[:, :, p:].transpose(1, 2).flatten(2), k[:, :, p:].transpose(1, 2).flatten(2)
