"""benchmarks/sequence.py's insertion measures, on hand-made similarity matrices (no model)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from adapt.evaluation.sequence import SequenceSettings
from adapt.utils.paths import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
bench = pytest.importorskip("sequence")


def test_recovered_after_counts_to_the_first_run_of_right_frames():
    right = np.array([0, 0, 1, 0] + [1] * 12, dtype=bool)
    reference = np.ones(16, dtype=bool)
    # a naive scan: the first k with frames k..k+9 all right
    assert bench.recovered_after(right, reference) == next(k for k in range(16) if right[k : k + bench.RECOVERED].all()) == 4
    # a frame the uninterrupted stream gets wrong as well is not the insertion's cost
    assert bench.recovered_after(right, reference & (np.arange(16) != 3)) == 2
    # never right for ten frames in a row: every frame left is counted
    assert bench.recovered_after(np.zeros(8, dtype=bool), np.ones(8, dtype=bool)) == 8


def diagonal(q: int, n: int, rng) -> np.ndarray:
    """(q, n) similarities of a drive at one map frame per query: high on the diagonal."""
    sims = rng.normal(0.0, 0.05, (q, n))
    sims[np.arange(q), np.arange(q) % n] += 1.0
    return sims


def test_an_insertion_is_rejected_and_recovered_from():
    rng = np.random.default_rng(0)
    sims = diagonal(60, 60, rng)
    positives = [np.array([i]) for i in range(60)]
    foreign = rng.normal(0.0, 0.05, (10, 60))  # favours no map frame
    out = bench.inserted_stream(sims, foreign, positives, "filter", SequenceSettings(agreement=0.3), 30)
    assert out["inserted"] == 10 and out["accepted"] == 0
    # the belief drove on ten frames while the robot was away: it is found again, and a reset
    # at the return, which starts from uniform on a clean diagonal, is right at once
    assert out["reset_right_after"] == 0 and 0 <= out["right_after"] < 30 and out["same_after"] >= out["right_after"]


def test_insertions_take_three_stretches_at_three_places(monkeypatch):
    calls = []
    monkeypatch.setattr(bench, "inserted_stream", lambda sims, foreign, *a: calls.append((foreign[:, 0].tolist(), a[-1])) or {})
    other = np.zeros((40, 5))  # descriptors whose first column says their row
    other[:, 0] = np.arange(40)
    d_db = np.eye(5)
    assert len(bench.insertions(np.zeros((20, 5)), other, d_db, [], "filter", SequenceSettings())) == 3
    assert [at for _, at in calls] == [5, 10, 15]
    assert [f[0] for f, _ in calls] == [0, 13, 26] and all(len(f) == 10 for f, _ in calls)
