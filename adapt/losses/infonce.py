"""InfoNCE over in-batch negatives for (anchor, positive) descriptor pairs, and the mask that
keeps an anchor's near-duplicates out of its negatives."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def info_nce(
    anchor: torch.Tensor,
    positive: torch.Tensor,
    temperature: float = 0.07,
    symmetric: bool = False,
    ignore: torch.Tensor | None = None,
) -> torch.Tensor:
    """Cross-entropy of ``anchor @ positive.T / temperature`` (B, B) against the diagonal.

    Row i asks anchor i to pick its own positive among all B positives, so the other images
    of the batch are its negatives; the descriptors are expected L2-normalised (every head's
    output is), making the logits cosine similarities. ``symmetric`` averages in the
    transposed problem (each positive picks its anchor), as in CLIP.

    ``ignore`` (B, B) bool marks logit (i, j) as neither positive nor negative: it drops out of
    both directions' softmax (anchor i choosing among positives, and positive j choosing among
    anchors, which reads ``ignore.T``). Its diagonal is disregarded, so every row keeps its
    target and the loss stays finite.
    """
    if anchor.shape != positive.shape or anchor.ndim != 2:
        raise ValueError(f"anchor and positive must both be (B, D), got {tuple(anchor.shape)} and {tuple(positive.shape)}")
    logits = anchor.float() @ positive.float().T / temperature
    target = torch.arange(len(logits), device=logits.device)
    if ignore is not None:
        if ignore.shape != logits.shape:
            raise ValueError(f"ignore must be (B, B) = {tuple(logits.shape)}, got {tuple(ignore.shape)}")
        eye = torch.eye(len(logits), dtype=torch.bool, device=logits.device)
        logits = logits.masked_fill(ignore.to(logits.device, torch.bool) & ~eye, float("-inf"))
    loss = F.cross_entropy(logits, target)
    if symmetric:
        loss = (loss + F.cross_entropy(logits.T, target)) / 2
    return loss


def near_duplicate_mask(
    traversal_a: torch.Tensor,
    ids_a: torch.Tensor,
    traversal_p: torch.Tensor,
    ids_p: torch.Tensor,
    window: int,
    pos_a: torch.Tensor | None = None,
    pos_p: torch.Tensor | None = None,
    radius_m: float = 0.0,
) -> torch.Tensor:
    """``ignore`` for ``info_nce``: (i, j), j != i, where positive j is a frame of anchor i's
    traversal within ``window`` frame ids of it, or within ``radius_m`` metres of it where
    both have positions (``pos_*`` (B, 2), NaN rows where a traversal has none).

    Such a frame shows anchor i's place (it could have been drawn as its positive), so it is
    no negative; the same frame drawn twice is at distance 0 and always masked. Frames of
    other traversals are never masked: their correspondence is the ground truth that training
    must not use, and the sampler keeps them out of a batch anyway.
    """
    same = traversal_a[:, None] == traversal_p[None, :]
    near = (ids_a[:, None] - ids_p[None, :]).abs() <= window
    if radius_m > 0 and pos_a is not None and pos_p is not None:
        # differences first: UTM coordinates are large, their squares cancel badly; NaN
        # distances (no positions) compare False
        dist = (pos_a.double()[:, None] - pos_p.double()[None, :]).square().sum(-1).sqrt()
        near |= dist <= radius_m
    mask = same & near
    mask.fill_diagonal_(False)
    return mask
