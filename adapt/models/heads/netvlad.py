"""NetVLAD (Arandjelovic et al., CVPR 2016): VLAD with a trainable soft assignment."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from adapt.models.heads.registry import Head, register
from adapt.models.heads.vlad import kmeans, vlad_aggregate
from adapt.utils.fields import at_least, positive, rule


@dataclass(frozen=True)
class NetVLADArgs:
    # clusters K; the descriptor size is K * backbone width
    clusters: int = rule(64, at_least(1))
    # assignment sharpness alpha of the k-means initialisation (large = near-hard)
    alpha: float = rule(100.0, positive())
    # L2-normalise each patch feature before assignment and residuals, as AnyLoc does
    normalize_input: bool = True


@register("netvlad", NetVLADArgs)
class NetVLAD(Head):
    """Soft assignment ``softmax_k(w_k . x + b_k)`` (a 1x1 convolution, here a per-patch
    linear layer), residuals to trainable centroids, intra-normalisation, L2.

    ``init_from_features`` sets the centroids c_k by k-means and w_k = 2 alpha c_k,
    b_k = -alpha ||c_k||^2, which makes the assignment exactly softmax(-alpha ||x - c_k||^2)
    (the ||x||^2 term is common to all k); training then decouples w, b and c. A large alpha
    starts close to hard VLAD. Without it the layer starts from a random init, as in the
    paper's from-scratch baselines.
    """

    def __init__(self, dim: int, clusters: int = 64, alpha: float = 100.0, normalize_input: bool = True):
        super().__init__()
        self.dim = dim
        self.clusters = clusters
        self.alpha = alpha
        self.normalize_input = normalize_input
        self.assign = nn.Linear(dim, clusters)
        self.centroids = nn.Parameter(torch.rand(clusters, dim))

    def out_dim(self) -> int:
        return self.clusters * self.dim

    def _prepare(self, x: torch.Tensor) -> torch.Tensor:
        x = x.float()
        return F.normalize(x, dim=-1) if self.normalize_input else x

    @torch.no_grad()
    def init_from_features(self, features: torch.Tensor, niter: int = 20, seed: int = 0) -> NetVLAD:
        """Initialise centroids and assignment from faiss k-means on sampled features (M, C)."""
        c = kmeans(self._prepare(torch.as_tensor(features)), self.clusters, niter, seed)
        self.centroids.copy_(c)
        self.assign.weight.copy_(2 * self.alpha * c)
        self.assign.bias.copy_(-self.alpha * (c * c).sum(-1))
        return self

    def forward(self, patches: torch.Tensor, cls: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
        x = self._prepare(patches)
        # the assignment logits are scaled by alpha; bf16 would quantise their differences
        with torch.autocast(x.device.type, enabled=False):
            assign = F.softmax(self.assign(x), dim=-1)
            return vlad_aggregate(x, assign, self.centroids.float())
