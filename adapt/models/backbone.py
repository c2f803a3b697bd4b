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


class PatchConv(nn.Conv2d):
    """timm's patch-embedding convolution (kernel = stride, no padding), computed where
    ``as_matmul`` says so as one matmul over the unfolded patches: the same weights and sums.
    On CPU, oneDNN's bf16 weight gradient of this convolution takes ~4x the matmul's (65 vs
    16 ms for a pretraining step's crops, reports/bench/pretrain_step.md); extraction and
    export keep the convolution, which exporters and runtimes know."""

    as_matmul = False

    @staticmethod
    def fits(conv: nn.Module) -> bool:
        return type(conv) is nn.Conv2d and conv.kernel_size == conv.stride and conv.padding == (0, 0) and conv.dilation == (1, 1) and conv.groups == 1

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.as_matmul:
            return super().forward(x)
        b, c, h, w = x.shape
        p, q = self.kernel_size
        patches = x.reshape(b, c, h // p, p, w // q, q).permute(0, 2, 4, 1, 3, 5).flatten(3)
        return nn.functional.linear(patches, self.weight.flatten(1), self.bias).permute(0, 3, 1, 2)


class ViTBackbone(nn.Module):
    """A timm VisionTransformer built with ``dynamic_img_size`` so any H x W divisible by the
    patch size works (positional embeddings are interpolated on the fly)."""

    def __init__(self, vit: nn.Module):
        super().__init__()
        self.vit = vit
        # same parameters and state-dict keys: only the forward can change (choose_kernels)
        if PatchConv.fits(vit.patch_embed.proj):
            vit.patch_embed.proj.__class__ = PatchConv
        self.embed_dim: int = vit.embed_dim
        self.patch_size: int = vit.patch_embed.patch_size[0]
        self.num_prefix_tokens: int = vit.num_prefix_tokens
        self._kernels_for: tuple = ()  # the mode (kernel_mode) the kernels were last chosen for

    @property
    def blocks(self) -> nn.ModuleList:
        return self.vit.blocks

    def grid(self, height: int, width: int) -> tuple[int, int]:
        return height // self.patch_size, width // self.patch_size

    def kernel_mode(self, device: torch.device) -> tuple:
        """What the kernel choice depends on: whether a backward pass runs on CPU, and then
        which parameters train."""
        if not (torch.is_grad_enabled() and device.type == "cpu"):
            return ("no cpu backward",)
        return ("cpu backward", *(p.requires_grad for p in self.vit.parameters()))

    def choose_kernels(self, device: torch.device) -> None:
        """``choose_attention``, and the patch embedding as a matmul where its weights train
        on CPU (``PatchConv``); the modules are only touched when ``kernel_mode`` changes
        (train step to teacher or extraction, a stage that freezes blocks), not every forward."""
        mode = self.kernel_mode(device)
        if mode == self._kernels_for:
            return
        self._kernels_for = mode
        self.choose_attention(device)
        proj = self.vit.patch_embed.proj
        if isinstance(proj, PatchConv):
            proj.as_matmul = torch.is_grad_enabled() and device.type == "cpu" and any(p.requires_grad for p in proj.parameters())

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
        self.choose_kernels(images.device)
        tokens = self.vit.forward_features(images)
        grid = self.grid(images.shape[-2], images.shape[-1])
        return tokens[:, 0], tokens[:, self.num_prefix_tokens :], grid

    def forward_with_last_attention(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, tuple[int, int], torch.Tensor, torch.Tensor, torch.Tensor]:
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
