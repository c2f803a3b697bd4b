"""Every rerun call of ``adapt inspect``: the entity layout, the logging of each view and the
default blueprint. Inputs are plain arrays and strings; ``adapt.visualization.record`` decides
what to show.

Entity paths (timeline ``query`` = query frame id):

    query/image, top1/image, truth/image        photos at network input size
    {query,top1}/image/assignment               arg-max cluster per patch (SALAD family)
    {query,top1}/dustbin | {query,top1}/attention   heat map per patch
    retrieved/{r}/image (+ /border) | {a,b}/retrieved/{r}/image   top-K, green/red border, label
    scalars/{correct_at_1,first_positive_rank,margin}, compare/{a_right_b_wrong,a_wrong_b_right}
    route/{database,queries,top1}, geo/{database,queries}, similarity/{matrix,truth}   static
    route/current, similarity/current                                 follow the query
    recall[/a|/b], run, compare/summary                               static charts and text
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

GREEN, RED, GREY = (40, 200, 80), (230, 50, 50), (150, 150, 150)
MAX_MATRIX_SIDE = 2048  # larger similarity matrices are strided: a viewer texture stays cheap


def open_recording(name: str, blueprint: rrb.Blueprint, out: Path) -> rr.RecordingStream:
    rec = rr.RecordingStream("adapt_inspect", recording_id=name)
    rec.save(out, default_blueprint=blueprint)
    return rec


def close(rec: rr.RecordingStream) -> None:
    rec.flush()
    rec.disconnect()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def viewer_command(rrd: Path, web_port: int, grpc_port: int) -> tuple[list[str], str]:
    """The rerun CLI line that serves ``rrd`` with the web viewer bundled in rerun-sdk, on
    localhost only (rr.serve_web_viewer cannot choose its bind address), and the page's URL."""
    # the binary itself, not the `rerun` Python wrapper, so that killing the process stops the server
    exe = Path(rerun_cli.__file__).with_name("rerun")
    cmd = [str(exe), "--serve-web", str(rrd), "--bind", "127.0.0.1", "--web-viewer-port", str(web_port), "--port", str(grpc_port)]
    uri = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    return cmd, f"http://127.0.0.1:{web_port}/?url={quote(uri, safe='')}"


def serve(rrd: Path, web_port: int) -> None:
    """Serve a written recording until Ctrl-C. The rerun server replaces this process, so
    every signal reaches it and no orphan server can outlive the command."""
    cmd, url = viewer_command(rrd, web_port, free_port())
    print(f"viewer at {url} (Ctrl-C stops)", flush=True)
    os.execv(cmd[0], cmd)


def set_query(rec: rr.RecordingStream, query_id: int) -> None:
    rec.set_time("query", sequence=int(query_id))


def cluster_colour(k: int) -> tuple[int, int, int]:
    # golden-ratio hue steps: neighbouring cluster ids get far-apart colours, for any m
    r, g, b = colorsys.hsv_to_rgb((k * 0.618034) % 1.0, 0.75, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)


def log_annotations(rec: rr.RecordingStream, clusters: int) -> None:
    """One class map at the root, so a cluster has the same colour in every image and query."""
    rec.log("/", rr.AnnotationContext([(k, f"cluster {k}", cluster_colour(k)) for k in range(clusters)]), static=True)


def heat(values: np.ndarray, vmax: float) -> np.ndarray:
    """(h, w) -> (h, w, 3) uint8 through 'inferno' on [0, vmax]."""
    rgb = colormaps["inferno"](np.clip(values / max(vmax, 1e-12), 0, 1))[..., :3]
    return (rgb * 255).astype(np.uint8)


