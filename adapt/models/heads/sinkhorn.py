"""Log-space Sinkhorn for entropy-regularised optimal transport (Cuturi 2013).

The optimal plan of ``max <P, S> + reg * H(P)`` under ``P 1 = r`` and ``P^T 1 = c`` is
``P = diag(a) exp(S / reg) diag(b)``; Sinkhorn finds the scalings by alternately fixing the
row and the column marginals. Working with log-scalings turns each normalisation into a
log-sum-exp subtraction, which stays finite for the sharp kernels a small ``reg`` gives and
for marginals that differ by orders of magnitude (SALAD's dustbin).
"""

from __future__ import annotations

import torch


def sinkhorn(
    scores: torch.Tensor,
    log_rows: torch.Tensor,
    log_cols: torch.Tensor,
    iters: int = 3,
    reg: float = 1.0,
) -> torch.Tensor:
    """Log transport plan for ``scores`` (..., R, C) and log-marginals (..., R) and (..., C).

    Each iteration rescales the rows to ``exp(log_rows)`` and then the columns to
    ``exp(log_cols)``, so the column marginals hold exactly after any number of iterations and
    the row marginals converge (the marginals must have equal totals for that). Returns
    ``log P`` in float32 (or the input's wider dtype): log-space accuracy matters more than
    speed here and the tensors are only (..., R, C). Memory is O(iters * R * C) per batch
    element when autograd keeps the intermediates.
    """
    if iters < 1:
        raise ValueError(f"sinkhorn needs at least one iteration, got {iters}")
    if reg <= 0:
        raise ValueError(f"sinkhorn regularisation must be positive, got {reg}")
    dtype = torch.promote_types(scores.dtype, torch.float32)
    log_k = scores.to(dtype) / reg
    log_rows = log_rows.to(dtype)
    log_cols = log_cols.to(dtype)
    v = torch.zeros_like(log_k[..., 0, :])
    for _ in range(iters):
        u = log_rows - torch.logsumexp(log_k + v.unsqueeze(-2), dim=-1)
        v = log_cols - torch.logsumexp(log_k + u.unsqueeze(-1), dim=-2)
    return log_k + u.unsqueeze(-1) + v.unsqueeze(-2)
