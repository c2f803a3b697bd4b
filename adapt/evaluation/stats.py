"""Paired significance of a Recall@1 difference between two models on the same queries."""

from __future__ import annotations

import numpy as np


def sign_flip_test(diff: np.ndarray, rounds: int = 10_000, seed: int = 0) -> float:
    """Two-sided p-value of a paired sign-flip (permutation) test that ``mean(diff)`` is 0.

    ``diff`` holds one value per query: model A's correctness minus model B's (0/1, or a
    fraction when each model is the average of several seeds). Under the null hypothesis
    each query's difference is as likely to have either sign, so the observed |mean| is
    compared with that of ``rounds`` random sign flips. On 0/1 differences this is McNemar's
    test (only the discordant queries move the mean), exact in the limit of many rounds.
    The observed assignment counts as one of the flips, so p is never 0.
    """
    diff = np.asarray(diff, dtype=np.float64)
    if diff.ndim != 1 or not len(diff):
        raise ValueError(f"need a non-empty 1-D array of per-query differences, got shape {diff.shape}")
    observed = abs(diff.mean())
    signs = np.random.default_rng(seed).choice((-1.0, 1.0), size=(rounds, len(diff)))
    flipped = np.abs(signs @ diff) / len(diff)
    # a tolerance for float ties: a flip that reproduces the observed |mean| counts as extreme
    extreme = int((flipped >= observed - 1e-12).sum())
    return (extreme + 1) / (rounds + 1)
