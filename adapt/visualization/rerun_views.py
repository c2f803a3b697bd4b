"""Every rerun call of the project (``adapt inspect`` and ``adapt route localize --rerun``):
the entity layout, the logging of each view and the default blueprints. Inputs are plain
arrays and strings; ``adapt.recipes.inspect.record`` and ``adapt.routes.recording`` decide what
to show.

Timelines: ``query`` orders the shown queries failures first (0 = the first failure, where a
paused viewer opens), ``frame`` is the query frame id (route order); compare mode shows only
disagreements, on ``query`` = frame id. Localisations add ``time``, seconds from the first
query frame's timestamp.

Entity paths:

    query/image, top1/image, truth/image        photos at their own aspect ratio
    {query,top1}/image/network_input            the centre crop the network saw
    {query,top1}/image/assignment               arg-max cluster per patch (SALAD family)
    {query,top1}/dustbin | {query,top1}/attention (+ /colorbar)   heat map per patch
    retrieved/{r}/image (+ /border) | {run}/retrieved/{r}/image   top-K, green/red border, label
    table/{frame,correct_at_1,first_true_rank,top1_similarity,margin}   one row per query
    scalars/{correct_at_1,first_positive_rank,margin}, compare/only_right/{run}
    route/{database,queries,top1,axes}, geo/{database,queries}, similarity/{matrix,truth}   static
    route/current, similarity/current                                 follow the query
    legend/clusters, recall[/{run}], run, compare/summary             static
"""

from __future__ import annotations

import colorsys
import math
import os
import socket
from pathlib import Path
from urllib.parse import quote

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import rerun_cli
from matplotlib import colormaps

GREEN, RED, GREY, ORANGE = (40, 200, 80), (230, 50, 50), (150, 150, 150), (250, 150, 30)
INK = (70, 70, 70)  # axis and label colour: a label's box takes it, its text stays readable on either theme
MAX_MATRIX_SIDE = 2048  # larger similarity matrices are strided: a viewer texture stays cheap
TABLE = ("frame", "correct_at_1", "first_true_rank", "top1_similarity", "margin")
HEAT = "inferno"


def open_recording(name: str, blueprint: rrb.Blueprint, out: Path) -> rr.RecordingStream:
    rec = rr.RecordingStream("adapt_inspect", recording_id=name)
    rec.save(out, default_blueprint=blueprint)
    # rerun keeps the time cursor per thread, not per stream: a recording made earlier in this
    # process would otherwise lend its timelines (a localisation clock) to this one
    rec.reset_time()
    return rec


def close(rec: rr.RecordingStream) -> None:
    rec.flush()
    rec.disconnect()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def viewer_command(rrd: Path, web_port: int, grpc_port: int, blueprint: Path | None = None) -> tuple[list[str], str]:
    """The rerun CLI line that serves ``rrd`` (and a blueprint file to show it with) with the
    web viewer bundled in rerun-sdk, on localhost only (rr.serve_web_viewer cannot choose its
    bind address), and the page's URL."""
    # the binary itself, not the `rerun` Python wrapper, so that killing the process stops the server
    exe = Path(rerun_cli.__file__).with_name("rerun")
    cmd = [str(exe), "--serve-web", str(rrd), *([str(blueprint)] if blueprint else []), "--bind", "127.0.0.1", "--web-viewer-port", str(web_port), "--port", str(grpc_port)]
    uri = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    return cmd, f"http://127.0.0.1:{web_port}/?url={quote(uri, safe='')}"


def serve(rrd: Path, web_port: int) -> None:
    """Serve a written recording until Ctrl-C. The rerun server replaces this process, so
    every signal reaches it and no orphan server can outlive the command."""
    cmd, url = viewer_command(rrd, web_port, free_port())
    print(f"viewer at {url} (Ctrl-C stops)", flush=True)
    os.execv(cmd[0], cmd)


def entity_part(name: str) -> str:
    """A run name as one entity path part (run names may hold '-' or '.')."""
    return rr.escape_entity_path_part(name)


def set_query(rec: rr.RecordingStream, position: int, frame_id: int) -> None:
    rec.set_time("query", sequence=int(position))
    rec.set_time("frame", sequence=int(frame_id))


def set_clock(rec: rr.RecordingStream, seconds: float) -> None:
    rec.set_time("time", duration=float(seconds))


def cluster_colour(k: int) -> tuple[int, int, int]:
    # golden-ratio hue steps: neighbouring cluster ids get far-apart colours, for any m
    r, g, b = colorsys.hsv_to_rgb((k * 0.618034) % 1.0, 0.75, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)


