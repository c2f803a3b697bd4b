"""VLAD on frozen features (AnyLoc): hard assignment to a k-means vocabulary, residual sums,
intra-normalisation and a final L2."""

from __future__ import annotations

from dataclasses import dataclass

import faiss
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from adapt.errors import AdaptError
from adapt.models.heads.registry import Head, register
from adapt.utils.fields import at_least, rule


def kmeans(features: torch.Tensor | np.ndarray, k: int, niter: int = 20, seed: int = 0) -> torch.Tensor:
    """(k, C) float32 faiss k-means centroids of ``features`` (M, C).

    faiss subsamples to 256 points per centroid and warns below 39, its own defaults.
    """
    x = features.detach().float().cpu().numpy() if torch.is_tensor(features) else np.asarray(features, np.float32)
    x = np.ascontiguousarray(x, dtype=np.float32)
    if x.ndim != 2 or len(x) < k:
        raise ValueError(f"k-means with {k} centroids needs (M >= {k}, C) features, got {x.shape}")
    km = faiss.Kmeans(x.shape[1], k, niter=niter, seed=seed, verbose=False)
    km.train(x)
    return torch.from_numpy(km.centroids.copy())


def vlad_aggregate(x: torch.Tensor, assign: torch.Tensor, centroids: torch.Tensor) -> torch.Tensor:
    """(B, K * C) descriptor from features (B, N, C), assignment weights (B, N, K) and
    centroids (K, C): per cluster the weighted residual sum, intra-normalised, then L2."""
    residuals = torch.einsum("bnk,bnc->bkc", assign, x) - assign.sum(1).unsqueeze(-1) * centroids
    return F.normalize(F.normalize(residuals, dim=-1).flatten(1), dim=-1)


@dataclass(frozen=True)
class VLADArgs:
    # vocabulary size K (AnyLoc); the descriptor size is K * backbone width
    clusters: int = rule(32, at_least(1))
    # L2-normalise each patch feature before assignment and residuals, as AnyLoc does
    normalize_input: bool = True


@register("vlad", VLADArgs)
class VLAD(Head):
    """Hard-assignment VLAD with a vocabulary fitted once on frozen patch features.

    The vocabulary is a buffer, so it travels with the model's ``state_dict``; ``fitted``
    records whether it was ever set, because an all-zero vocabulary would silently give
    meaningless descriptors. With ``normalize_input`` every patch feature is L2-normalised
    before fitting and assignment, as AnyLoc does (Euclidean k-means on unit vectors is then
    spherical k-means up to the centroid norms).
    """

    trainable = False

    def __init__(self, dim: int, clusters: int = 32, normalize_input: bool = True):
        super().__init__()
        self.dim = dim
        self.clusters = clusters
        self.normalize_input = normalize_input
        self.centroids = nn.Buffer(torch.zeros(clusters, dim))
        self.fitted = nn.Buffer(torch.tensor(False))

    def out_dim(self) -> int:
        return self.clusters * self.dim

    def _prepare(self, x: torch.Tensor) -> torch.Tensor:
        x = x.float()
        return F.normalize(x, dim=-1) if self.normalize_input else x

    def init_from_features(self, features: torch.Tensor, niter: int = 20, seed: int = 0) -> VLAD:
        """Fit the vocabulary with faiss k-means on sampled patch features (M, C)."""
        return self.set_vocabulary(kmeans(self._prepare(torch.as_tensor(features)), self.clusters, niter, seed))

    def set_vocabulary(self, centroids: torch.Tensor) -> VLAD:
        if tuple(centroids.shape) != (self.clusters, self.dim):
            raise ValueError(f"vocabulary must be ({self.clusters}, {self.dim}), got {tuple(centroids.shape)}")
        self.centroids.copy_(centroids)
        self.fitted.fill_(True)
        return self

    def forward(self, patches: torch.Tensor, cls: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
        if not bool(self.fitted):
            raise AdaptError(
                "the VLAD head has no vocabulary: call init_from_features(features) on frozen patch features, or load a state_dict saved after fitting"
            )
        x = self._prepare(patches)
        c = self.centroids.float()
        # ||x||^2 is the same for every centroid, so it does not change the nearest one
        nearest = ((c * c).sum(-1) - 2 * x @ c.T).argmin(-1)
        assign = F.one_hot(nearest, self.clusters).to(x.dtype)
        return vlad_aggregate(x, assign, c)
