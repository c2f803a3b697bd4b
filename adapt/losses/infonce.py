"""InfoNCE over in-batch negatives for (anchor, positive) descriptor pairs."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def info_nce(
    anchor: torch.Tensor,
    positive: torch.Tensor,
    temperature: float = 0.07,
    symmetric: bool = False,
) -> torch.Tensor:
    """Cross-entropy of ``anchor @ positive.T / temperature`` (B, B) against the diagonal.

    Row i asks anchor i to pick its own positive among all B positives, so the other images
    of the batch are its negatives; the descriptors are expected L2-normalised (every head's
    output is), making the logits cosine similarities. ``symmetric`` averages in the
    transposed problem (each positive picks its anchor), as in CLIP.
    """
    if anchor.shape != positive.shape or anchor.ndim != 2:
        raise ValueError(f"anchor and positive must both be (B, D), got {tuple(anchor.shape)} and {tuple(positive.shape)}")
    logits = anchor.float() @ positive.float().T / temperature
    target = torch.arange(len(logits), device=logits.device)
    loss = F.cross_entropy(logits, target)
    if symmetric:
        loss = (loss + F.cross_entropy(logits.T, target)) / 2
    return loss
