"""What the viewers show of matching along the route, computed from a (queries, map frames)
similarity matrix: each query's sequence scores (the filter's: its belief over the map), the
windowed drive behind its sequence match, and the score threshold a robot would act at. numpy
only: ``adapt.visualization.rerun_views`` draws it, for ``adapt inspect`` and ``adapt route
localize --rerun`` alike."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adapt.evaluation.precision_recall import OperatingPoint, pr_curve
from adapt.evaluation.sequence import build_matcher
from adapt.evaluation.sequence.windowed import WindowedMatcher


@dataclass
class AlongRoute:
    method: str  # a name of adapt.evaluation.sequence.MATCHERS
    starts: list[int]  # the first query of each stream (the matcher restarts there)
    scores: np.ndarray  # (Q, N) sequence scores per query; the filter's are its belief over the map
    top1: np.ndarray  # (Q,) the map frame (matrix column) of each query's sequence match
    drives: list[np.ndarray]  # windowed: per query, the map frames of the drive ending at its match, newest first


def stream_starts(ids) -> list[int]:
    """The first frame and every frame after a gap in the frame ids, where evaluation's
    ``match_along_route`` starts a new stream."""
    return [0, *(np.flatnonzero(np.diff(np.asarray(ids)) > 1) + 1).tolist()]


def along_route(similarities: np.ndarray, starts: list[int], method: str, settings: dict, top1=None) -> AlongRoute:
    """Replay the matcher over each stream of ``similarities`` (rows in temporal order), as
    evaluation and ``Localizer.step`` ran it (streaming equals offline); ``top1`` the matches
    it chose then (default: each row's best score), whose drives are drawn."""
    matcher = build_matcher(method, similarities.shape[1], **settings)
    scores = np.empty(similarities.shape, dtype=np.float64)
    best = np.empty(len(similarities), dtype=np.int64)
    drives = []
    for a, b in zip(starts, [*starts[1:], len(similarities)]):
        matcher.reset()
        for i in range(a, b):
            scores[i] = matcher.step(similarities[i].astype(np.float64))
            best[i] = int(np.argmax(scores[i])) if top1 is None else int(top1[i])
            if isinstance(matcher, WindowedMatcher):
                drives.append(matcher.drive(best[i]))
    return AlongRoute(method, list(starts), scores, best, drives)


def threshold_at(scores, correct, has_positive, precision: float) -> OperatingPoint | None:
    """The lowest top-1 score threshold at which these queries' accepted answers reach
    ``precision`` (``PRCurve.threshold_for_precision``); None when none does, or when no query
    has a true match to be right about."""
    try:
        return pr_curve(np.asarray(scores, np.float64), np.asarray(correct, bool), np.asarray(has_positive, bool)).threshold_for_precision(precision)
    except ValueError:
        return None
