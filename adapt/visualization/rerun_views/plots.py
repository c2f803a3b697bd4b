"""Plots drawn in data units: the route with its axes, the similarity matrix, the query table
and its charts, recall bars and the run documents."""

from __future__ import annotations

import math

import numpy as np
import rerun as rr

from adapt.visualization.rerun_views.images import heat_rgb, log_colour_bar
from adapt.visualization.rerun_views.stream import entity_part
from adapt.visualization.rerun_views.style import BLUE, GREEN, GREY, INK, ORANGE, RED, SEQ_TABLE, TABLE

MAX_MATRIX_SIDE = 2048  # larger similarity matrices are strided: a viewer texture stays cheap


def log_query_row(
    rec, frame_id: int, correct: bool, rank: int | None, top1: float, margin: float, seq_correct: bool | None = None, seq_score: float | None = None
) -> None:
    """One row of the query table (and the time series beside it) at the current query; the
    sequence columns where the run matched along the route."""
    values = {
        "frame": frame_id,
        "correct_at_1": float(correct),
        "first_true_rank": rank,
        "top1_similarity": top1,
        "margin": margin,
        "seq_correct_at_1": None if seq_correct is None else float(seq_correct),
        "seq_top1_score": seq_score,
    }
    for name in TABLE + SEQ_TABLE:
        if values[name] is not None:
            rec.log(f"table/{name}", rr.Scalars(float(values[name])))
    log_verdicts(rec, correct, seq_correct)
    if rank is not None:
        rec.log("scalars/first_positive_rank", rr.Scalars(float(rank)))
    rec.log("scalars/margin", rr.Scalars(float(margin)))


def log_verdicts(rec, single: bool | None, sequence: bool | None) -> None:
    """Whether the single-frame match and the sequence match of the current query were right
    (None: not known, e.g. a query without a position to check against)."""
    for name, right in (("single_frame", single), ("sequence", sequence)):
        if right is not None:
            rec.log(f"scalars/correct/{name}", rr.Scalars(float(right)))


def log_verdict_styles(rec, sequence: str | None) -> None:
    """``sequence``: the method's name, whose right/wrong series is drawn beside single-frame's."""
    rec.log("scalars/correct/single_frame", rr.SeriesLines(colors=[GREEN], names=["single-frame right"]), static=True)
    if sequence:
        rec.log("scalars/correct/sequence", rr.SeriesLines(colors=[ORANGE], names=[f"{sequence} right"]), static=True)


def log_series_styles(rec, sequence: str | None = None) -> None:
    log_verdict_styles(rec, sequence)
    for name, colour in (("first_positive_rank", RED), ("margin", BLUE)):
        rec.log(f"scalars/{name}", rr.SeriesLines(colors=[colour], names=[name]), static=True)


def ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    """Round tick values (1, 2 or 5 times a power of ten apart) within [lo, hi]."""
    span = max(hi - lo, 1e-9)
    raw = span / n
    step = min((m * 10 ** math.floor(math.log10(raw)) for m in (1, 2, 5, 10)), key=lambda s: abs(s - raw))
    return np.arange(math.ceil(lo / step) * step, hi + step * 1e-6, step)


def log_axes(rec, entity: str, x: tuple[float, float], y: tuple[float, float], x_label: str, y_label: str, y_ticks: dict[float, str] | None = None) -> None:
    """Axes for a 2D plot drawn in data units with y pointing up (rerun's 2D views point y
    down: the plot is logged with y negated, and the tick labels say the true value)."""
    (x0, x1), (y0, y1) = x, y
    pad = 0.04 * max(x1 - x0, y1 - y0, 1e-9)
    xt = ticks(x0, x1)
    yt = y_ticks or {float(v): f"{v:g}" for v in ticks(y0, y1)}
    ax, ay = x0 - pad, -(y0 - pad)
    lines = [[[ax, ay], [x1 + pad, ay]], [[ax, ay], [ax, -(y1 + pad)]]]
    lines += [[[v, ay], [v, ay + pad / 3]] for v in xt] + [[[ax, -v], [ax - pad / 3, -v]] for v in yt]
    rec.log(f"{entity}/lines", rr.LineStrips2D(lines, colors=[GREY], radii=-0.7, draw_order=0.5), static=True)
    labels = rr.Points2D(
        [[v, ay + pad] for v in xt] + [[ax - pad, -v] for v in yt],
        radii=-0.1,
        colors=[INK],
        labels=[f"{v:g}" for v in xt] + list(yt.values()),
        show_labels=True,
    )
    rec.log(f"{entity}/ticks", labels, static=True)
    titles = rr.Points2D(
        [[(x0 + x1) / 2, ay + 2.2 * pad], [ax - 2.5 * pad, -(y1 + pad)]], radii=-0.1, colors=[INK], labels=[x_label, y_label], show_labels=True
    )
    rec.log(f"{entity}/titles", titles, static=True)


def _up(xy: np.ndarray) -> np.ndarray:
    return np.asarray(xy, dtype=np.float32) * np.array([1, -1], dtype=np.float32)