def log_photo(rec, entity: str, image: np.ndarray, label: str | None = None, correct: bool | None = None) -> None:
    rec.log(f"{entity}/image", rr.Image(image).compress(jpeg_quality=90))
    if label is not None:
        h, w = image.shape[:2]
        colour = GREY if correct is None else GREEN if correct else RED
        border = rr.Boxes2D(mins=[[0, 0]], sizes=[[w, h]], colors=[colour], radii=-3.0, labels=[label], show_labels=True)
        rec.log(f"{entity}/image/border", border)


def log_patch_maps(rec, entity: str, patch: int, assign=None, dustbin=None, attention=None) -> None:
    """SALAD family: arg-max cluster over the photo (scaled from patch grid to pixels) and the
    dustbin mass (0..1 of a patch); other heads: CLS attention scaled to its own maximum."""
    if assign is not None:
        rec.log(f"{entity}/image/assignment", rr.Transform3D(scale=[patch, patch, 1]), rr.SegmentationImage(assign.astype(np.uint16), opacity=0.45, draw_order=1.0))
        rec.log(f"{entity}/dustbin", rr.Image(heat(dustbin, 1.0)))
    if attention is not None:
        rec.log(f"{entity}/attention", rr.Image(heat(attention, float(attention.max()))))


def log_query_scalars(rec, correct: bool, rank: int | None, margin: float) -> None:
    rec.log("scalars/correct_at_1", rr.Scalars(float(correct)))
    if rank is not None:
        rec.log("scalars/first_positive_rank", rr.Scalars(float(rank)))
    rec.log("scalars/margin", rr.Scalars(float(margin)))


def log_series_styles(rec) -> None:
    for name, colour in (("correct_at_1", GREEN), ("first_positive_rank", RED), ("margin", (80, 140, 230))):
        rec.log(f"scalars/{name}", rr.SeriesLines(colors=[colour], names=[name]), static=True)


def log_route(rec, db_xy: np.ndarray, q_xy: np.ndarray, correct: np.ndarray, top1_xy: np.ndarray, db_latlon=None, q_latlon=None) -> None:
    """Database and queries (one point each, green/red by R@1), a line from each query to its
    top-1; radii < 0 are screen points, so metres and frame-index layouts look alike."""
    colours = np.where(correct[:, None], GREEN, RED)
    rec.log("route/database", rr.Points2D(db_xy, colors=[GREY], radii=-2.0), static=True)
    rec.log("route/queries", rr.Points2D(q_xy, colors=colours, radii=-3.0), static=True)
    rec.log("route/top1", rr.LineStrips2D(np.stack([q_xy, top1_xy], axis=1), colors=colours, radii=-0.6), static=True)
    if db_latlon is not None and q_latlon is not None:
        rec.log("geo/database", rr.GeoPoints(lat_lon=db_latlon, colors=[GREY], radii=-2.0), static=True)
        rec.log("geo/queries", rr.GeoPoints(lat_lon=q_latlon, colors=colours, radii=-3.0), static=True)


def log_route_current(rec, q_xy: np.ndarray, top1_xy: np.ndarray, correct: bool) -> None:
    colour = GREEN if correct else RED
    rec.log("route/current", rr.Points2D([q_xy], colors=[colour], radii=-7.0), rr.LineStrips2D([[q_xy, top1_xy]], colors=[colour], radii=-2.0))


def matrix_step(shape) -> int:
    return max(1, math.ceil(max(shape) / MAX_MATRIX_SIDE))


def log_similarity(rec, sim: np.ndarray, truth_cells: np.ndarray) -> None:
    """Rows are queries, columns database frames; ``truth_cells`` (P, 2) = (row, col) of
    every ground-truth pair, drawn as a translucent green band over the matrix."""
    step = matrix_step(sim.shape)
    small = sim[::step, ::step]
    lo, hi = float(small.min()), float(small.max())
    rec.log("similarity/matrix", rr.Image(heat(small - lo, hi - lo)), static=True)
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


def log_markdown(rec, entity: str, text: str) -> None:
    rec.log(entity, rr.TextDocument(text, media_type="text/markdown"), static=True)


