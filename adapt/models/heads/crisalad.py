"""CriSALAD: SALAD whose per-image tokens attend across the images of a batch, in the spirit
of CricaVPR's cross-image encoder."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from adapt.models.heads.registry import register
from adapt.models.heads.salad import SALAD, SALADArgs
from adapt.utils.fields import at_least, rule


def heads_problem(cluster_dim: int, cross_heads: int) -> str | None:
    """Why ``cross_heads`` attention heads cannot split tokens of width ``cluster_dim``, or
    None: the rule both the config check and the constructor apply."""
    if cluster_dim % cross_heads:
        return f"cross_heads={cross_heads}: must divide cluster_dim ({cluster_dim})"
    return None


@dataclass(frozen=True)
class CriSALADArgs(SALADArgs):
    # cross-image transformer encoder layers (CricaVPR uses 2)
    cross_layers: int = rule(2, at_least(1))
    # attention heads of those layers; must divide cluster_dim
    cross_heads: int = rule(4, at_least(1))
    # true: at test time too the encoder attends across the images of each forward batch, as
    # CricaVPR's does (Lu-Feng/CricaVPR network.py encodes along the batch axis in eval mode
    # as well; test.py feeds it the database, then the queries, in loaders of infer_batch_size
    # = 16 consecutive images), so a descriptor depends on its batch: eval.batch_size and the
    # frames' order | false: each image attends only to itself, whatever shares its batch
    eval_cross_image: bool = True

    def cross_check(self) -> str | None:
        """The rule that ties two fields together (``adapt.utils.fields.validate`` asks)."""
        return heads_problem(self.cluster_dim, self.cross_heads)


@register("crisalad", CriSALADArgs)
class CriSALAD(SALAD):
    """SALAD plus a small transformer encoder over the images of a batch.

    Each image contributes m + 1 tokens of width l: its m intra-normalised cluster descriptors
    and its global token projected to l. As in CricaVPR the encoder runs along the batch axis,
    one sequence per token slot, so cluster k of an image attends to cluster k of the other
    images (and the global tokens to each other). Outputs are re-normalised per cluster; the
    global token gets the encoder's update as a residual through a projection back to g.

    In eval mode ``eval_cross_image`` chooses between CricaVPR's test-time rule (attention
    across the batch, as in training: an image's descriptor depends on the images it is
    extracted with) and per-image encoding (sequences of length one: the map and the queries
    are described by one function of the image, whatever shares its batch).
    """

    def __init__(self, dim: int, cross_layers: int = 2, cross_heads: int = 4, cross_dropout: float = 0.1, eval_cross_image: bool = True, **salad):
        """``salad`` holds SALAD's own arguments (clusters, cluster_dim, token_dim, ...)."""
        super().__init__(dim, **salad)
        # a plain attribute, so the model fingerprint (head_structure) tells the two modes apart
        self.eval_cross_image = eval_cross_image
        cluster_dim, token_dim = self.cluster_dim, self.token_dim
        problem = heads_problem(cluster_dim, cross_heads)
        if problem:
            raise ValueError(problem)
        layer = nn.TransformerEncoderLayer(
            d_model=cluster_dim,
            nhead=cross_heads,
            dim_feedforward=4 * cluster_dim,
            dropout=cross_dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.cross = nn.TransformerEncoder(layer, num_layers=cross_layers, enable_nested_tensor=False)
        self.token_in = nn.Linear(token_dim, cluster_dim)
        self.token_out = nn.Linear(cluster_dim, token_dim)

    def refine(self, token: torch.Tensor, clusters: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, g), (B, m, l) -> the same shapes after attention across the batch (train mode,
        and eval mode under ``eval_cross_image``) or within each image alone."""
        b, m, l = clusters.shape
        tokens = torch.cat([self.token_in(token).unsqueeze(1).to(clusters.dtype), clusters], dim=1)
        slots = tokens.transpose(0, 1)  # (m + 1, B, l): one sequence over images per slot
        if not (self.training or self.eval_cross_image):
            slots = slots.reshape((m + 1) * b, 1, l)
        out = self.cross(slots).reshape(m + 1, b, l).transpose(0, 1)
        token = token.float() + self.token_out(out[:, 0]).float()
        return token, F.normalize(out[:, 1:].float(), dim=-1)
