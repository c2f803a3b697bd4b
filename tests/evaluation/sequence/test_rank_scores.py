"""Rank scores: each map frame's rank in its row as a normal quantile, against a naive count."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm

from adapt.evaluation.recall import recall_at_k
from adapt.evaluation.sequence import build_matcher, normal_quantile, rank_scores


def naive_ranks(row):
    """Per value: how many values lie below it, plus half of the others equal to it."""
    return np.array([(row < v).sum() + ((row == v).sum() - 1) / 2 for v in row])


def test_the_normal_quantile_matches_scipy_across_both_tails():
    p = np.concatenate([np.geomspace(1e-12, 0.02425, 200), np.linspace(0.02, 0.98, 500), 1 - np.geomspace(1e-12, 0.02425, 200)])
    assert np.allclose(normal_quantile(p), norm.ppf(p), rtol=2e-9, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_rank_scores_are_the_naive_ranks_quantiles_with_ties_shared(seed):
    rng = np.random.default_rng(seed)
    row = np.round(rng.normal(0.9, 0.05, 60), 2)  # rounded: many ties
    want = norm.ppf((naive_ranks(row) + 0.5) / len(row))
    got = rank_scores(row)
    assert np.allclose(got, want, atol=1e-9)
    # equal similarities get equal scores, and the order of the row is kept
    assert all(got[i] == got[j] for i in range(60) for j in range(60) if row[i] == row[j])
    assert np.array_equal(np.argsort(-got, kind="stable"), np.argsort(-row, kind="stable"))


def test_with_rank_scores_a_one_frame_window_is_single_frame_recall_exactly():
    rng = np.random.default_rng(3)
    sims = rng.normal(0.95, 0.02, (25, 40))
    positives = [np.array([t + 5]) for t in range(25)]
    scores = build_matcher("windowed", 40, length=1, scores="rank").match(sims)
    single, sequence = (recall_at_k(np.argsort(-s, axis=1, kind="stable")[:, :5], positives, (1, 5)) for s in (sims, scores))
    assert sequence.recalls == single.recalls


def test_rank_scores_do_not_depend_on_the_spread_of_the_row():
    # cosines crowded near 1 above a long low tail: the z-score of the best is squeezed, its rank is not
    row = np.r_[np.linspace(0.97, 0.99, 50), 0.995, np.linspace(0.3, 0.6, 10)]
    z = (row - row.mean()) / row.std()
    assert z.max() < 1.0 and rank_scores(row).max() == pytest.approx(norm.ppf(1 - 0.5 / row.size))
    assert np.allclose(rank_scores(0.5 * row + 3), rank_scores(row))
