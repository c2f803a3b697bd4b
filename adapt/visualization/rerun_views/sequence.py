"""Matching along the route: the sequence matches' trajectory over the similarity matrix (and
the windowed drive behind the current one), the filter's belief over the map against time, and
each query's top-1 score against the threshold a robot would act at."""

from __future__ import annotations

import numpy as np
import rerun as rr

from adapt.visualization.rerun_views.plots import log_matrix, log_similarity_current, matrix_step
from adapt.visualization.rerun_views.style import BLUE, CYAN, GREEN, ORANGE, RED

# beliefs are shown as log10: a peaked posterior is 1 at one frame and ~0 elsewhere, so a linear
# scale would hide where else it looks; below this it is nowhere
BELIEF_FLOOR = 1e-6
SCORES = ("single_frame", "sequence")


def _cells(rows: np.ndarray, cols: np.ndarray, shape) -> np.ndarray:
    """(x, y) of matrix cells' centres in the strided matrix image."""
    return (np.stack([cols, rows], 1).astype(np.float32) + 0.5) / matrix_step(shape)


def log_trajectory(rec, entity: str, top1: np.ndarray, starts: list[int], shape) -> None:
    """Every query's sequence match as a path over the matrix ``entity`` (rows: queries in
    route order), broken where a new stream starts."""
    cells = _cells(np.arange(len(top1)), np.asarray(top1), shape)
    strips = [cells[a:b] for a, b in zip(starts, [*starts[1:], len(cells)])]
    rec.log(f"{entity}/trajectory", rr.LineStrips2D(strips, colors=[CYAN], radii=-1.0, draw_order=2.5), static=True)


def log_drive(rec, row: int, cols: np.ndarray, shape, correct: bool | None) -> None:
    """The windowed drive behind the current query's sequence match: its map frame at the
    query ``row`` and each of the L - 1 queries before."""
    cells = _cells(row - np.arange(len(cols)), np.asarray(cols), shape)
    colour = CYAN if correct is None else GREEN if correct else RED
    rec.log(
        "similarity/drive",
        rr.LineStrips2D([cells], colors=[colour], radii=-2.0, draw_order=3.5),
        rr.Points2D(cells, colors=[colour], radii=-3.0, draw_order=3.6),
    )


def log_belief(rec, belief: np.ndarray, top1: np.ndarray, starts: list[int]) -> None:
    """The filter's (queries, map frames) posterior, row after row, and its most likely frames."""
    log_matrix(rec, "belief", np.log10(np.maximum(belief, BELIEF_FLOOR)))
    log_trajectory(rec, "belief", top1, starts, belief.shape)


def log_belief_current(rec, row: int, top1: int, shape, correct: bool | None) -> None:
    log_similarity_current(rec, row, top1, shape, correct, entity="belief")


def log_score_styles(rec, mode: str, what: str, threshold: str | None) -> None:
    """``mode`` one of SCORES; ``what`` names its score; ``threshold`` labels its threshold line
    (None: no threshold, and no line)."""
    rec.log(f"scores/{mode}/top1", rr.SeriesLines(colors=[BLUE], names=[f"top-1 {what}"]), static=True)
    if threshold is not None:
        rec.log(f"scores/{mode}/threshold", rr.SeriesLines(colors=[ORANGE], names=[threshold]), static=True)


def log_score(rec, mode: str, score: float, threshold: float | None) -> None:
    """The current query's top-1 score; the threshold as a point on a flat series, so that it
    is drawn as a line across the plot."""
    rec.log(f"scores/{mode}/top1", rr.Scalars(float(score)))
    if threshold is not None:
        rec.log(f"scores/{mode}/threshold", rr.Scalars(float(threshold)))
