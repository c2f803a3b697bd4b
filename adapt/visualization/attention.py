"""CLS attention of a timm ViT's last block: where the global token looks, per patch.

Heads without a patch assignment (GeM, CLS, mean, (Net)VLAD) have nothing like SALAD's
transport plan to show; the last block's CLS attention is the closest picture of which patches
the descriptor draws on. timm's fused attention never materialises the attention matrix, so
the block input is captured with a hook and the softmax is recomputed from ``attn.qkv``.
"""

from __future__ import annotations

import torch

from adapt.models.backbone import ViTBackbone


@torch.no_grad()
def cls_attention(backbone: ViTBackbone, images: torch.Tensor) -> torch.Tensor:
    """(B, n) attention of the CLS query over the n patch tokens of the last block, averaged
    over heads (register tokens are left out, so a row sums to at most 1)."""
    attn = backbone.blocks[-1].attn
    captured = []
    # the pre-hook sees attn's own input: the block input after norm1
    handle = attn.register_forward_pre_hook(lambda _module, args: captured.append(args[0]))
    try:
        backbone(images)
    finally:
        handle.remove()
    x = captured[-1]
    b, n_tokens, _ = x.shape
    qkv = attn.qkv(x).reshape(b, n_tokens, 3, attn.num_heads, attn.head_dim).permute(2, 0, 3, 1, 4)
    q, k = attn.q_norm(qkv[0]), attn.k_norm(qkv[1])
    weights = ((q[:, :, :1] * attn.scale) @ k.transpose(-2, -1)).softmax(dim=-1)  # (B, heads, 1, N)
    return weights[:, :, 0, backbone.num_prefix_tokens :].mean(dim=1)
