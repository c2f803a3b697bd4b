"""``adapt inspect``: turn one run (failure inspection) or two (where they disagree) into a
rerun recording. This module decides what each view shows; ``rerun_views`` draws it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adapt.commands.build import eval_precision
from adapt.errors import DataError
from adapt.inspect.along_route import along_route, stream_starts
from adapt.inspect.collect import (
    Frames,
    Run,
    disagreements,
    display_image,
    load_model,
    load_run,
    native_image,
    nearest_positive,
    offset_label,
    patch_maps,
    rebuild_frames,
    select,
    similarity,
)
from adapt.inspect.describe import rank_label, route_layout, run_markdown, run_thresholds, threshold_legend, verdict_label
from adapt.utils.console import progress_bar
from adapt.utils.io import atomic_path, require_writable_file
from adapt.visualization import rerun_views as views

HEAT_PERCENTILES = (2, 98)


def inspect(
    run_dirs: list[str],
    queries: str | None = None,
    failures_only: bool = False,
    top_k: int = 5,
    out: str | None = None,
    web_port: int | None = None,
    traversal: str | None = None,
    opacity: float = 0.45,
    views_dir: Path | None = None,
) -> Path:
    """Record the views into an .rrd (and with ``web_port`` serve it); returns its path.
    ``opacity`` is the cluster overlay's starting opacity (the viewer can change it); with
    ``views_dir``, each view of the layout is also saved there alone as a blueprint file
    (benchmarks/inspect_screenshot.py shoots them one by one)."""
    if len(run_dirs) not in (1, 2):
        raise DataError(f"adapt inspect takes one run directory, or two to compare; got {len(run_dirs)}")
    if not 0 <= opacity <= 1:
        raise DataError(f"--opacity: must lie in 0..1, got {opacity}")
    path = Path(out) if out else Path(run_dirs[0]) / ("compare.rrd" if len(run_dirs) == 2 else "inspect.rrd")
    # before the model is rebuilt and every view computed: a read-only run dir is common (a
    # colleague's runs), and the recording is written last
    require_writable_file(path, "--out" if out else f"--out (default RUN_DIR/{path.name})")
    runs = [load_run(d, traversal) for d in run_dirs]
    saved_k = min(len(r.rows.top_ids.iloc[0]) for r in runs)
    if not 1 <= top_k <= saved_k:
        raise DataError(f"--top-k: must lie in 1..{saved_k} (retrievals saved per query, eval.save_top_k)")
    rows = select(runs[0], queries, failures_only)
    if rows.empty:
        raise DataError("no query to show: --failures-only found no failure among the chosen queries")
    frames = rebuild_frames(runs[0])
    first = frames.query_file(rows.query_id.iloc[0])
    sizes = [native_image(first, r.cfg.data.image_size, r.cfg.data.crop_ratio)[0].shape[:2] for r in runs]
    if len(runs) == 1:
        model = load_model(runs[0])
        geo = frames.database.latlon is not None and frames.query.latlon is not None
        map_kind = "dustbin" if model.head.assigns_patches else "attention"
        method = (runs[0].sequence or {}).get("method")
        # the thresholds once: the blueprint's score axes must hold them, and the views draw them
        points = run_thresholds(runs[0], method, runs[0].first("seq_top_correct").astype(bool) if method else None)
        blueprint = views.single_blueprint(top_k, map_kind, geo, sizes[0], method, score_ranges(rows, points), len(rows))
    else:
        names = run_names(runs)
        blueprint = views.compare_blueprint(top_k, names, sizes)
    if views_dir is not None:
        views.one_view_blueprints(blueprint, Path(views_dir))
    # renamed into place when complete: a viewer never opens half a recording
    with atomic_path(path) as tmp:
        if len(runs) == 1:
            rec = views.open_recording(runs[0].path.name, blueprint, tmp)
            record_single(rec, runs[0], rows, frames, model, top_k, points, opacity)
        else:
            rec = views.open_recording(f"{names[0]}_vs_{names[1]}", blueprint, tmp)
            record_compare(rec, runs, names, rows.query_id, frames, top_k)
        views.close(rec)
    print(f"recording in {path}", flush=True)
    if web_port is not None:
        views.serve(path, web_port)
    return path


def run_names(runs: list[Run]) -> list[str]:
    """The run directories' names; two runs of one name (in different folders) get A and B."""
    names = [r.path.name for r in runs]
    return names if len(set(names)) == len(names) else [f"{n}_{s}" for n, s in zip(names, "AB")]


def failures_first(correct: np.ndarray, query_ids: np.ndarray) -> np.ndarray:
    """Row order of the query timeline: wrong top-1s first, each group in frame order."""
    return np.lexsort((np.asarray(query_ids), np.asarray(correct, dtype=bool)))


def heat_range(*maps: np.ndarray | None) -> tuple[float, float]:
    """The colour range of a kind of heat map: the percentiles of every value shown, so one
    outlier patch cannot wash the others out to one colour."""
    values = np.concatenate([m.ravel() for m in maps if m is not None])
    lo, hi = (float(v) for v in np.percentile(values, HEAT_PERCENTILES))
    return (lo, hi) if hi > lo else (lo, lo + 1e-6)


