"""Recall@K: the one place in adapt that decides whether a retrieval is correct."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

RECALL_NAME = re.compile(r"^R@(\d+)$")  # the metric names of Recall@K in metrics.json and results tables
# every metric of a query traversal that a results table may show: Recall@K and the summaries
# of its top-1 precision-recall, single-frame or along the route (the "seq " prefix)
METRIC_NAME = re.compile(r"^(seq )?(R@\d+|AUC-PR|R@100%P|R@99%P)$")
METRIC_FORMS = "R@K, AUC-PR, R@100%P, R@99%P, each also with the prefix 'seq '"


def recall_k(name: str) -> int | None:
    """K of a Recall@K metric name (``R@5`` -> 5), None for any other name."""
    m = RECALL_NAME.match(name)
    return int(m[1]) if m else None


@dataclass(frozen=True)
class RecallResult:
    recalls: dict[int, float]  # K -> fraction of evaluated queries with a true match in the top K
    correct: np.ndarray  # (Q, K_max) bool: is the retrieval at each rank a true match
    first_positive_rank: np.ndarray  # (Q,) 1-based rank of the first true match, 0 if none retrieved
    has_positive: np.ndarray  # (Q,) bool: the query has at least one true match in the database
    n_evaluated: int  # queries that count (those with a positive)


def recall_at_k(ranked: np.ndarray, positives: Sequence[np.ndarray], ks: Sequence[int]) -> RecallResult:
    """Recall@K over queries that have at least one true match in the database.

    ``ranked`` is (Q, K_max) database indices sorted by decreasing similarity (-1 marks an
    empty slot, as FAISS returns when the database is smaller than K_max); ``positives[q]``
    holds the database indices that show query q's place. Queries without any positive
    cannot be answered correctly by any method and are left out of the denominator, as in
    the VPR-Bench and SALAD evaluations; ``n_evaluated`` reports how many remain.
    """
    ranked = np.asarray(ranked)
    if ranked.ndim != 2 or len(ranked) != len(positives):
        raise ValueError(f"ranked must be (Q, K) with Q = len(positives); got {ranked.shape} and {len(positives)}")
    ks = sorted(set(int(k) for k in ks))
    if not ks or ks[0] < 1 or ks[-1] > ranked.shape[1]:
        raise ValueError(f"ks {ks} must lie in 1..{ranked.shape[1]} (retrieved per query)")
    correct = np.zeros(ranked.shape, dtype=bool)
    has_pos = np.zeros(len(positives), dtype=bool)
    for q, pos in enumerate(positives):
        pos = np.asarray(pos)
        has_pos[q] = pos.size > 0
        if pos.size:
            correct[q] = np.isin(ranked[q], pos) & (ranked[q] >= 0)
    hit = correct.any(axis=1)
    first = np.where(hit, correct.argmax(axis=1) + 1, 0)
    n = int(has_pos.sum())
    recalls = {k: float(correct[has_pos, :k].any(axis=1).mean()) if n else float("nan") for k in ks}
    return RecallResult(recalls, correct, first, has_pos, n)
