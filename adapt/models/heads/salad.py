"""SALAD (Izquierdo & Civera, CVPR 2024): VLAD-style aggregation whose patch-to-cluster
assignment is an optimal-transport plan with a dustbin, solved by a few Sinkhorn iterations."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from adapt.models.dropout import Dropout
from adapt.models.heads.registry import Head, register
from adapt.models.heads.sinkhorn import sinkhorn
from adapt.utils.fields import at_least, between, positive, rule


@dataclass(frozen=True)
class SALADArgs:
    # optimal-transport clusters m (SALAD 64; the paper's runs use 256)
    clusters: int = rule(64, at_least(1))
    # local-feature width l per cluster; the descriptor size is m * l + token_dim
    cluster_dim: int = rule(128, at_least(1))
    # global-token width g (an MLP on the CLS token)
    token_dim: int = rule(256, at_least(1))
    # hidden width of the score, local-feature and token MLPs
    hidden: int = rule(512, at_least(1))
    # dropout inside the score and local-feature MLPs (SALAD uses 0.3)
    dropout: float = rule(0.3, between(0, 1, hi_open=True))
    # Sinkhorn iterations of the assignment (SALAD runs 3: balanced enough, cheap)
    sinkhorn_iters: int = rule(3, at_least(1))
    # Sinkhorn entropy regularisation epsilon: scores are divided by it (smaller = harder)
    sinkhorn_reg: float = rule(1.0, positive())
    # initial value of the learnable dustbin score
    dustbin_init: float = 1.0
    # SALAD's dustbin holds n - m of the n patch masses, which is no mass once the n patches
    # per image are <= the m clusters (196 patches at 224 px /16 vs the paper's 256): floor
    # gives it a 0.001-patch floor, so in effect there is no dustbin | proportional gives it
    # dustbin_min_share of the mass; for n > m both are the reference SALAD
    few_patches: Literal["floor", "proportional"] = "floor"
    # the dustbin's share of the mass under proportional when n <= m: 0.36 is the share
    # (400 - 256) / 400 it has at 320 px /16 with 256 clusters, the paper's nearest setting
    # where SALAD is the reference's, so the same fraction of an image can be discarded
    dustbin_min_share: float = rule(0.36, between(0, 1, lo_open=True, hi_open=True))


def _mlp(dim: int, hidden: int, out: int, dropout: float) -> nn.Sequential:
    # the reference's 1x1 convolutions are per-patch linear layers on (B, N, C) tokens
    return nn.Sequential(nn.Linear(dim, hidden), Dropout(dropout), nn.ReLU(), nn.Linear(hidden, out))


def salad_log_marginals(n: int, clusters: int, dustbin_floor: float, few_patches: str = "floor", min_share: float = 0.36) -> tuple[torch.Tensor, torch.Tensor]:
    """Log-masses of the m clusters plus dustbin (m + 1,) and of the n patches (n,).

    Every patch carries one unit of mass and must place all of it, so the bins' masses sum to
    n. For n > m this is exactly SALAD: each cluster holds one patch's worth and the dustbin
    the excess n - m, a share (n - m) / n of the total. The public reference uses n - m
    unconditionally, which is log of zero or of a negative number once n <= m (e.g. 196
    ViT-S/16 patches at 224 px with the paper's 256 clusters). Then ``few_patches`` decides:

    - ``floor``: the dustbin keeps only ``dustbin_floor`` patch units, which keeps its
      log-marginal finite; with no excess there is in effect nothing to discard, and the
      clusters hold (n - floor) / m each;
    - ``proportional``: the dustbin keeps the share ``min_share`` of the n units, the clusters
      (1 - min_share) n / m each, so uninformative patches can still be discarded.
    """
    if not 0 < dustbin_floor < 1:
        raise ValueError(f"dustbin_floor must lie in (0, 1) patch units, got {dustbin_floor}")
    if few_patches not in ("floor", "proportional"):
        raise ValueError(f"few_patches must be floor or proportional, got {few_patches!r}")
    if not 0 < min_share < 1:
        raise ValueError(f"min_share must lie in (0, 1), got {min_share}")
    if n > clusters:
        dustbin = float(n - clusters)
    elif few_patches == "floor":
        dustbin = dustbin_floor
    else:
        dustbin = min_share * n
    capacity = (n - dustbin) / clusters
    log_bins = torch.full((clusters + 1,), math.log(capacity))
    log_bins[-1] = math.log(dustbin)
    return log_bins, torch.zeros(n)


@register("salad", SALADArgs)
class SALAD(Head):
    """Score MLP (C -> hidden -> m), local-feature MLP (C -> hidden -> l) and global-token MLP
    on the CLS token (C -> hidden -> g); a learnable dustbin score joins the m cluster scores.

    The descriptor is [normalise(token); intra-normalised P-weighted sums of the local features
    per cluster] with a final L2, of size m * l + g (SALAD: 64 * 128 + 256 = 8448). The sums
    are one einsum over (B, n, m) and (B, n, l), so memory is O(B * n * (m + l)) rather than
    the reference's broadcast (B, l, m, n) product.
    """

    assigns_patches = True  # its transport plan, with the dustbin

    def __init__(
        self,
        dim: int,
        clusters: int = 64,
        cluster_dim: int = 128,
        token_dim: int = 256,
        hidden: int = 512,
        dropout: float = 0.3,
        sinkhorn_iters: int = 3,
        sinkhorn_reg: float = 1.0,
        dustbin_init: float = 1.0,
        dustbin_floor: float = 1e-3,
        few_patches: str = "floor",
        dustbin_min_share: float = 0.36,
    ):
        super().__init__()
        self.clusters = clusters
        self.cluster_dim = cluster_dim
        self.token_dim = token_dim
        self.sinkhorn_iters = sinkhorn_iters
        self.sinkhorn_reg = sinkhorn_reg
        self.dustbin_floor = dustbin_floor
        self.few_patches = few_patches
        self.dustbin_min_share = dustbin_min_share
        self.score = _mlp(dim, hidden, clusters, dropout)
        self.local = _mlp(dim, hidden, cluster_dim, dropout)
        self.token = nn.Sequential(nn.Linear(dim, hidden), nn.ReLU(), nn.Linear(hidden, token_dim))
        self.dustbin = nn.Parameter(torch.tensor(float(dustbin_init)))

    def out_dim(self) -> int:
        return self.clusters * self.cluster_dim + self.token_dim

    def transport_plan(self, patches: torch.Tensor) -> torch.Tensor:
        """(B, n, m + 1) float32 plan: row i is how patch i's unit mass splits over the m
        clusters and the dustbin (last column)."""
        b, n, _ = patches.shape
        scores = self.score(patches).float()
        scores = torch.cat([scores, self.dustbin.float().expand(b, n, 1)], dim=-1)
        log_bins, log_patches = salad_log_marginals(n, self.clusters, self.dustbin_floor, self.few_patches, self.dustbin_min_share)
        # bins as rows and patches as columns: Sinkhorn ends on the column step, so every
        # patch's mass is placed exactly while the bin capacities hold approximately
        log_plan = sinkhorn(
            scores.transpose(1, 2),
            log_bins.to(scores.device),
            log_patches.to(scores.device),
            iters=self.sinkhorn_iters,
            reg=self.sinkhorn_reg,
        )
        return log_plan.exp().transpose(1, 2)

    def patch_assignment(self, patches: torch.Tensor) -> torch.Tensor:
        return self.transport_plan(patches)

    @classmethod
    def few_patches(cls, args: SALADArgs, patches: int) -> str | None:
        n, m = patches, args.clusters
        if n > m:
            return None
        if args.few_patches == "floor":
            how = "the dustbin gets only a 0.001-patch floor, so in effect there is no dustbin"
        else:
            share = args.dustbin_min_share
            how = f"the dustbin keeps {share:.0%} of the mass ({share * n:.1f} patches), each cluster {(1 - share) * n / m:.2f} patch"
        return (
            f"n = {n} patches per image <= m = {m} clusters, where the reference SALAD's dustbin mass n - m = {n - m} is no mass "
            f"and its code cannot run; head.{cls.name}.few_patches={args.few_patches}: {how}"
        )

    def aggregate(self, patches: torch.Tensor, plan: torch.Tensor) -> torch.Tensor:
        """(B, m, l) intra-normalised cluster descriptors; the dustbin's share is dropped."""
        local = self.local(patches)
        sums = torch.einsum("bnk,bnl->bkl", plan[..., :-1].to(local.dtype), local)
        return F.normalize(sums.float(), dim=-1)

    def refine(self, token: torch.Tensor, clusters: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, g) global token and (B, m, l) cluster descriptors before concatenation; SALAD
        keeps them, CriSALAD mixes them across the images of a batch."""
        return token, clusters

    def combine(self, token: torch.Tensor, clusters: torch.Tensor) -> torch.Tensor:
        desc = torch.cat([F.normalize(token.float(), dim=-1), clusters.flatten(1)], dim=-1)
        return F.normalize(desc, dim=-1)

    def forward(
        self,
        patches: torch.Tensor,
        cls: torch.Tensor,
        grid: tuple[int, int],
        return_plan: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        plan = self.transport_plan(patches)
        desc = self.combine(*self.refine(self.token(cls), self.aggregate(patches, plan)))
        return (desc, plan) if return_plan else desc