def log_annotations(rec: rr.RecordingStream, clusters: int) -> None:
    """One class map at the root, so a cluster has the same colour and name in every image,
    and a legend: one swatch per cluster, labelled from that map."""
    rec.log("/", rr.AnnotationContext([(k, f"cluster {k}", cluster_colour(k)) for k in range(clusters)]), static=True)
    cols = min(clusters, 8)
    ids = np.arange(clusters)
    centres = np.stack([ids % cols + 0.5, ids // cols + 0.5], 1)
    rec.log("legend/clusters", rr.Boxes2D(centers=centres, sizes=np.full((clusters, 2), 0.9), class_ids=ids, show_labels=True), static=True)


def log_photo(rec, entity: str, image: np.ndarray, label: str | None = None, correct: bool | None = None,
              crop: tuple[int, int, int, int] | None = None) -> None:
    """The photo at its own aspect ratio; ``crop`` = (left, top, width, height) of the
    network's input inside it, outlined when it is not the whole photo."""
    rec.log(f"{entity}/image", rr.Image(image).compress(jpeg_quality=90))
    h, w = image.shape[:2]
    if crop is not None and tuple(crop) != (0, 0, w, h):
        left, top, cw, ch = crop
        rec.log(f"{entity}/image/network_input", rr.Boxes2D(mins=[[left, top]], sizes=[[cw, ch]], colors=[(255, 255, 255, 140)], radii=-1.0, draw_order=2.0))
    if label is not None:
        colour = GREY if correct is None else GREEN if correct else RED
        border = rr.Boxes2D(mins=[[0, 0]], sizes=[[w, h]], colors=[colour], radii=-3.0, labels=[label], show_labels=True)
        rec.log(f"{entity}/image/border", border)


def log_patch_maps(rec, entity: str, patch: int, offset: tuple[int, int], value_range: tuple[float, float], assign=None,
                   dustbin=None, attention=None, opacity: float = 0.45) -> None:
    """SALAD family: arg-max cluster over the photo (scaled from patch grid to pixels and moved
    to the network's crop), its own layer so the viewer can change its opacity, and the
    dustbin mass (0..1 of a patch); other heads: CLS attention. Heat maps keep their values
    (the viewer shows them on hover), coloured on one ``value_range`` for every query."""
    if assign is not None:
        place = rr.Transform3D(translation=[offset[0], offset[1], 0], scale=[patch, patch, 1])
        rec.log(f"{entity}/image/assignment", place, rr.SegmentationImage(assign.astype(np.uint16), opacity=opacity, draw_order=1.0))
    for kind, values in (("dustbin", dustbin), ("attention", attention)):
        if values is not None:
            rec.log(f"{entity}/{kind}", rr.DepthImage(values.astype(np.float32), meter=1.0, colormap=HEAT, depth_range=value_range,
                                                    magnification_filter="nearest"))


def log_colour_bar(rec, entity: str, lo: float, hi: float, grid: tuple[int, int], what: str) -> None:
    """A bar under a heat map that says which value each colour is."""
    h, w = grid
    steps = 64
    bar = np.linspace(lo, hi, steps, dtype=np.float32)[None, :]
    rec.log(f"{entity}/colorbar", rr.Transform3D(translation=[0, h + 0.2, 0], scale=[w / steps, 0.35, 1]),
            rr.DepthImage(bar, meter=1.0, colormap=HEAT, depth_range=[lo, hi]), static=True)
    ends = rr.Points2D([[0, h + 0.85], [w, h + 0.85]], radii=-0.1, colors=[INK],
                       labels=[f"{lo:.3g}", f"{hi:.3g} {what}"], show_labels=True)
    rec.log(f"{entity}/colorbar_labels", ends, static=True)


def log_query_row(rec, frame_id: int, correct: bool, rank: int | None, top1: float, margin: float) -> None:
    """One row of the query table (and the time series beside it) at the current query."""
    values = {"frame": frame_id, "correct_at_1": float(correct), "first_true_rank": rank, "top1_similarity": top1, "margin": margin}
    for name in TABLE:
        if values[name] is not None:
            rec.log(f"table/{name}", rr.Scalars(float(values[name])))
    rec.log("scalars/correct_at_1", rr.Scalars(float(correct)))
    if rank is not None:
        rec.log("scalars/first_positive_rank", rr.Scalars(float(rank)))
    rec.log("scalars/margin", rr.Scalars(float(margin)))


def log_series_styles(rec) -> None:
    for name, colour in (("correct_at_1", GREEN), ("first_positive_rank", RED), ("margin", (80, 140, 230))):
        rec.log(f"scalars/{name}", rr.SeriesLines(colors=[colour], names=[name]), static=True)


def ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    """Round tick values (1, 2 or 5 times a power of ten apart) within [lo, hi]."""
    span = max(hi - lo, 1e-9)
    raw = span / n
    step = min((m * 10 ** math.floor(math.log10(raw)) for m in (1, 2, 5, 10)), key=lambda s: abs(s - raw))
    return np.arange(math.ceil(lo / step) * step, hi + step * 1e-6, step)


def log_axes(rec, entity: str, x: tuple[float, float], y: tuple[float, float], x_label: str, y_label: str,
             y_ticks: dict[float, str] | None = None) -> None:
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
    labels = rr.Points2D([[v, ay + pad] for v in xt] + [[ax - pad, -v] for v in yt], radii=-0.1, colors=[INK],
                         labels=[f"{v:g}" for v in xt] + list(yt.values()), show_labels=True)
    rec.log(f"{entity}/ticks", labels, static=True)
    titles = rr.Points2D([[(x0 + x1) / 2, ay + 2.2 * pad], [ax - 2.5 * pad, -(y1 + pad)]], radii=-0.1, colors=[INK],
                         labels=[x_label, y_label], show_labels=True)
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
    rec.log("route/current", rr.Points2D(_up([q_xy]), colors=[colour], radii=-7.0, draw_order=4.0),
            rr.LineStrips2D([_up([q_xy, top1_xy])], colors=[colour], radii=-1.5, draw_order=4.0))


def log_map_route(rec, map_xy: np.ndarray) -> None:
    rec.log("route/map", rr.Points2D(_up(map_xy), colors=[GREY], radii=-2.0, draw_order=2.0), static=True)


def log_map_top1(rec, xy) -> None:
    rec.log("route/top1", rr.Points2D(_up([xy]), colors=[ORANGE], radii=-7.0, draw_order=3.0))


def matrix_step(shape) -> int:
    return max(1, math.ceil(max(shape) / MAX_MATRIX_SIDE))


def log_similarity(rec, sim: np.ndarray, truth_cells: np.ndarray) -> None:
    """Rows are queries, columns database frames; ``truth_cells`` (P, 2) = (row, col) of
    every ground-truth pair, drawn as a translucent green band over the matrix."""
    step = matrix_step(sim.shape)
    small = sim[::step, ::step]
    lo, hi = float(small.min()), float(small.max())
    rgb = colormaps[HEAT](np.clip((small - lo) / max(hi - lo, 1e-12), 0, 1))[..., :3]
    rec.log("similarity/matrix", rr.Image((rgb * 255).astype(np.uint8)), static=True)
    band = np.zeros((*small.shape, 4), dtype=np.uint8)
    if len(truth_cells):
        band[truth_cells[:, 0] // step, truth_cells[:, 1] // step] = (*GREEN, 150)
    rec.log("similarity/truth", rr.Image(band, draw_order=1.0), static=True)


def log_similarity_current(rec, row: int, top1_col: int, shape, correct: bool) -> None:
    step = matrix_step(shape)
    y, x = (row + 0.5) / step, (top1_col + 0.5) / step
    colour = GREEN if correct else RED
    width = shape[1] / step
    rec.log("similarity/current", rr.LineStrips2D([[[0, y], [width, y]]], colors=[(255, 255, 255)], radii=-0.8, draw_order=2.0),
            rr.Points2D([[x, y]], colors=[colour], radii=-5.0, draw_order=3.0))


def log_recall(rec, entity: str, recalls: dict[int, float], colour=(80, 140, 230), shift: float = 0.0, width: float = 1.0) -> None:
    """Bars at K (moved by ``shift``, so two runs' bars stand side by side in one chart)."""
    ks = sorted(recalls)
    bars = rr.BarChart(np.array([recalls[k] for k in ks], dtype=np.float64), abscissa=np.array(ks, dtype=np.float64) + shift,
                       widths=np.full(len(ks), width, dtype=np.float32), color=colour)
    rec.log(entity, bars, static=True)


def log_markdown(rec, entity: str, text: str, static: bool = True) -> None:
    rec.log(entity, rr.TextDocument(text, media_type="text/markdown"), static=static)


def log_compare_counts(rec, counts: dict[str, int]) -> None:
    """Running counts of the queries only each run gets right (the last value is the total)."""
    for name, n in counts.items():
        rec.log(f"compare/only_right/{entity_part(name)}", rr.Scalars(float(n)))


def _photo_view(origin: str, name: str, size: tuple[int, int]) -> rrb.Spatial2DView:
    # room below the photo: the border's label (rank, score, offset) is drawn under the box
    h, w = size
    bounds = rrb.VisualBounds2D(x_range=[-0.02 * w, 1.02 * w], y_range=[-0.02 * h, 1.2 * h])
    return rrb.Spatial2DView(origin=origin, contents=f"{origin}/image/**", name=name, visual_bounds=bounds)


def _heat_view(origin: str, name: str, kind: str) -> rrb.Spatial2DView:
    return rrb.Spatial2DView(origin=f"{origin}/{kind}", name=name)


def _table_view() -> rrb.DataframeView:
    # rows follow the query timeline (failures first); clicking a row moves the time cursor there
    query = rrb.archetypes.DataframeQuery(timeline="query", entity_order=[f"/table/{c}" for c in TABLE], auto_scroll=True)
    return rrb.DataframeView(origin="/table", name="queries (failures first)", query=query)


def _time_panel(timeline: str) -> rrb.TimePanel:
    # paused, so the viewer stays at the timeline's start: the first failure (or disagreement)
    return rrb.TimePanel(state="collapsed", timeline=timeline, play_state="paused")


def single_blueprint(top_k: int, map_kind: str, geo: bool, size: tuple[int, int], heat_note: str) -> rrb.Blueprint:
    """Photos and patch maps on top, the K retrievals below, then the query table, route,
    matrix and charts. ``map_kind`` is 'dustbin' (SALAD family) or 'attention'; ``size`` is the
    photos' (h, w); ``heat_note`` says how the heat maps' colour range was chosen."""
    salad = map_kind == "dustbin"
    photos = rrb.Horizontal(
        _photo_view("/query", "query (+ clusters)" if salad else "query", size),
        _heat_view("/query", f"query {map_kind} ({heat_note})", map_kind),
        _photo_view("/top1", "top-1 (+ clusters)" if salad else "top-1", size),
        _heat_view("/top1", f"top-1 {map_kind}", map_kind),
        _photo_view("/truth", "nearest true match", size),
        *([rrb.Spatial2DView(origin="/legend", name="cluster legend")] if salad else []),
    )
    ranks = rrb.Horizontal(*[_photo_view(f"/retrieved/{r}", f"#{r + 1}", size) for r in range(top_k)])
    charts = rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/scalars/{s}", name=s) for s in ("correct_at_1", "first_positive_rank", "margin")])
    info = rrb.Tabs(rrb.TextDocumentView(origin="/run", name="run"), rrb.BarChartView(origin="/recall", name="Recall@K"),
                    charts, *([rrb.MapView(origin="/geo", name="map")] if geo else []))
    bottom = rrb.Horizontal(_table_view(), rrb.Spatial2DView(origin="/route", name="route (green: correct@1)"),
                            rrb.Spatial2DView(origin="/similarity", name="similarity (rows: queries)"), info)
    return _blueprint(rrb.Vertical(photos, ranks, bottom, row_shares=[2.2, 1.3, 2.0]), "query")


def compare_blueprint(top_k: int, names: list[str], sizes: list[tuple[int, int]]) -> rrb.Blueprint:
    """The query and its true match, each run's ranking in a row of its own, counts and recalls."""
    top = rrb.Horizontal(_photo_view("/query", "query", sizes[0]), _photo_view("/truth", "nearest true match", sizes[0]),
                         rrb.TextDocumentView(origin="/compare/summary", name="disagreements"),
                         rrb.TimeSeriesView(origin="/compare/only_right", name="queries only this run gets right"),
                         rrb.BarChartView(origin="/recall", name=f"Recall@K ({' | '.join(names)})"))
    rows = [rrb.Horizontal(*[_photo_view(f"/{entity_part(n)}/retrieved/{r}", f"{n} #{r + 1}", size) for r in range(top_k)])
            for n, size in zip(names, sizes)]
    return _blueprint(rrb.Vertical(top, *rows, row_shares=[1.6, 1.2, 1.2]), "query")


def localize_blueprint(top_k: int, positions: bool, timeline: str) -> rrb.Blueprint:
    """``timeline`` is 'time' when the query frames have timestamps, else 'query'."""
    def photo(origin: str, name: str) -> rrb.Spatial2DView:
        return rrb.Spatial2DView(origin=origin, contents=f"{origin}/image/**", name=name)

    top = [photo("/query", "query"), *([rrb.Spatial2DView(origin="/route", name="map route (orange: top-1)")] if positions else []),
           rrb.TextDocumentView(origin="/matches", name="matches")]
    ranks = rrb.Horizontal(*[photo(f"/retrieved/{r}", f"#{r + 1}") for r in range(top_k)])
    return rrb.Blueprint(rrb.Vertical(rrb.Horizontal(*top), ranks, row_shares=[2.0, 1.2]), _time_panel(timeline))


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