def log_compare_counts(rec, a_right_b_wrong: int, a_wrong_b_right: int) -> None:
    """Running counts of each disagreement kind along the queries (the last value is the total)."""
    rec.log("compare/a_right_b_wrong", rr.Scalars(float(a_right_b_wrong)))
    rec.log("compare/a_wrong_b_right", rr.Scalars(float(a_wrong_b_right)))


def _photo_view(origin: str, name: str, size: tuple[int, int]) -> rrb.Spatial2DView:
    # room below the photo: the border's label (rank, score, offset) is drawn under the box
    h, w = size
    bounds = rrb.VisualBounds2D(x_range=[-0.02 * w, 1.02 * w], y_range=[-0.02 * h, 1.2 * h])
    return rrb.Spatial2DView(origin=origin, contents=f"{origin}/image/**", name=name, visual_bounds=bounds)


def _heat_view(origin: str, name: str, kind: str) -> rrb.Spatial2DView:
    return rrb.Spatial2DView(origin=f"{origin}/{kind}", name=name)


def single_blueprint(top_k: int, map_kind: str, geo: bool, size: tuple[int, int]) -> rrb.Blueprint:
    """Photos and patch maps on top, the K retrievals below, then route, matrix and charts.
    ``map_kind`` is 'dustbin' (SALAD family) or 'attention'; ``size`` is the photos' (h, w)."""
    photos = rrb.Horizontal(
        _photo_view("/query", "query (+ clusters)" if map_kind == "dustbin" else "query", size),
        _heat_view("/query", f"query {map_kind}", map_kind),
        _photo_view("/top1", "top-1 (+ clusters)" if map_kind == "dustbin" else "top-1", size),
        _heat_view("/top1", f"top-1 {map_kind}", map_kind),
        _photo_view("/truth", "nearest true match", size),
    )
    ranks = rrb.Horizontal(*[_photo_view(f"/retrieved/{r}", f"#{r + 1}", size) for r in range(top_k)])
    charts = rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/scalars/{s}", name=s) for s in ("correct_at_1", "first_positive_rank", "margin")])
    info = rrb.Tabs(rrb.TextDocumentView(origin="/run", name="run"), rrb.BarChartView(origin="/recall", name="Recall@K"),
                    *([rrb.MapView(origin="/geo", name="map")] if geo else []))
    bottom = rrb.Horizontal(rrb.Spatial2DView(origin="/route", name="route (green: correct@1)"),
                            rrb.Spatial2DView(origin="/similarity", name="similarity (rows: queries)"), charts, info)
    return _blueprint(rrb.Vertical(photos, ranks, bottom, row_shares=[2.2, 1.3, 2.0]))


def compare_blueprint(top_k: int, names: list[str], sizes: list[tuple[int, int]]) -> rrb.Blueprint:
    """The query and its true match, run A's ranking above run B's, counts and recalls."""
    name_a, name_b = names
    top = rrb.Horizontal(_photo_view("/query", "query", sizes[0]), _photo_view("/truth", "nearest true match", sizes[0]),
                         rrb.TextDocumentView(origin="/compare/summary", name="disagreements"),
                         rrb.TimeSeriesView(origin="/compare", name="disagreement counts"),
                         rrb.BarChartView(origin="/recall", name=f"Recall@K ({name_a} | {name_b})"))
    rows = [rrb.Horizontal(*[_photo_view(f"/{s}/retrieved/{r}", f"{n} #{r + 1}", size) for r in range(top_k)])
            for s, n, size in zip("ab", names, sizes)]
    return _blueprint(rrb.Vertical(top, *rows, row_shares=[1.6, 1.2, 1.2]))


def _blueprint(root) -> rrb.Blueprint:
    # side panels collapsed so the views get the room; the time panel stays to scrub queries
    return rrb.Blueprint(root, rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"), rrb.TimePanel(state="collapsed"))
