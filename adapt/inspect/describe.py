"""What ``adapt inspect``'s views say, as text and numbers (no rerun here): photo labels, the
run's document, where the route's frames are plotted, and the score thresholds.

A run directory has no calibrated map (``adapt route map`` calibrates a route's): the threshold
on its score plots is the one that reaches ``eval.calibrate_precision`` on the run's own
queries, and every place that shows it says so."""

from __future__ import annotations

import numpy as np
import yaml

from adapt.config import to_dict
from adapt.evaluation.precision_recall import OperatingPoint
from adapt.inspect.along_route import threshold_at
from adapt.inspect.collect import Frames, Run, offset_label


def run_thresholds(run: Run, method: str | None, seq_correct) -> dict[str, tuple[str, OperatingPoint | None]]:
    """Per score plot ("single_frame", and "sequence" with ``method``): the name of its score
    and the threshold at which the run's own top-1 answers reach eval.calibrate_precision
    (None where none does)."""
    target = run.cfg.eval.calibrate_precision
    has_positive = run.rows.positive_ids.map(len).to_numpy() > 0
    plots = {"single_frame": ("cosine similarity", threshold_at(run.first("top_scores"), run.correct1, has_positive, target))}
    if method:
        plots["sequence"] = (f"{method} score", threshold_at(run.first("seq_top_scores"), seq_correct, has_positive, target))
    return plots


def threshold_legend(point: OperatingPoint | None, target: float) -> str | None:
    return None if point is None else f"threshold {point.threshold:.4g}: {target:.0%} precision on this run's own queries"


def verdict_label(query_id: int, right: bool, method: str | None, seq_right: bool | None) -> str:
    """'query f12: single-frame wrong, windowed right', the query's photo label."""
    word = {True: "right", False: "wrong"}
    text = f"query f{query_id}: single-frame {word[bool(right)]}"
    return text if method is None else f"{text}, {method} {word[bool(seq_right)]}"


def rank_label(run: Run, row, frames: Frames, r: int) -> str:
    db_id = int(row.top_ids[r])
    return f"#{r + 1} f{db_id} {row.top_scores[r]:.3f} ({offset_label(frames, row.query_id, db_id)})"


def route_layout(frames: Frames) -> tuple[np.ndarray, np.ndarray, tuple]:
    """Database and query positions to plot, and the axes' (x label, y label, y ticks):
    metric positions when both traversals have them; else frame id along a line, the database
    on one row and the queries on another a tenth of the route's length above it."""
    db, q = frames.database, frames.query
    if db.positions is not None and q.positions is not None:
        return db.positions.astype(np.float32), q.positions.astype(np.float32), ("x (m)", "y (m)", None)
    gap = 0.1 * max(float(np.ptp(np.concatenate([db.ids, q.ids]))), 1.0)
    db_xy = np.stack([db.ids, np.zeros(len(db))], 1).astype(np.float32)
    q_xy = np.stack([q.ids, np.full(len(q), gap)], 1).astype(np.float32)
    return db_xy, q_xy, ("frame index", "", {0.0: "database", gap: "queries"})


def run_markdown(run: Run, shown: int, thresholds: dict[str, tuple[str, OperatingPoint | None]] | None = None, note: str = "") -> str:
    """The run's document: what was evaluated, its metrics, its score thresholds (``run_thresholds``),
    a ``note`` on how the views are drawn, and its config."""
    m = run.metrics
    q = m["queries"][run.traversal]
    # the floats are the metrics (R@K, AUC-PR, R@100%P, ..., single-frame then seq); the rest are counts
    metrics = "\n".join(f"| {k} | {v:.3f} |" for k, v in q.items() if isinstance(v, float))
    limits = ""
    if thresholds:
        rows = "\n".join(f"| {what} | " + ("none reaches it | |" if p is None else f"{p.threshold:.4g} | {p.recall:.3f} |") for what, p in thresholds.values())
        limits = (
            f"## score thresholds\n\nWhere the run's own top-1 answers reach {run.cfg.eval.calibrate_precision:.0%} precision "
            f"(a run has no calibrated map):\n\n| score | threshold | recall there |\n|---|---|---|\n{rows}\n\n"
        )
    return (
        f"# {m.get('name', run.path.name)}\n\n`{run.traversal}` -> `{m.get('database')}` ({m.get('dataset')}, split "
        f"{m.get('split')}): {q.get('queries')} queries, {shown} shown; head `{m.get('head')}`, regime "
        f"`{m.get('regime', 'none (eval)')}`, weights `{m.get('weights')}`\n\n| metric | value |\n|---|---|\n{metrics}\n\n{limits}"
        + (f"{note}\n\n" if note else "")
        + f"## config\n\n```yaml\n{yaml.safe_dump(to_dict(run.cfg), sort_keys=False)}```\n"
    )
