"""``adapt route localize --rerun FILE.rrd``: each query beside its top-K map frames, and where
the top-1 lies on the mapped route, drawn with ``adapt.visualization.rerun_views``.

Entity paths (timeline ``query`` = query number; ``time`` = seconds from the first query
frame's timestamp, when the queries have timestamps): ``query/image``,
``retrieved/{r}/image``, ``route/map`` and ``route/axes`` (static), ``route/top1``,
``matches`` (the query's table).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adapt.visualization import rerun_views as views
from adapt.recipes.inspect.collect import native_image


def seconds_from_start(stamps: list[float | None]) -> list[float | None]:
    """Timestamps (epoch seconds from a bag, or seconds into a video) as seconds from the first."""
    known = [t for t in stamps if t is not None]
    t0 = min(known) if known else 0.0
    return [None if t is None else t - t0 for t in stamps]


def record_localization(path: Path, result: dict, query_files: list[Path], map_frames: Path, map_xy: np.ndarray,
                        size: tuple[int, int], map_t: np.ndarray | None = None) -> Path:
    """Write the recording; ``query_files[i]`` is the image of ``result["queries"][i]``,
    ``map_frames`` the mapped traversal's frames/ folder, ``map_xy`` its (N, 2) positions
    (NaN without them), ``map_t`` its timestamps (match times are shown from their first)."""
    top_k = max(len(q["matches"]) for q in result["queries"])
    positions = bool(np.isfinite(map_xy).all())
    clock = seconds_from_start([q["t"] for q in result["queries"]])
    timed = all(t is not None for t in clock)
    finite_t = None if map_t is None else np.asarray(map_t, dtype=float)[np.isfinite(map_t)]
    map_t0 = float(finite_t.min()) if finite_t is not None and finite_t.size else 0.0
    blueprint = views.localize_blueprint(top_k, positions, "time" if timed else "query")
    rec = views.open_recording(f"localize_{result['route']}_{result['map']}", blueprint, Path(path))
    if positions:
        views.log_map_route(rec, map_xy)
        views.log_axes(rec, "route/axes", (map_xy[:, 0].min(), map_xy[:, 0].max()), (map_xy[:, 1].min(), map_xy[:, 1].max()), "x (m)", "y (m)")
    for i, (q, f) in enumerate(zip(result["queries"], query_files)):
        views.set_query(rec, i, i)
        if timed:
            views.set_clock(rec, clock[i])
        label = q["query"] if clock[i] is None else f"{q['query']} (+{clock[i]:.2f} s)"
        views.log_photo(rec, "query", native_image(f, size)[0], label=label)
        lines = ["| rank | map frame | score | t in map (s) |", "| --- | --- | --- | --- |"]
        for r, m in enumerate(q["matches"]):
            image = native_image(map_frames / m["frame"], size)[0]
            views.log_photo(rec, f"retrieved/{r}", image, label=f"#{r + 1} {m['frame']} {m['score']:.3f}")
            t = "" if m["t"] is None else f"{m['t'] - map_t0:.2f}"
            lines.append(f"| {r + 1} | {m['frame']} | {m['score']:.4f} | {t} |")
        # on the query timeline, unlike the static run documents
        views.log_markdown(rec, "matches", "\n".join(lines), static=False)
        if positions:
            top1 = q["matches"][0]
            views.log_map_top1(rec, [top1["x"], top1["y"]])
    views.close(rec)
    return Path(path)
