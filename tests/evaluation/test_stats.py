"""The paired sign-flip test against an exact enumeration and McNemar's exact binomial test."""

import itertools
import math

import numpy as np
import pytest

from adapt.evaluation.stats import sign_flip_test


def exact_sign_flip(diff):
    """Every one of the 2^n sign assignments, counted."""
    observed = abs(sum(diff) / len(diff))
    flips = [abs(sum(s * d for s, d in zip(signs, diff)) / len(diff)) for signs in itertools.product((-1, 1), repeat=len(diff))]
    return sum(f >= observed - 1e-12 for f in flips) / len(flips)


def mcnemar_exact(b, c):
    """Two-sided exact McNemar: b discordant pairs one way, c the other, Binomial(b + c, 1/2)."""
    n, k = b + c, min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


@pytest.mark.parametrize("diff", [[1, 1, 1, 0, 0, -1, 0, 1], [0.5, -1 / 3, 1, 2 / 3, 0, 0, -1, 1 / 3, 1, 1]])
def test_matches_the_exact_enumeration(diff):
    assert sign_flip_test(np.array(diff), rounds=200_000) == pytest.approx(exact_sign_flip(diff), abs=0.005)


@pytest.mark.parametrize("b, c", [(9, 2), (5, 5), (12, 1), (3, 0)])
def test_is_mcnemar_on_binary_outcomes(b, c):
    # b queries right only for model A, c only for model B, 30 where both agree
    diff = np.array([1.0] * b + [-1.0] * c + [0.0] * 30)
    assert sign_flip_test(diff, rounds=200_000) == pytest.approx(mcnemar_exact(b, c), abs=0.005)


def test_no_difference_is_not_significant_and_p_is_never_zero():
    assert sign_flip_test(np.zeros(100)) == 1.0
    assert 0 < sign_flip_test(np.ones(100), rounds=999) <= 1 / 1000


def test_rejects_empty_input():
    with pytest.raises(ValueError, match="non-empty"):
        sign_flip_test(np.array([]))
