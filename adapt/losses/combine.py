"""Weighted sum of named loss terms, e.g. L = l_ret * InfoNCE + l_dist * DINO."""

from __future__ import annotations

from collections.abc import Mapping

import torch


def combine_losses(terms: Mapping[str, torch.Tensor], weights: Mapping[str, float]) -> tuple[torch.Tensor, dict[str, float]]:
    """``sum(weights[k] * terms[k])`` and a log of each unweighted term plus ``total``.

    Every term needs a weight and every weight a term: a misspelt name would otherwise drop a
    loss silently. The logged values are Python floats (one host sync per term).
    """
    if set(terms) != set(weights):
        raise ValueError(f"loss terms {sorted(terms)} and weights {sorted(weights)} must name the same losses")
    if not terms:
        raise ValueError("combine_losses needs at least one term")
    total = sum(float(weights[k]) * v for k, v in terms.items())
    logged = {k: float(v.detach()) for k, v in terms.items()}
    logged["total"] = float(total.detach())
    return total, logged
