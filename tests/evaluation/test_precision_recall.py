"""Precision-recall of accepted top-1 answers and the margin score, against hand counts and
naive loops."""

import numpy as np
import pytest

from adapt.evaluation.precision_recall import OperatingPoint, margin_scores, pr_curve, pr_summary
from adapt.evaluation.recall import recall_k

# six queries, hand-counted below: B and C tie at 0.8; C has no positive and is accepted
SCORES = np.array([0.9, 0.8, 0.8, 0.7, 0.6, 0.5])  # A B C D E F
CORRECT = np.array([True, True, False, False, True, False])
HAS_POS = np.array([True, True, False, True, True, True])  # 5 queries with a positive


def test_hand_counted_curve():
    curve = pr_curve(SCORES, CORRECT, HAS_POS)
    # threshold: accepted {..}, TP
    # 0.9: {A} 1 TP; 0.8: {A,B,C} 2 TP (B and C enter together); 0.7: +D 2 TP;
    # 0.6: +E 3 TP; 0.5: +F 3 TP
    assert curve.thresholds.tolist() == [0.9, 0.8, 0.7, 0.6, 0.5]
    assert curve.accepted.tolist() == [1, 3, 4, 5, 6]
    assert curve.tp.tolist() == [1, 2, 2, 3, 3]
    assert curve.n_positive == 5
    assert curve.precision == pytest.approx([1, 2 / 3, 1 / 2, 3 / 5, 1 / 2])
    assert curve.recall == pytest.approx([1 / 5, 2 / 5, 2 / 5, 3 / 5, 3 / 5])
    # AP = 0.2 * 1 + 0.2 * 2/3 + 0 * 1/2 + 0.2 * 3/5 + 0 * 1/2
    assert curve.auc() == pytest.approx(0.2 + 0.2 * 2 / 3 + 0.2 * 3 / 5)


def test_ties_cannot_be_split_by_a_threshold():
    # were B accepted before its tie C, precision would stay 1.0 up to recall 2/5
    curve = pr_curve(SCORES, CORRECT, HAS_POS)
    assert curve.recall_at_precision(1.0) == pytest.approx(0.2)
    assert curve.recall_at_precision(0.99) == pytest.approx(0.2)


def test_hand_counted_operating_points():
    curve = pr_curve(SCORES, CORRECT, HAS_POS)
    assert curve.threshold_for_precision(1.0) == OperatingPoint(0.9, 1.0, pytest.approx(0.2))
    assert curve.threshold_for_precision(2 / 3) == OperatingPoint(0.8, pytest.approx(2 / 3), pytest.approx(0.4))
    assert curve.threshold_for_precision(0.6) == OperatingPoint(0.6, pytest.approx(0.6), pytest.approx(0.6))
    # 0.5 is reached at 0.7 and again at 0.5: the lowest of them
    assert curve.threshold_for_precision(0.5) == OperatingPoint(0.5, 0.5, pytest.approx(0.6))
    assert curve.recall_at_precision(0.6) == pytest.approx(0.6)
    assert curve.recall_at_precision(0.0) == pytest.approx(0.6)


def test_no_threshold_reaches_the_precision():
    curve = pr_curve(np.array([0.9, 0.4]), np.array([False, True]), np.array([True, True]))
    assert curve.threshold_for_precision(0.6) is None
    assert curve.recall_at_precision(0.6) == 0.0
    assert curve.recall_at_precision(1.0) == 0.0


def test_perfect_ranking():
    curve = pr_curve(np.array([3.0, 2.0, 1.0]), np.ones(3, bool), np.ones(3, bool))
    assert curve.auc() == pytest.approx(1.0)
    assert pr_summary(curve) == {"AUC-PR": pytest.approx(1.0), "R@100%P": 1.0, "R@99%P": 1.0}


def test_summary_hand_count():
    summary = pr_summary(pr_curve(SCORES, CORRECT, HAS_POS))
    assert summary == {"AUC-PR": pytest.approx(0.2 + 0.2 * 2 / 3 + 0.2 * 3 / 5), "R@100%P": pytest.approx(0.2), "R@99%P": pytest.approx(0.2)}
    assert all(type(v) is float for v in summary.values())
    # metrics.json readers take R@<int> names for Recall@K: these must not look like one
    assert all(recall_k(k) is None for k in summary)