def score_ranges(rows, points: dict) -> dict[str, tuple[float, float]]:
    """The y range of each score plot: the shown queries' top-1 scores and the threshold
    (``points``: ``run_thresholds``)."""
    columns = {"single_frame": "top_scores", "sequence": "seq_top_scores"}
    return {
        mode: views.score_range(rows[columns[mode]].map(lambda s: s[0]).to_numpy(float), None if point is None else point.threshold)
        for mode, (_, point) in points.items()
    }


def record_single(rec, run: Run, rows, frames: Frames, model, top_k: int, points: dict, opacity: float = 0.45) -> None:
    """``points``: the score thresholds (``run_thresholds``)."""
    sim = similarity(run, model, frames)
    db_pos = frames.db_pos
    positives = [db_pos(p) for p in run.rows.positive_ids]
    cells = np.array([(r, c) for r, p in enumerate(positives) for c in p], dtype=np.int64).reshape(-1, 2)
    correct = run.correct1
    top1 = db_pos([ids[0] for ids in run.rows.top_ids])
    method = (run.sequence or {}).get("method")
    seq_correct = run.first("seq_top_correct").astype(bool) if method else None

    views.log_series_styles(rec, method)
    views.log_similarity(rec, sim, cells)
    along = None
    if method:
        settings = {k: v for k, v in run.sequence.items() if k != "method"}
        along = along_route(sim, stream_starts(run.rows.query_id), method, settings, db_pos(run.first("seq_top_ids")))
        views.log_trajectory(rec, "similarity", along.top1, along.starts, sim.shape)
        if method == "filter":
            views.log_belief(rec, along.scores, along.top1, along.starts)
    thresholds = {}
    for mode, (what, point) in points.items():
        views.log_score_styles(rec, mode, what, threshold_legend(point, run.cfg.eval.calibrate_precision))
        thresholds[mode] = None if point is None else point.threshold
    heat = f"Patch maps: their colours span p{HEAT_PERCENTILES[0]}-p{HEAT_PERCENTILES[1]} of every shown map's values."
    views.log_markdown(rec, "run", run_markdown(run, len(rows), points, heat))
    views.log_recall(rec, "recall", run.recalls)
    db_xy, q_xy, axes = route_layout(frames)
    q_xy = q_xy[frames.q_pos(run.rows.query_id)]
    q_ll = None if frames.query.latlon is None else frames.query.latlon[frames.q_pos(run.rows.query_id)]
    views.log_route(rec, db_xy, q_xy, correct, db_xy[top1], frames.database.latlon, q_ll)
    both = np.concatenate([db_xy, q_xy])
    views.log_axes(rec, "route/axes", (both[:, 0].min(), both[:, 0].max()), (both[:, 1].min(), both[:, 1].max()), *axes)

    # the maps of every shown query and its top-1 in batches, before logging query by query
    row_of = {int(q): i for i, q in enumerate(run.rows.query_id)}
    shown = np.array([row_of[int(q)] for q in rows.query_id], dtype=np.int64)
    shown = shown[failures_first(correct[shown], run.rows.query_id.to_numpy()[shown])]
    files = {"query": [frames.query_file(run.rows.query_id[i]) for i in shown], "top1": [frames.database.frames[top1[i]] for i in shown]}
    precision = eval_precision(run.cfg)
    maps = {k: patch_maps(model, [display_image(run.cfg, f) for f in v], precision) for k, v in files.items()}
    kind = "dustbin" if maps["query"].assign is not None else "attention"
    value_range = heat_range(*(getattr(m, kind) for m in maps.values()))
    if kind == "dustbin":
        views.log_annotations(rec, model.head.clusters)
    for entity in maps:
        views.log_colour_bar(rec, f"{entity}/{kind}", *value_range, maps[entity].grid)

    size, crop = run.cfg.data.image_size, run.cfg.data.crop_ratio
    for n, i in enumerate(progress_bar(shown, desc="recording", unit="query")):
        row = run.rows.iloc[i]
        views.set_query(rec, n, row.query_id)
        for entity, m in maps.items():
            photo, window = native_image(files[entity][n], size, crop)
            if entity == "query":
                label = verdict_label(row.query_id, correct[i], method, None if seq_correct is None else seq_correct[i])
                shape = photo.shape[:2]  # a missing photo's grey stand-in takes the query's size
            else:
                label = rank_label(run, row, frames, 0)
            views.log_photo(rec, entity, photo, label, None if entity == "query" else bool(correct[i]), window)
            views.log_patch_maps(
                rec, entity, m.patch, window[:2], value_range, *(None if a is None else a[n] for a in (m.assign, m.dustbin, m.attention)), opacity=opacity
            )
        log_ranking(rec, "retrieved", run, row, frames, top_k, shape)
        best = sim[i, positives[i]].max() if len(positives[i]) else None
        rank = int(row.first_positive_rank) or (int((sim[i] > best).sum()) + 1 if best is not None else None)
        truth = nearest_positive(row, frames)
        if truth is None:
            views.log_missing_photo(rec, "truth", shape, "no true match in the database")
        else:
            score = sim[i, db_pos(truth)[0]]
            label = f"true f{truth} {score:.3f} ({offset_label(frames, row.query_id, truth)}; best true rank {rank})"
            views.log_photo(rec, "truth", native_image(frames.database.frames[db_pos(truth)[0]], size, crop)[0], label, True)
        # a query without a true match has no best true score: the gap to the runner-up instead
        runner_up = np.sort(sim[i])[-2] if sim.shape[1] > 1 else sim[i, top1[i]]
        margin = float(sim[i, top1[i]] - (runner_up if best is None else best))
        seq = (None, None) if along is None else (bool(seq_correct[i]), float(row.seq_top_scores[0]))
        views.log_query_row(rec, int(row.query_id), bool(correct[i]), rank, float(sim[i, top1[i]]), margin, *seq)
        views.log_route_current(rec, q_xy[i], db_xy[top1[i]], bool(correct[i]))
        views.log_similarity_current(rec, i, int(top1[i]), sim.shape, bool(correct[i]))
        views.log_score(rec, "single_frame", row.top_scores[0], thresholds["single_frame"])
        if along is not None:
            views.log_score(rec, "sequence", row.seq_top_scores[0], thresholds["sequence"])
            if along.drives:
                views.log_drive(rec, i, along.drives[i], sim.shape, bool(seq_correct[i]))
            if method == "filter":
                views.log_belief_current(rec, i, int(along.top1[i]), sim.shape, bool(seq_correct[i]))


