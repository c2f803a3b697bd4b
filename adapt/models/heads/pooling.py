"""Parameter-free (or nearly) pooling heads: CLS token, mean of patches, GeM."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from adapt.models.heads.registry import Head, register
from adapt.utils.fields import positive, rule


@register("cls")
class CLSHead(Head):
    """The backbone's CLS token as the descriptor."""

    trainable = False
    untrained_settings = {}

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def out_dim(self) -> int:
        return self.dim

    def forward(self, patches: torch.Tensor, cls: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
        return F.normalize(cls.float(), dim=-1)


@register("mean")
class MeanHead(CLSHead):
    """Average of the patch tokens."""

    def forward(self, patches: torch.Tensor, cls: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
        return F.normalize(patches.float().mean(dim=1), dim=-1)


@dataclass(frozen=True)
class GeMArgs:
    # initial GeM exponent
    p: float = rule(3.0, positive())
    # whether the exponent is a trainable parameter
    learn_p: bool = True


@register("gem", GeMArgs)
class GeMHead(Head):
    """Generalised mean pooling (Radenovic et al.) of the patch tokens.

    ViT tokens are signed, so they are clamped at ``eps`` before the power as in the usual
    GeM-on-ViT practice; p -> 1 approaches mean pooling of the positive part, p -> inf max pooling.
    """

    untrained_settings = {"p": 3.0, "learn_p": False}

    def __init__(self, dim: int, p: float = 3.0, learn_p: bool = True, eps: float = 1e-6):
        super().__init__()
        self.dim = dim
        self.eps = eps
        p = torch.tensor(float(p))
        self.p = nn.Parameter(p) if learn_p else nn.Buffer(p)
        self.trainable = learn_p

    def out_dim(self) -> int:
        return self.dim

    def forward(self, patches: torch.Tensor, cls: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
        x = patches.float().clamp(min=self.eps).pow(self.p).mean(dim=1).pow(1.0 / self.p)
        return F.normalize(x, dim=-1)