def naive_curve(scores, correct, has_pos):
    """Each distinct score as a threshold, counted by a loop over all queries."""
    rows = []
    for t in sorted(set(scores.tolist()), reverse=True):
        acc = sum(s >= t for s in scores)
        tp = sum(s >= t and c for s, c in zip(scores, correct))
        rows.append((t, tp / acc, tp / sum(has_pos)))
    return rows


def naive_ap(scores, correct, has_pos):
    """AP written another way: each correct query adds 1 / n_positive of recall, at the
    precision of the threshold equal to its score."""
    ap = 0.0
    for s, c in zip(scores, correct):
        if c:
            acc = sum(x >= s for x in scores)
            tp = sum(x >= s and k for x, k in zip(scores, correct))
            ap += tp / acc / sum(has_pos)
    return ap


def random_case(rng, q=60):
    scores = rng.integers(0, 15, q) / 10  # coarse, so ties are common
    has_pos = rng.random(q) < 0.8
    correct = has_pos & (rng.random(q) < scores / 1.5)
    has_pos[0] = correct[0] = True
    return scores, correct, has_pos


@pytest.mark.parametrize("seed", range(20))
def test_matches_naive_and_keeps_invariants_on_random_cases(seed):
    scores, correct, has_pos = random_case(np.random.default_rng(seed))
    curve = pr_curve(scores, correct, has_pos)
    naive = naive_curve(scores, correct, has_pos)
    assert curve.thresholds.tolist() == [t for t, _, _ in naive]
    assert curve.precision == pytest.approx([p for _, p, _ in naive])
    assert curve.recall == pytest.approx([r for _, _, r in naive])
    assert curve.auc() == pytest.approx(naive_ap(scores, correct, has_pos))

    assert ((curve.precision >= 0) & (curve.precision <= 1)).all()
    assert (np.diff(curve.recall) >= 0).all()
    assert (np.diff(curve.thresholds) < 0).all()
    assert 0 <= curve.auc() <= curve.recall[-1] <= 1
    assert curve.recall_at_precision(0.0) == curve.recall[-1]
    targets = np.linspace(0, 1, 21)
    recalls = [curve.recall_at_precision(p) for p in targets]
    assert all(a >= b for a, b in zip(recalls, recalls[1:]))
    for p in targets:
        point = curve.threshold_for_precision(p)
        if point is None:
            assert (curve.precision < p).all()
            continue
        # the lowest threshold meeting p: nothing below it meets p
        assert point.precision >= p and point.recall == curve.recall_at_precision(p)
        below = curve.thresholds < point.threshold
        assert (curve.precision[below] < p).all()
        assert point.recall == pytest.approx(max(r for _, pr, r in naive if pr >= p))


def test_average_precision_is_sklearns_rescaled():
    metrics = pytest.importorskip("sklearn.metrics")
    scores, correct, has_pos = random_case(np.random.default_rng(7))
    ap = metrics.average_precision_score(correct, scores)
    assert pr_curve(scores, correct, has_pos).auc() == pytest.approx(ap * correct.sum() / has_pos.sum())


def test_curve_is_read_only():
    curve = pr_curve(SCORES, CORRECT, HAS_POS)
    with pytest.raises(ValueError):
        curve.precision[0] = 0.0


@pytest.mark.parametrize(
    "scores, correct, has_pos, match",
    [
        (np.array([]), np.array([], bool), np.array([], bool), "non-empty"),
        (np.ones((2, 2)), np.ones(2, bool), np.ones(2, bool), "non-empty"),
        (np.array([1.0, 2.0]), np.ones(3, bool), np.ones(2, bool), "correct must"),
        (np.array([1.0, 2.0]), np.ones(2, bool), np.ones(3, bool), "has_positive must"),
        (np.array([1.0, np.nan]), np.ones(2, bool), np.ones(2, bool), "finite"),
        (np.array([1.0, np.inf]), np.ones(2, bool), np.ones(2, bool), "finite"),
        (np.array(["a", "b"]), np.ones(2, bool), np.ones(2, bool), "real numbers"),
        (np.array([1.0, 2.0]), np.array([1, 0]), np.ones(2, bool), "bool"),
        (np.array([1.0, 2.0]), np.array([True, False]), np.array([False, True]), "marked correct"),
    ],
)
def test_bad_input_is_a_value_error(scores, correct, has_pos, match):
    with pytest.raises(ValueError, match=match):
        pr_curve(scores, correct, has_pos)


