"""``adapt route localize --rerun FILE.rrd``: each query beside its top-K map frames, and where
the top-1 lies on the mapped route, drawn with ``adapt.visualization.rerun_views``.

Entity paths (timeline ``query`` = query number): ``query/image``, ``retrieved/{r}/image``,
``route/map`` (static), ``route/top1``, ``matches`` (the query's table).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from adapt.data.images import load_rgb
from adapt.visualization import rerun_views as views

GREY, ORANGE = (150, 150, 150), (250, 150, 30)


def blueprint(top_k: int, positions: bool) -> rrb.Blueprint:
    def photo(origin: str, name: str) -> rrb.Spatial2DView:
        return rrb.Spatial2DView(origin=origin, contents=f"{origin}/image/**", name=name)

    top = [photo("/query", "query"), *([rrb.Spatial2DView(origin="/route", name="map route (orange: top-1)")] if positions else []),
           rrb.TextDocumentView(origin="/matches", name="matches")]
    ranks = rrb.Horizontal(*[photo(f"/retrieved/{r}", f"#{r + 1}") for r in range(top_k)])
    return rrb.Blueprint(rrb.Vertical(rrb.Horizontal(*top), ranks, row_shares=[2.0, 1.2]), rrb.TimePanel(state="collapsed"))


def record_localization(path: Path, result: dict, query_files: list[Path], map_frames: Path, map_xy: np.ndarray,
                        size: tuple[int, int]) -> Path:
    """Write the recording; ``query_files[i]`` is the image of ``result["queries"][i]``,
    ``map_frames`` the mapped traversal's frames/ folder, ``map_xy`` its (N, 2) positions
    (NaN without them)."""
    top_k = max(len(q["matches"]) for q in result["queries"])
    positions = bool(np.isfinite(map_xy).all())
    rec = views.open_recording(f"localize_{result['route']}_{result['map']}", blueprint(top_k, positions), Path(path))
    if positions:
        rec.log("route/map", rr.Points2D(map_xy, colors=[GREY], radii=-2.0), static=True)
    for i, (q, f) in enumerate(zip(result["queries"], query_files)):
        views.set_query(rec, i)
        views.log_photo(rec, "query", np.asarray(load_rgb(f, size)), label=q["query"])
        lines = ["| rank | map frame | score | t (s) |", "| --- | --- | --- | --- |"]
        for r, m in enumerate(q["matches"]):
            image = np.asarray(load_rgb(map_frames / m["frame"], size))
            views.log_photo(rec, f"retrieved/{r}", image, label=f"#{r + 1} {m['frame']} {m['score']:.3f}")
            t = "" if m["t"] is None else f"{m['t']:.3f}"
            lines.append(f"| {r + 1} | {m['frame']} | {m['score']:.4f} | {t} |")
        # on the query timeline, unlike views.log_markdown's static documents
        rec.log("matches", rr.TextDocument("\n".join(lines), media_type="text/markdown"))
        if positions:
            top1 = q["matches"][0]
            rec.log("route/top1", rr.Points2D([[top1["x"], top1["y"]]], colors=[ORANGE], radii=-7.0))
    views.close(rec)
    return Path(path)
