"""The DINO projection head: backbone CLS token -> logits over K prototypes for self-distillation."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.parametrizations import weight_norm


class DINOHead(nn.Module):
    """MLP (``layers`` linear layers, GELU, hidden width ``hidden``) to a ``bottleneck``-wide
    vector, L2-normalised, then a weight-normalised linear layer without bias to ``out_dim``.

    With ``norm_last_layer`` the weight-norm magnitudes stay fixed at 1, so the logits are
    cosine similarities to the prototypes; DINO found this more stable for ViT-S. The output
    width dominates the cost on CPU: 65536 is DINO's, a few thousand is the cheaper option.
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int = 65536,
        hidden: int = 2048,
        bottleneck: int = 256,
        layers: int = 3,
        norm_last_layer: bool = True,
    ):
        super().__init__()
        if layers < 1:
            raise ValueError(f"DINOHead needs at least one MLP layer, got {layers}")
        dims = [in_dim] + [hidden] * (layers - 1) + [bottleneck]
        blocks: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
            blocks.append(nn.Linear(a, b))
            if i < layers - 1:
                blocks.append(nn.GELU())
        self.mlp = nn.Sequential(*blocks)
        self.mlp.apply(self._init)
        self.last_layer = weight_norm(nn.Linear(bottleneck, out_dim, bias=False))
        magnitude = self.last_layer.parametrizations.weight.original0
        with torch.no_grad():
            magnitude.fill_(1.0)
        magnitude.requires_grad_(not norm_last_layer)
        self.out_dim = out_dim
        # DINO's loss centre of the teacher outputs these weights were trained with (zeros for a
        # new head; DINO/DoRA checkpoints save it beside the head): distillation's running
        # centre starts from it, since a trained head's outputs are far from centred at zero.
        # Not in the state dict: a run keeps its own centre in its checkpoints
        self.register_buffer("start_center", torch.zeros(1, out_dim), persistent=False)

    @staticmethod
    def _init(m: nn.Module) -> None:
        if isinstance(m, nn.Linear):
            nn.init.trunc_normal_(m.weight, std=0.02)
            nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.normalize(self.mlp(x), dim=-1)
        return self.last_layer(x)