def test_no_query_with_a_positive_is_a_value_error():
    with pytest.raises(ValueError, match="recall is undefined"):
        pr_curve(np.array([0.5, 0.4]), np.zeros(2, bool), np.zeros(2, bool))


@pytest.mark.parametrize("p", [-0.1, 1.5, float("nan")])
def test_precision_target_outside_unit_interval_is_a_value_error(p):
    with pytest.raises(ValueError, match="precision target"):
        pr_curve(SCORES, CORRECT, HAS_POS).threshold_for_precision(p)


def test_margin_hand_counted():
    sims = np.array(
        [
            [0.9, 0.85, 0.8, 0.6],  # 11 is the best's neighbour; 30 is the competitor: 0.9 - 0.8
            [0.9, 0.7, 0.5, -np.inf],  # 12 and 8 lie exactly at the window: no competitor, last valid 0.5
            [0.9, 0.88, 0.3, 0.2],  # 13 is 3 frames away, just outside the window: 0.9 - 0.88
            [0.9, 0.0, 0.0, 0.0],  # the best is the only valid slot: margin 0
            [0.5, 0.4, -0.2, -0.3],  # 10 is the best's neighbour, 2 the competitor, on the negative side
        ]
    )
    ids = np.array(
        [
            [10, 11, 30, 12],
            [10, 12, 8, -1],
            [10, 13, 11, 9],
            [5, -1, -1, -1],
            [9, 10, 2, 40],
        ]
    )
    assert margin_scores(sims, ids, 2) == pytest.approx([0.1, 0.4, 0.02, 0.0, 0.7])
    # window 0: only the best's own id is the same place, so rank 2 always competes
    assert margin_scores(sims, ids, 0) == pytest.approx([0.05, 0.2, 0.02, 0.0, 0.1])


def naive_margin(sims, ids, window):
    out = []
    for s, r in zip(sims, ids):
        valid = [(x, i) for x, i in zip(s, r) if i >= 0]
        best, best_id = valid[0]
        others = [x for x, i in valid[1:] if abs(i - best_id) > window]
        out.append(best - (others[0] if others else valid[-1][0]))
    return out


@pytest.mark.parametrize("seed", range(10))
def test_margin_matches_naive_on_random_cases(seed):
    rng = np.random.default_rng(seed)
    q, k = 30, 8
    sims = -np.sort(-rng.normal(size=(q, k)), axis=1)
    ids = rng.integers(0, 40, size=(q, k))
    n_valid = rng.integers(1, k + 1, q)
    ids[np.arange(k) >= n_valid[:, None]] = -1
    window = int(rng.integers(0, 6))
    assert margin_scores(sims, ids, window) == pytest.approx(naive_margin(sims, ids, window))
    assert (margin_scores(sims, ids, window) >= 0).all()


@pytest.mark.parametrize(
    "sims, ids, window, match",
    [
        (np.zeros((0, 3)), np.zeros((0, 3), int), 1, "non-empty"),
        (np.zeros((2, 3)), np.zeros((2, 2), int), 1, "one shape"),
        (np.zeros(3), np.zeros(3, int), 1, "non-empty"),
        (np.zeros((1, 2)), np.zeros((1, 2)), 1, "integers"),
        (np.zeros((1, 2)), np.array([[0, 1]]), -1, "positive_window"),
        (np.zeros((1, 2)), np.array([[0, 1]]), 1.5, "positive_window"),
        (np.zeros((1, 2)), np.array([[0, 1]]), True, "positive_window"),
        (np.zeros((1, 2)), np.array([[0, -2]]), 1, ">= 0"),
        (np.zeros((1, 2)), np.array([[-1, 1]]), 1, "rank 1"),
        (np.zeros((1, 3)), np.array([[0, -1, 2]]), 1, "after every valid"),
        (np.array([[1.0, np.nan]]), np.array([[0, 1]]), 1, "finite"),
        (np.array([[0.1, 0.5]]), np.array([[0, 1]]), 1, "descending"),
    ],
)
def test_margin_bad_input_is_a_value_error(sims, ids, window, match):
    with pytest.raises(ValueError, match=match):
        margin_scores(sims, ids, window)
