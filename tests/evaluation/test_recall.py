import numpy as np
import pytest

from adapt.evaluation.recall import recall_at_k, recall_k


def test_lesson_worked_example():
    # rank 1 is #117 (a look-alike street), rank 2 is the true place #42, rank 3 its neighbour #43
    ranked = np.array([[117, 42, 43]])
    result = recall_at_k(ranked, [np.array([42, 43])], ks=(1, 3))
    assert result.recalls == {1: 0.0, 3: 1.0}
    assert result.first_positive_rank.tolist() == [2]
    assert result.correct.tolist() == [[False, True, True]]


def naive_recall(ranked, positives, k):
    hits = [any(r in set(p) for r in row[:k]) for row, p in zip(ranked, positives) if len(p)]
    return sum(hits) / len(hits)


def test_matches_naive_on_random_cases():
    rng = np.random.default_rng(0)
    ranked = np.stack([rng.permutation(50)[:10] for _ in range(40)])
    positives = [rng.choice(50, size=rng.integers(0, 4), replace=False) for _ in range(40)]
    result = recall_at_k(ranked, positives, ks=(1, 5, 10))
    for k in (1, 5, 10):
        assert result.recalls[k] == pytest.approx(naive_recall(ranked, positives, k))
    assert result.n_evaluated == sum(len(p) > 0 for p in positives)


def test_queries_without_positive_are_not_counted_and_empty_slots_never_match():
    ranked = np.array([[3, -1], [0, 1]])
    result = recall_at_k(ranked, [np.array([], dtype=int), np.array([1])], ks=(1, 2))
    assert result.n_evaluated == 1
    assert result.recalls == {1: 0.0, 2: 1.0}
    assert not result.correct[0].any()


def test_k_beyond_retrieved_is_an_error():
    with pytest.raises(ValueError, match="ks"):
        recall_at_k(np.zeros((1, 3), int), [np.array([0])], ks=(5,))


def test_recall_k_reads_only_recall_metric_names():
    assert [recall_k(n) for n in ("R@1", "R@25", "R@", "r@5", "R@5x", "xR@5", "mAP")] == [1, 25, None, None, None, None, None]