def log_route(rec, db_xy: np.ndarray, q_xy: np.ndarray, correct: np.ndarray, top1_xy: np.ndarray, db_latlon=None, q_latlon=None) -> None:
    """Database and queries (one point each, green/red by R@1) over faint, thin lines from
    each query to its top-1 drawn beneath them; radii < 0 are screen points."""
    colours = np.where(correct[:, None], GREEN, RED)
    faint = np.concatenate([colours, np.full((len(colours), 1), 70)], 1)
    rec.log("route/database", rr.Points2D(_up(db_xy), colors=[GREY], radii=-2.0, draw_order=2.0), static=True)
    rec.log("route/queries", rr.Points2D(_up(q_xy), colors=colours, radii=-3.0, draw_order=3.0), static=True)
    rec.log("route/top1", rr.LineStrips2D(np.stack([_up(q_xy), _up(top1_xy)], axis=1), colors=faint, radii=-0.4, draw_order=1.0), static=True)
    if db_latlon is not None and q_latlon is not None:
        rec.log("geo/database", rr.GeoPoints(lat_lon=db_latlon, colors=[GREY], radii=-2.0), static=True)
        rec.log("geo/queries", rr.GeoPoints(lat_lon=q_latlon, colors=colours, radii=-3.0), static=True)


def log_route_current(rec, q_xy: np.ndarray, top1_xy: np.ndarray, correct: bool) -> None:
    colour = GREEN if correct else RED
    rec.log(
        "route/current",
        rr.Points2D(_up([q_xy]), colors=[colour], radii=-7.0, draw_order=4.0),
        rr.LineStrips2D([_up([q_xy, top1_xy])], colors=[colour], radii=-1.5, draw_order=4.0),
    )


def log_map_route(rec, map_xy: np.ndarray) -> None:
    rec.log("route/map", rr.Points2D(_up(map_xy), colors=[GREY], radii=-2.0, draw_order=2.0), static=True)


def log_map_top1(rec, xy) -> None:
    rec.log("route/top1", rr.Points2D(_up([xy]), colors=[ORANGE], radii=-7.0, draw_order=3.0))


def matrix_step(shape) -> int:
    return max(1, math.ceil(max(shape) / MAX_MATRIX_SIDE))


def log_matrix(rec, entity: str, values: np.ndarray) -> None:
    """A (queries, map frames) matrix as a heat image, strided to at most MAX_MATRIX_SIDE a
    side, with a colour bar under it saying ``what`` its values are."""
    step = matrix_step(values.shape)
    rgb, lo, hi = heat_rgb(values[::step, ::step])
    rec.log(f"{entity}/matrix", rr.Image(rgb), static=True)
    # a patch map's bar is a third of a cell high: under a matrix of hundreds of rows, a few rows
    log_colour_bar(rec, entity, lo, hi, rgb.shape[:2], unit=max(rgb.shape[:2]) / 20)


def log_similarity(rec, sim: np.ndarray, truth_cells: np.ndarray) -> None:
    """Rows are queries, columns database frames; ``truth_cells`` (P, 2) = (row, col) of
    every ground-truth pair, drawn as a translucent green band over the matrix."""
    log_matrix(rec, "similarity", sim)
    step = matrix_step(sim.shape)
    band = np.zeros((*sim[::step, ::step].shape, 4), dtype=np.uint8)
    if len(truth_cells):
        band[truth_cells[:, 0] // step, truth_cells[:, 1] // step] = (*GREEN, 150)
    rec.log("similarity/truth", rr.Image(band, draw_order=1.0), static=True)


def log_similarity_current(rec, row: int, top1_col: int, shape, correct: bool | None, entity: str = "similarity") -> None:
    """The current query's row and its top-1 (green right, red wrong, grey not known)."""
    step = matrix_step(shape)
    y, x = (row + 0.5) / step, (top1_col + 0.5) / step
    colour = GREY if correct is None else GREEN if correct else RED
    width = shape[1] / step
    rec.log(
        f"{entity}/current",
        rr.LineStrips2D([[[0, y], [width, y]]], colors=[(255, 255, 255)], radii=-0.8, draw_order=2.0),
        rr.Points2D([[x, y]], colors=[colour], radii=-5.0, draw_order=3.0),
    )


def log_recall(rec, entity: str, recalls: dict[int, float], colour=BLUE, shift: float = 0.0, width: float = 1.0) -> None:
    """Bars at K (moved by ``shift``, so two runs' bars stand side by side in one chart)."""
    ks = sorted(recalls)
    bars = rr.BarChart(
        np.array([recalls[k] for k in ks], dtype=np.float64),
        abscissa=np.array(ks, dtype=np.float64) + shift,
        widths=np.full(len(ks), width, dtype=np.float32),
        color=colour,
    )
    rec.log(entity, bars, static=True)


def log_markdown(rec, entity: str, text: str, static: bool = True) -> None:
    rec.log(entity, rr.TextDocument(text, media_type="text/markdown"), static=static)


def log_compare_styles(rec, names: list[str], colours) -> None:
    """Each run's line named by the run and coloured as its bars and its legend swatch."""
    for name, colour in zip(names, colours):
        rec.log(f"compare/only_right/{entity_part(name)}", rr.SeriesLines(colors=[colour], names=[name]), static=True)


def log_compare_counts(rec, counts: dict[str, int]) -> None:
    """Running counts of the queries only each run gets right."""
    for name, n in counts.items():
        rec.log(f"compare/only_right/{entity_part(name)}", rr.Scalars(float(n)))
