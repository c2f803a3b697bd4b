"""The default layouts: one run's failures, two runs' disagreements, a localisation; and each
view of a layout alone (for one screenshot per view)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun.blueprint as rrb
from rerun.encodings import TimeRange, TimeRangeBoundary

from adapt.visualization.rerun_views.stream import entity_part
from adapt.visualization.rerun_views.style import SEQ_TABLE, TABLE


def _photo_view(origin: str, name: str, size: tuple[int, int], contents=None) -> rrb.Spatial2DView:
    # room below the photo: the border's label (rank, score, offset) is drawn under the box
    h, w = size
    bounds = rrb.VisualBounds2D(x_range=[-0.02 * w, 1.02 * w], y_range=[-0.02 * h, 1.2 * h])
    return rrb.Spatial2DView(origin=origin, contents=contents or f"{origin}/image/**", name=name, visual_bounds=bounds)


def plain_contents(origin: str) -> list[str]:
    """The photo, its crop and its label without the cluster overlay, which hides the photo
    under it."""
    return [f"+ {origin}/image/**", f"- {origin}/image/assignment/**"]


def _heat_view(origin: str, name: str, kind: str) -> rrb.Spatial2DView:
    return rrb.Spatial2DView(origin=f"{origin}/{kind}", name=name)


def _table_view(columns: tuple[str, ...]) -> rrb.DataframeView:
    # rows follow the query timeline (failures first); clicking a row moves the time cursor there
    query = rrb.archetypes.DataframeQuery(timeline="query", entity_order=[f"/table/{c}" for c in columns], auto_scroll=True)
    return rrb.DataframeView(origin="/table", name="queries (failures first)", query=query)


def _time_panel(timeline: str) -> rrb.TimePanel:
    # paused at the timeline's start: the first failure (or disagreement). A paused viewer puts a
    # timeline's cursor at the newest data it has received unless it loops (it follows the end by
    # default): looping over everything makes it open on the first query logged, where every
    # panel has data, however far the stream has loaded
    return rrb.TimePanel(state="collapsed", timeline=timeline, play_state="paused", loop_mode="all")


# the score plots' y range reaches this share of the data's span above it: the legend (score and
# threshold names) sits there, in the top-left corner, over no line
LEGEND_ROOM = 0.8


def score_range(values, threshold: float | None = None) -> tuple[float, float]:
    """A score plot's y range: every finite value and the threshold line, a margin below and
    the legend's room above. Without it the viewer fits the axis to what has loaded so far
    and keeps that fit, cutting off the lines that load later."""
    v = np.asarray(values, dtype=float).ravel()
    if threshold is not None:
        v = np.append(v, threshold)
    v = v[np.isfinite(v)]
    if not v.size:
        return 0.0, 1.0
    lo, hi = float(v.min()), float(v.max())
    # cosine scores near 1 differ in the 4th digit: a flat series still gets a visible span
    span = max(hi - lo, 1e-6 * max(1.0, abs(hi)))
    return lo - 0.08 * span, hi + LEGEND_ROOM * span


def _time_axis(timeline: str, steps: int | None) -> rrb.TimeAxis | None:
    """The whole timeline in view (``steps`` queries, or seconds on the 'time' timeline)."""
    if not steps:
        return None
    if timeline == "time":
        ends = TimeRangeBoundary.absolute(seconds=0.0), TimeRangeBoundary.absolute(seconds=float(steps))
    else:
        ends = TimeRangeBoundary.absolute(seq=0), TimeRangeBoundary.absolute(seq=int(steps) - 1)
    return rrb.TimeAxis(view_range=TimeRange(*ends))


def _score_views(sequence: str | None, ranges: dict[str, tuple[float, float]] | None, axis: rrb.TimeAxis | None) -> rrb.Vertical:
    """``ranges``: each plot's y range (``score_range``), by "single_frame" and "sequence"."""
    ranges = ranges or {}

    def plot(mode: str, name: str) -> rrb.TimeSeriesView:
        y = rrb.ScalarAxis(range=ranges[mode]) if mode in ranges else None
        return rrb.TimeSeriesView(origin=f"/scores/{mode}", name=name, axis_x=axis, axis_y=y, plot_legend=rrb.PlotLegend(rrb.components.Corner2D.LeftTop))

    views = [plot("single_frame", "single-frame top-1 score")]
    if sequence:
        views.append(plot("sequence", f"{sequence} top-1 score"))
    return rrb.Vertical(*views)


