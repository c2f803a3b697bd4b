"""``adapt route localize --rerun FILE.rrd``: each query beside its top-K map frames, and where
the top-1 lies on the mapped route, drawn with ``adapt.visualization.rerun_views``.

Entity paths (timeline ``query`` = query number; ``time`` = seconds from the first query
frame's timestamp, when the queries have timestamps): ``query/image``,
``retrieved/{r}/image``, ``route/map`` and ``route/axes`` (static), ``route/top1``,
``matches`` (the query's table); with the localizer, ``similarity/*``, ``belief/*``,
``scores/*`` and ``scalars/correct/*`` as ``adapt inspect`` draws them
(``adapt.visualization.rerun_views``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adapt.inspect.collect import native_image
from adapt.routes.replay import Replay, replay
from adapt.utils.io import atomic_path
from adapt.visualization import rerun_views as views


def seconds_from_start(stamps: list[float | None]) -> list[float | None]:
    """Timestamps (epoch seconds from a bag, or seconds into a video) as seconds from the first."""
    known = [t for t in stamps if t is not None]
    t0 = min(known) if known else 0.0
    return [None if t is None else t - t0 for t in stamps]


def record_localization(
    path: Path,
    result: dict,
    query_files: list[Path],
    map_frames: Path,
    map_xy: np.ndarray,
    size: tuple[int, int],
    map_t: np.ndarray | None = None,
    localizer=None,
    streams: list[int | None] | None = None,
) -> Path:
    """Write the recording; ``query_files[i]`` is the image of ``result["queries"][i]`` (named by
    its source, each match by its map frame and its source name),
    ``map_frames`` the mapped traversal's frames/ folder, ``map_xy`` its (N, 2) positions
    (NaN without them), ``map_t`` its timestamps (match times are shown from their first).
    With the ``localizer`` that matched them (and ``streams[i]``, the recording query i is a
    frame of; None: an image matched alone), also the similarity matrix with the trajectory
    matched along the route (or the filter's belief), the scores against the map's calibrated
    thresholds, and whether each match was right (``adapt.routes.replay``)."""
    top_k = max(len(q["matches"]) for q in result["queries"])
    positions = bool(np.isfinite(map_xy).all())
    clock = seconds_from_start([q["t"] for q in result["queries"]])
    timed = all(t is not None for t in clock)
    finite_t = None if map_t is None else np.asarray(map_t, dtype=float)[np.isfinite(map_t)]
    map_t0 = float(finite_t.min()) if finite_t is not None and finite_t.size else 0.0
    # a map without a clock holds each frame's number in its recording where a time would be
    numbered = result.get("map_clock") == "frame index"
    t_header = "frame no. in recording" if numbered else "t in map (s)"
    rp = None if localizer is None else replay(localizer, result, query_files, streams or [None] * len(query_files), map_xy)
    method = None if rp is None or rp.along is None else rp.along.method
    extent = max(clock) if timed else len(result["queries"])
    blueprint = views.localize_blueprint(top_k, positions, "time" if timed else "query", method, rp is not None, score_ranges(rp), extent)
    # renamed into place when complete: a viewer never opens half a recording
    with atomic_path(path) as tmp:
        rec = views.open_recording(f"localize_{result['route']}_{result['map']}", blueprint, tmp)
        if rp is not None:
            log_matching(rec, rp)
        if positions:
            views.log_map_route(rec, map_xy)
            views.log_axes(rec, "route/axes", (map_xy[:, 0].min(), map_xy[:, 0].max()), (map_xy[:, 1].min(), map_xy[:, 1].max()), "x (m)", "y (m)")
        for i, (q, f) in enumerate(zip(result["queries"], query_files)):
            views.set_query(rec, i, i)
            if timed:
                views.set_clock(rec, clock[i])
            label = q["query"] if clock[i] is None else f"{q['query']} (+{clock[i]:.2f} s)"
            views.log_photo(rec, "query", native_image(f, size)[0], label=label)
            lines = [f"| rank | map frame | source | score | {t_header} |", "| --- | --- | --- | --- | --- |"]
            for r, m in enumerate(q["matches"]):
                image = native_image(map_frames / m["frame"], size)[0]
                source = m.get("source") or ""
                views.log_photo(rec, f"retrieved/{r}", image, label=f"#{r + 1} {m['frame']}{f' ({source})' if source else ''} {m['score']:.3f}")
                t = "" if m["t"] is None else f"{m['t']:.0f}" if numbered else f"{m['t'] - map_t0:.2f}"
                lines.append(f"| {r + 1} | {m['frame']} | {source} | {m['score']:.4f} | {t} |")
            for r in range(len(q["matches"]), top_k):
                views.log_missing_photo(rec, f"retrieved/{r}", size, f"#{r + 1}: the search returned fewer")
            if rp is not None:
                lines += log_matching_at(rec, rp, i, q)
            # on the query timeline, unlike the static run documents
            views.log_markdown(rec, "matches", "\n".join(lines), static=False)
            if positions:
                top1 = q["matches"][0]
                views.log_map_top1(rec, [top1["x"], top1["y"]])
        views.close(rec)
    return Path(path)


def score_ranges(rp: Replay | None) -> dict[str, tuple[float, float]] | None:
    """The y range of each score plot: the top-1 scores it draws and the map's threshold."""
    if rp is None:
        return None
    threshold = {mode: None if t is None else t["threshold"] for mode, t in rp.thresholds.items()}
    ranges = {"single_frame": views.score_range(rp.similarity.max(1), threshold["single_frame"])}
    if rp.along is not None:
        ranges["sequence"] = views.score_range(rp.along.scores[rp.streamed].max(1), threshold["sequence"])
    return ranges


def log_matching(rec, rp: Replay) -> None:
    """The similarity matrix with each query's true map frames (within the radius of its
    position) and the trajectory matched along the route, the filter's belief, and the styles
    of the score and verdict plots."""
    cells = np.array([(i, j) for i, near in enumerate(rp.positives) if near is not None for j in near], dtype=np.int64).reshape(-1, 2)
    views.log_similarity(rec, rp.similarity, cells)
    method = None if rp.along is None else rp.along.method
    if any(r is not None for r in rp.right["single_frame"]):
        views.log_verdict_styles(rec, method)
    views.log_score_styles(rec, "single_frame", "cosine similarity", threshold_legend(rp.thresholds["single_frame"]))
    if rp.along is not None:
        views.log_trajectory(rec, "similarity", rp.along.top1, rp.along.starts, rp.similarity.shape)
        views.log_score_styles(rec, "sequence", f"{method} score", threshold_legend(rp.thresholds["sequence"]))
        if method == "filter":
            views.log_belief(rec, rp.along.scores, rp.along.top1, rp.along.starts)


def threshold_legend(point: dict | None) -> str | None:
    if point is None:
        return None
    return f"threshold {point['threshold']:.4g}: calibrated with the map ({point['precision']:.0%} precision, recall {point['recall']:.2f})"


def log_matching_at(rec, rp: Replay, i: int, q: dict) -> list[str]:
    """Query i's row of the matrix, its drive or belief, its scores and verdicts; returns the
    lines the matches table gets: each matching's top-1, whether it was right and confident."""
    single, seq = rp.right["single_frame"][i], rp.right["sequence"][i]
    views.log_similarity_current(rec, i, int(rp.single_top1[i]), rp.similarity.shape, single)
    views.log_verdicts(rec, single, seq)
    t = rp.thresholds["single_frame"]
    views.log_score(rec, "single_frame", rp.similarity[i].max(), None if t is None else t["threshold"])
    word = {True: "right", False: "wrong", None: "not known (no position)"}
    j = int(rp.single_top1[i])
    lines = ["", f"- single-frame top-1: {rp.frames[j]} ({rp.similarity[i, j]:.3f}), {word[single]}"]
    if rp.along is not None and rp.streamed[i]:
        t = rp.thresholds["sequence"]
        views.log_score(rec, "sequence", rp.along.scores[i].max(), None if t is None else t["threshold"])
        if rp.along.drives:
            views.log_drive(rec, i, rp.along.drives[i], rp.similarity.shape, seq)
        if rp.along.method == "filter":
            views.log_belief_current(rec, i, int(rp.along.top1[i]), rp.similarity.shape, seq)
        j = int(rp.along.top1[i])
        lines.append(f"- {rp.along.method} top-1: {rp.frames[j]} ({rp.along.scores[i, j]:.3f}), {word[seq]}")
    confident = q["matches"][0].get("confident")
    mode = rp.along.method if rp.along is not None and rp.streamed[i] else "single-frame"
    lines.append(f"- no calibrated {mode} threshold: confidence not judged" if confident is None else f"- top-1 confident: {'yes' if confident else 'no'}")
    return lines