def record_compare(rec, runs: list[Run], names: list[str], shown_ids, frames: Frames, top_k: int) -> None:
    """Only the disagreements are logged on the query timeline (= frame id), so a paused
    viewer opens on the first one."""
    a, b = runs
    both = disagreements(a, b)
    differ = both[(both.kind != "agree") & both.query_id.isin(shown_ids)]
    counts = both.kind.value_counts()
    summary = (
        f"# {names[0]} vs {names[1]}, `{a.traversal}`\n\n| kind | queries |\n|---|---|\n"
        f"| {names[0]} right, {names[1]} wrong | {counts.get('a_right_b_wrong', 0)} |\n"
        f"| {names[0]} wrong, {names[1]} right | {counts.get('a_wrong_b_right', 0)} |\n"
        f"| agree | {counts.get('agree', 0)} |\n\nShown: the {len(differ)} disagreements among the selected queries."
    )
    views.log_markdown(rec, "compare/summary", summary)
    # one colour per run, in its line, its bars and the legend: the chart legends cannot all name runs
    colours = views.RUN_COLOURS
    views.log_legend(rec, "legend/runs", names, 1, colours=colours)
    views.log_compare_styles(rec, names, colours)
    for run, name, colour, shift in zip(runs, names, colours, (-0.2, 0.2)):
        views.log_recall(rec, f"recall/{views.entity_part(name)}", run.recalls, colour, shift=shift, width=0.4)
    rows = [r.rows.set_index("query_id", drop=False) for r in runs]
    size, crop = a.cfg.data.image_size, a.cfg.data.crop_ratio
    running = {names[0]: 0, names[1]: 0}
    shown = set(differ.query_id.tolist())
    for q, kind in progress_bar(list(zip(both.query_id, both.kind)), desc="recording", unit="query"):
        if kind == "agree":
            continue
        running[names[0] if kind == "a_right_b_wrong" else names[1]] += 1
        # every logged time shows the photos: a time with counts alone would open on empty panels
        if q not in shown:
            continue
        views.set_query(rec, q, q)
        views.log_compare_counts(rec, running)
        row_a = rows[0].loc[q]
        photo = native_image(frames.query_file(q), size, crop)[0]
        views.log_photo(rec, "query", photo, f"query f{q}", None)
        for run, name, r in zip(runs, names, rows):
            log_ranking(rec, f"{views.entity_part(name)}/retrieved", run, r.loc[q], frames, top_k, photo.shape[:2])
        truth = nearest_positive(row_a, frames)
        if truth is None:
            views.log_missing_photo(rec, "truth", photo.shape[:2], "no true match in the database")
        else:
            image = native_image(frames.database.frames[frames.db_pos(truth)[0]], size, crop)[0]
            views.log_photo(rec, "truth", image, f"true f{truth} ({offset_label(frames, q, truth)})", True)


def log_ranking(rec, entity: str, run: Run, row, frames: Frames, top_k: int, size: tuple[int, int]) -> None:
    """The top-K photos; ``size`` (h, w) that of the grey stand-in for a rank the
    search left empty (FAISS pads a database smaller than K)."""
    for r, db_id in enumerate(row.top_ids[:top_k]):
        if db_id < 0:
            views.log_missing_photo(rec, f"{entity}/{r}", size, f"#{r + 1}: the database has fewer frames")
            continue
        image = native_image(frames.database.frames[frames.db_pos(db_id)[0]], run.cfg.data.image_size, run.cfg.data.crop_ratio)[0]
        views.log_photo(rec, f"{entity}/{r}", image, rank_label(run, row, frames, r), bool(row.top_correct[r]))
