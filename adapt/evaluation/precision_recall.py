"""Confidence metrics a robot can act on: precision and recall of accepted top-1 answers.

Each query gets one answer, its top-1 match, with a score (higher = more confident); a robot
accepts the answer when score >= threshold. As in VPR-Bench (Zaffar et al., IJCV 2021), at a
threshold the accepted queries are the predictions and a true positive (TP) is an accepted
query whose top-1 match is correct:

- precision = TP / accepted;
- recall = TP / (queries that have at least one true match in the database). A query
  without any positive can never be right, so it stays out of the recall denominator, but
  when it is accepted it counts as a false positive.

``pr_curve`` sweeps every distinct score as a threshold, ``margin_scores`` is an alternative
score (how far the best match stands above its first competitor from another place) and
``pr_summary`` gives the numbers metrics.json records.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OperatingPoint:
    threshold: float  # accept a top-1 answer when its score >= threshold
    precision: float  # TP / accepted at that threshold
    recall: float  # TP / queries with a positive at that threshold


# eq=False: field-wise == on arrays has no single truth value
@dataclass(frozen=True, eq=False)
class PRCurve:
    """One point per distinct score, thresholds descending (T = number of distinct scores).

    The arrays are read-only, so a curve stays what ``pr_curve`` computed.
    """

    thresholds: np.ndarray  # (T,) float, strictly descending
    precision: np.ndarray  # (T,) float in [0, 1]: tp / accepted
    recall: np.ndarray  # (T,) float in [0, 1], non-decreasing: tp / n_positive
    tp: np.ndarray  # (T,) int: accepted queries whose top-1 match is correct
    accepted: np.ndarray  # (T,) int: queries with score >= threshold
    n_positive: int  # queries with at least one true match in the database (> 0)

    def auc(self) -> float:
        """Area under the PR curve as average precision: sum over thresholds i of
        (recall_i - recall_{i-1}) * precision_i with recall_0 = 0.

        This is the step-wise, non-interpolated AP that sklearn's average_precision_score
        computes, except that recall counts every query with a positive: it equals
        sklearn's value on (correct, scores) times sum(correct) / n_positive, and is at most
        the final recall.
        """
        gained = np.diff(self.recall, prepend=0.0)
        return float(np.sum(gained * self.precision))

    def recall_at_precision(self, p: float) -> float:
        """The largest recall among thresholds whose precision >= p; 0.0 when none reaches p
        (p = 1.0 is recall at 100 % precision)."""
        point = self.threshold_for_precision(p)
        return point.recall if point is not None else 0.0

    def threshold_for_precision(self, p: float) -> OperatingPoint | None:
        """The lowest threshold whose precision >= p (the most permissive, so the most recall
        these queries allow at that precision), with the precision and recall reached there;
        None when no threshold reaches p.

        This is how a route calibrates its threshold. The precision holds for the queries it
        was chosen on; a threshold chosen on one set of queries must be applied to others, so
        calibrate on frames adaptation did not train on (a model is over-confident on the
        frames it learnt).
        """
        p = _probability(p)
        meets = np.flatnonzero(self.precision >= p)
        if not meets.size:
            return None
        i = meets[-1]
        return OperatingPoint(float(self.thresholds[i]), float(self.precision[i]), float(self.recall[i]))


def _probability(p: float) -> float:
    p = float(p)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"precision target must lie in [0, 1]; got {p}")
    return p


def _flags(name: str, x, n: int) -> np.ndarray:
    x = np.asarray(x)
    if x.dtype != bool or x.shape != (n,):
        raise ValueError(f"{name} must be a bool array of shape ({n},) like scores; got {x.dtype} {x.shape}")
    return x


def _read_only(x: np.ndarray) -> np.ndarray:
    x.setflags(write=False)
    return x


def pr_curve(scores, correct, has_positive) -> PRCurve:
    """The precision-recall curve of accepting top-1 answers with score >= threshold.

    ``scores`` (Q,) float, higher = more confident; ``correct`` (Q,) bool, the top-1 match is
    a true match; ``has_positive`` (Q,) bool, the query has at least one true match in the
    database (a correct query must have one). Every distinct score is a threshold, in
    descending order; equal scores enter together, since no threshold can accept one and
    reject the other. When no query has a positive, recall has no denominator: ValueError
    rather than a recall of 0, which would read as a model that finds nothing.
    """
    scores = np.asarray(scores)
    if scores.ndim != 1 or not scores.size:
        raise ValueError(f"scores must be a non-empty (Q,) array; got shape {scores.shape}")
    if scores.dtype.kind not in "iuf":
        raise ValueError(f"scores must be real numbers; got dtype {scores.dtype}")
    scores = scores.astype(np.float64)
    if not np.isfinite(scores).all():
        raise ValueError("scores must be finite: a NaN or infinite score has no place in the threshold order")
    correct = _flags("correct", correct, len(scores))
    has_positive = _flags("has_positive", has_positive, len(scores))
    if (correct & ~has_positive).any():
        raise ValueError("a query marked correct has no positive in has_positive")
    n_positive = int(has_positive.sum())
    if not n_positive:
        raise ValueError("no query has a positive in the database: recall is undefined")

    order = np.argsort(-scores, kind="stable")
    ranked = scores[order]
    # the last query of each group of equal scores: a threshold admits the whole group
    ends = np.append(np.flatnonzero(ranked[1:] != ranked[:-1]), len(ranked) - 1)
    tp = np.cumsum(correct[order])[ends]
    accepted = ends + 1
    return PRCurve(
        thresholds=_read_only(ranked[ends]),
        precision=_read_only(tp / accepted),
        recall=_read_only(tp / n_positive),
        tp=_read_only(tp),
        accepted=_read_only(accepted),
        n_positive=n_positive,
    )


def margin_scores(similarities, ranked_ids, positive_window: int) -> np.ndarray:
    """(Q,) confidence: the best similarity less that of its first competitor from another place.

    ``similarities`` (Q, K) are the top-K scores per query, sorted descending (higher = more
    similar); ``ranked_ids`` (Q, K) their database route frame ids, -1 marking an empty slot
    (empty slots trail the valid ones, as FAISS returns them; their similarities are ignored).
    The competitor is the first of ranks 2..K whose id differs from the best's by more than
    ``positive_window`` frames: the best's own neighbours show the same place, so a close
    second among them is agreement, not doubt. When no competitor lies within the top K, the
    last valid score stands in: the real competitor scores at most that, so the margin is
    a lower bound (0 when the best is the only valid slot). A difference, not a ratio:
    similarities can be zero or negative, where a ratio loses its order.
    """
    sims = np.asarray(similarities)
    ids = np.asarray(ranked_ids)
    if sims.ndim != 2 or not sims.size or ids.shape != sims.shape:
        raise ValueError(f"similarities and ranked_ids must be non-empty (Q, K) arrays of one shape; got {sims.shape} and {ids.shape}")
    if sims.dtype.kind not in "iuf" or ids.dtype.kind not in "iu":
        raise ValueError(f"similarities must be real and ranked_ids integers; got {sims.dtype} and {ids.dtype}")
    if isinstance(positive_window, bool) or not isinstance(positive_window, (int, np.integer)) or positive_window < 0:
        raise ValueError(f"positive_window must be a whole number of frames >= 0; got {positive_window!r}")
    if (ids < -1).any():
        raise ValueError("ranked_ids must be frame ids >= 0, or -1 for an empty slot")
    valid = ids >= 0
    n_valid = valid.sum(axis=1)
    if not valid[:, 0].all():
        raise ValueError("every query needs a retrieval at rank 1; a row starts with an empty slot")
    if (valid != (np.arange(ids.shape[1]) < n_valid[:, None])).any():
        raise ValueError("empty slots (-1) must come after every valid one in a row")
    if not np.isfinite(sims[valid]).all():
        raise ValueError("similarities of valid slots must be finite")
    s = np.where(valid, sims, 0.0).astype(np.float64)
    if ((s[:, 1:] > s[:, :-1]) & valid[:, 1:]).any():
        raise ValueError("similarities must be sorted descending in each row (negate distances first)")

    rows = np.arange(len(s))
    # rank 1 never qualifies: its id differs from itself by 0 <= positive_window
    competitor = valid & (np.abs(ids - ids[:, :1]) > positive_window)
    found = competitor.any(axis=1)
    second = np.where(found, s[rows, competitor.argmax(axis=1)], s[rows, n_valid - 1])
    return s[:, 0] - second


def pr_summary(curve: PRCurve) -> dict[str, float]:
    """The metrics.json entries of a curve: AUC-PR (average precision, ``PRCurve.auc``) and
    recall at 100 % and at 99 % precision."""
    return {
        "AUC-PR": curve.auc(),
        "R@100%P": curve.recall_at_precision(1.0),
        "R@99%P": curve.recall_at_precision(0.99),
    }