def _matching_views(sequence: str | None) -> list[rrb.View]:
    """The similarity matrix with the sequence matches' trajectory; the filter's belief beside it."""
    # short: a view's title is cut at its width. It names what the colours are (the colour bar
    # gives their range); rows are queries, columns map frames
    name = "cosine similarity" + (f", {sequence} path" if sequence else "")
    found = [rrb.Spatial2DView(origin="/similarity", name=name)]
    if sequence == "filter":
        found.append(rrb.Spatial2DView(origin="/belief", name="filter belief (log10)"))
    return found


def _verdict_view(axis: rrb.TimeAxis | None) -> rrb.TimeSeriesView:
    # the legend names the series (single-frame right, <method> right), so the title stays short
    return rrb.TimeSeriesView(
        origin="/scalars/correct",
        name="right at 1",
        axis_x=axis,
        axis_y=rrb.ScalarAxis(range=(-0.1, 1.1 + LEGEND_ROOM)),
        plot_legend=rrb.PlotLegend(rrb.components.Corner2D.LeftTop),
    )


def single_blueprint(
    top_k: int,
    map_kind: str,
    geo: bool,
    size: tuple[int, int],
    sequence: str | None = None,
    score_ranges: dict[str, tuple[float, float]] | None = None,
    shown: int | None = None,
) -> rrb.Blueprint:
    """Photos and patch maps on top, the K retrievals below, then the query table, route,
    matrix, scores and charts. ``map_kind`` is 'dustbin' (SALAD family) or 'attention';
    ``size`` is the photos' (h, w); ``sequence`` names the method the run matched along the
    route with (None: none); ``score_ranges`` the score plots' y ranges (``score_range``) and
    ``shown`` the queries on the timeline, so the plots open on all of it."""
    salad = map_kind == "dustbin"
    heat = "dustbin mass" if salad else "CLS attention"
    photos = rrb.Horizontal(
        *([_photo_view("/query", "query", size, plain_contents("/query"))] if salad else []),
        _photo_view("/query", "query + clusters" if salad else "query", size),
        _heat_view("/query", f"query {heat}", map_kind),
        _photo_view("/top1", "top-1 + clusters" if salad else "top-1", size),
        _heat_view("/top1", f"top-1 {heat}", map_kind),
        _photo_view("/truth", "nearest true match", size),
        *([rrb.Spatial2DView(origin="/legend/clusters", name="cluster ids")] if salad else []),
    )
    axis = _time_axis("query", shown)
    ranks = rrb.Horizontal(*[_photo_view(f"/retrieved/{r}", f"#{r + 1}", size) for r in range(top_k)])
    charts = rrb.Vertical(_verdict_view(axis), *[rrb.TimeSeriesView(origin=f"/scalars/{s}", name=s, axis_x=axis) for s in ("first_positive_rank", "margin")])
    info = rrb.Tabs(
        rrb.TextDocumentView(origin="/run", name="run"),
        rrb.BarChartView(origin="/recall", name="Recall@K"),
        charts,
        *([rrb.MapView(origin="/geo", name="map")] if geo else []),
    )
    columns = TABLE + (SEQ_TABLE if sequence else ())
    bottom = rrb.Horizontal(
        _table_view(columns),
        rrb.Spatial2DView(origin="/route", name="route (green: correct@1)"),
        *_matching_views(sequence),
        _score_views(sequence, score_ranges, axis),
        info,
    )
    return _blueprint(rrb.Vertical(photos, ranks, bottom, row_shares=[2.2, 1.3, 2.0]), "query")


def compare_blueprint(top_k: int, names: list[str], sizes: list[tuple[int, int]]) -> rrb.Blueprint:
    """The query and its true match, each run's ranking in a row of its own, counts and recalls
    in each run's colour, named in one legend."""
    # a bar chart's legend can only say entity paths: the runs' legend says their names instead
    recall = rrb.BarChartView(origin="/recall", name="Recall@K (colours: legend)", plot_legend=rrb.PlotLegend(visible=False))
    top = rrb.Horizontal(
        _photo_view("/query", "query", sizes[0]),
        _photo_view("/truth", "nearest true match", sizes[0]),
        rrb.TextDocumentView(origin="/compare/summary", name="disagreements"),
        rrb.TimeSeriesView(origin="/compare/only_right", name="queries only this run gets right"),
        recall,
        rrb.Spatial2DView(origin="/legend/runs", name="runs"),
        column_shares=[2, 2, 2, 2, 2, 1],
    )
    rows = [rrb.Horizontal(*[_photo_view(f"/{entity_part(n)}/retrieved/{r}", f"{n} #{r + 1}", size) for r in range(top_k)]) for n, size in zip(names, sizes)]
    return _blueprint(rrb.Vertical(top, *rows, row_shares=[1.6, 1.2, 1.2]), "query")


def localize_blueprint(
    top_k: int,
    positions: bool,
    timeline: str,
    sequence: str | None = None,
    matching: bool = False,
    score_ranges: dict[str, tuple[float, float]] | None = None,
    extent: float | None = None,
) -> rrb.Blueprint:
    """``timeline`` is 'time' when the query frames have timestamps, else 'query';
    ``matching``: the similarity matrix, scores and verdicts below the photos, ``sequence``
    the method the frames were matched along the route with, ``score_ranges`` the score
    plots' y ranges and ``extent`` the timeline's length (queries, or seconds)."""

    def photo(origin: str, name: str) -> rrb.Spatial2DView:
        return rrb.Spatial2DView(origin=origin, contents=f"{origin}/image/**", name=name)

    top = [
        photo("/query", "query"),
        *([rrb.Spatial2DView(origin="/route", name="map route (orange: top-1)")] if positions else []),
        rrb.TextDocumentView(origin="/matches", name="matches"),
    ]
    ranks = rrb.Horizontal(*[photo(f"/retrieved/{r}", f"#{r + 1}") for r in range(top_k)])
    rows = [rrb.Horizontal(*top), ranks]
    if matching:
        axis = _time_axis(timeline, extent)
        rows.append(rrb.Horizontal(*_matching_views(sequence), _score_views(sequence, score_ranges, axis), _verdict_view(axis)))
    return rrb.Blueprint(rrb.Vertical(*rows, row_shares=[2.0, 1.2, 1.6][: len(rows)]), _time_panel(timeline))


def one_view_blueprints(blueprint: rrb.Blueprint, out_dir: Path) -> dict[str, Path]:
    """Each view of ``blueprint`` alone, saved as a blueprint file (for one screenshot per
    view); keys are file-safe view names."""
    found: dict[str, Path] = {}

    def walk(node) -> None:
        if isinstance(node, rrb.View):
            key = "".join(c if c.isalnum() else "_" for c in (node.name or node.origin)).strip("_").lower()
            path = out_dir / f"{key}.rbl"
            # a fresh view of the same kind and settings: a view object belongs to one blueprint
            rrb.Blueprint(node, rrb.BlueprintPanel(state="hidden"), rrb.SelectionPanel(state="hidden"), blueprint.time_panel).save("adapt_inspect", path)
            found[key] = path
        for child in getattr(node, "contents", None) or []:
            walk(child)

    walk(blueprint.root_container)
    return found


def _blueprint(root, timeline: str) -> rrb.Blueprint:
    # side panels collapsed so the views get the room; the time panel stays to scrub queries
    return rrb.Blueprint(root, rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"), _time_panel(timeline))
