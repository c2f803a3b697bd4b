"""``adapt inspect``: turn one run (failure inspection) or two (where they disagree) into a
rerun recording. This module decides what each view shows; ``rerun_views`` draws it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from adapt.config import to_dict
from adapt.errors import DataError
from adapt.evaluation.run import eval_options
from adapt.visualization import rerun_views as views
from adapt.visualization.inspect import (
    Frames, Run, disagreements, display_image, is_salad, load_model, load_run, nearest_positive, offset_label, patch_maps,
    rebuild_frames, select, similarity,
)


def inspect(run_dirs: list[str], queries: str | None = None, failures_only: bool = False, top_k: int = 5,
            out: str | None = None, web_port: int | None = None, traversal: str | None = None) -> Path:
    """Record the views into an .rrd (and with ``web_port`` serve it); returns its path."""
    if len(run_dirs) not in (1, 2):
        raise DataError(f"adapt inspect takes one run directory, or two to compare; got {len(run_dirs)}")
    runs = [load_run(d, traversal) for d in run_dirs]
    saved_k = min(len(r.rows.top_ids.iloc[0]) for r in runs)
    if not 1 <= top_k <= saved_k:
        raise DataError(f"--top-k: must lie in 1..{saved_k} (retrievals saved per query, eval.save_top_k)")
    rows = select(runs[0], queries, failures_only)
    if rows.empty:
        raise DataError("no query to show: --failures-only found no failure among the chosen queries")
    path = Path(out) if out else runs[0].path / ("compare.rrd" if len(runs) == 2 else "inspect.rrd")
    frames = rebuild_frames(runs[0])
    if len(runs) == 1:
        model = load_model(runs[0])
        geo = frames.database.latlon is not None and frames.query.latlon is not None
        map_kind = "dustbin" if is_salad(model.head) else "attention"
        rec = views.open_recording(runs[0].path.name, views.single_blueprint(top_k, map_kind, geo, runs[0].cfg.data.image_size), path)
        record_single(rec, runs[0], rows, frames, model, top_k)
    else:
        names = [r.path.name for r in runs]
        rec = views.open_recording(f"{names[0]}_vs_{names[1]}", views.compare_blueprint(top_k, names, [r.cfg.data.image_size for r in runs]), path)
        record_compare(rec, runs[0], runs[1], rows.query_id, frames, top_k)
    views.close(rec)
    print(f"recording in {path}", flush=True)
    if web_port is not None:
        views.serve(path, web_port)
    return path


def record_single(rec, run: Run, rows, frames: Frames, model, top_k: int) -> None:
    sim = similarity(run, model, frames)
    db_pos = frames.db_pos
    positives = [db_pos(p) for p in run.rows.positive_ids]
    cells = np.array([(r, c) for r, p in enumerate(positives) for c in p], dtype=np.int64).reshape(-1, 2)
    correct = run.correct1
    top1 = db_pos([ids[0] for ids in run.rows.top_ids])

    views.log_markdown(rec, "run", run_markdown(run, len(rows)))
    views.log_recall(rec, "recall", run.recalls)
    views.log_series_styles(rec)
    views.log_similarity(rec, sim, cells)
    db_xy, q_xy = route_xy(frames)
    q_xy = q_xy[frames.q_pos(run.rows.query_id)]
    q_ll = None if frames.query.latlon is None else frames.query.latlon[frames.q_pos(run.rows.query_id)]
    views.log_route(rec, db_xy, q_xy, correct, db_xy[top1], frames.database.latlon, q_ll)

    # the maps of every shown query and its top-1 in batches, before logging query by query
    row_of = {int(q): i for i, q in enumerate(run.rows.query_id)}
    shown = [row_of[int(q)] for q in rows.query_id]
    images = {"query": [display_image(run.cfg, run.rows.query_frame[i]) for i in shown],
              "top1": [display_image(run.cfg, frames.database.frames[top1[i]]) for i in shown]}
    precision = eval_options(run.cfg)[0].precision
    maps = {k: patch_maps(model, v, precision) for k, v in images.items()}
    if maps["query"].assign is not None:
        views.log_annotations(rec, model.head.clusters)

    for n, i in enumerate(tqdm(shown, desc="recording", unit="query")):
        row = run.rows.iloc[i]
        views.set_query(rec, row.query_id)
        views.log_photo(rec, "query", images["query"][n], f"query f{row.query_id}", None)
        for entity, m in maps.items():
            views.log_patch_maps(rec, entity, m.patch, *(None if a is None else a[n] for a in (m.assign, m.dustbin, m.attention)))
        log_ranking(rec, "retrieved", run, row, frames, top_k)
        views.log_photo(rec, "top1", images["top1"][n], rank_label(run, row, frames, 0), bool(correct[i]))
        best = sim[i, positives[i]].max() if len(positives[i]) else None
        rank = int(row.first_positive_rank) or (int((sim[i] > best).sum()) + 1 if best is not None else None)
        truth = nearest_positive(row, frames)
        if truth is not None:
            score = sim[i, db_pos(truth)[0]]
            label = f"true f{truth} {score:.3f} ({offset_label(frames, row.query_id, truth)}; best true rank {rank})"
            views.log_photo(rec, "truth", display_image(run.cfg, frames.database.frames[db_pos(truth)[0]]), label, True)
        # a query without a true match has no best true score: the gap to the runner-up instead
        runner_up = np.sort(sim[i])[-2] if sim.shape[1] > 1 else sim[i, top1[i]]
        views.log_query_scalars(rec, bool(correct[i]), rank, float(sim[i, top1[i]] - (runner_up if best is None else best)))
        views.log_route_current(rec, q_xy[i], db_xy[top1[i]], bool(correct[i]))
        views.log_similarity_current(rec, i, int(top1[i]), sim.shape, bool(correct[i]))


def record_compare(rec, a: Run, b: Run, shown_ids, frames: Frames, top_k: int) -> None:
    both = disagreements(a, b)
    differ = both[(both.kind != "agree") & both.query_id.isin(shown_ids)]
    counts = both.kind.value_counts()
    summary = (f"# {a.path.name} (A) vs {b.path.name} (B), `{a.traversal}`\n\n| kind | queries |\n|---|---|\n"
               f"| A right, B wrong | {counts.get('a_right_b_wrong', 0)} |\n| A wrong, B right | {counts.get('a_wrong_b_right', 0)} |\n"
               f"| agree | {counts.get('agree', 0)} |\n\nShown: the {len(differ)} disagreements among the selected queries.")
    views.log_markdown(rec, "compare/summary", summary)
    views.log_recall(rec, "recall/a", a.recalls, (80, 140, 230), shift=-0.2, width=0.4)
    views.log_recall(rec, "recall/b", b.recalls, (240, 160, 40), shift=0.2, width=0.4)
    running = {"a_right_b_wrong": 0, "a_wrong_b_right": 0}
    for q, kind in zip(both.query_id, both.kind):
        running[kind] = running.get(kind, 0) + 1
        views.set_query(rec, q)
        views.log_compare_counts(rec, running["a_right_b_wrong"], running["a_wrong_b_right"])
    rows = {"a": a.rows.set_index("query_id", drop=False), "b": b.rows.set_index("query_id", drop=False)}
    for q in tqdm(differ.query_id, desc="recording", unit="query"):
        views.set_query(rec, q)
        row_a = rows["a"].loc[q]
        views.log_photo(rec, "query", display_image(a.cfg, row_a.query_frame), f"query f{q}", None)
        for side, run in (("a", a), ("b", b)):
            log_ranking(rec, f"{side}/retrieved", run, rows[side].loc[q], frames, top_k)
        truth = nearest_positive(row_a, frames)
        if truth is not None:
            image = display_image(a.cfg, frames.database.frames[frames.db_pos(truth)[0]])
            views.log_photo(rec, "truth", image, f"true f{truth} ({offset_label(frames, q, truth)})", True)


def log_ranking(rec, entity: str, run: Run, row, frames: Frames, top_k: int) -> None:
    for r, db_id in enumerate(row.top_ids[:top_k]):
        if db_id < 0:  # FAISS padding: the database is smaller than K
            continue
        image = display_image(run.cfg, frames.database.frames[frames.db_pos(db_id)[0]])
        views.log_photo(rec, f"{entity}/{r}", image, rank_label(run, row, frames, r), bool(row.top_correct[r]))


def rank_label(run: Run, row, frames: Frames, r: int) -> str:
    db_id = int(row.top_ids[r])
    return f"#{r + 1} f{db_id} {row.top_scores[r]:.3f} ({offset_label(frames, row.query_id, db_id)})"


def route_xy(frames: Frames) -> tuple[np.ndarray, np.ndarray]:
    """Metric positions when both traversals have them; else frame id along a line, the
    database at y = 0 and the queries at y = 1."""
    db, q = frames.database, frames.query
    if db.positions is not None and q.positions is not None:
        return db.positions.astype(np.float32), q.positions.astype(np.float32)
    return (np.stack([db.ids, np.zeros(len(db))], 1).astype(np.float32), np.stack([q.ids, np.ones(len(q))], 1).astype(np.float32))


def run_markdown(run: Run, shown: int) -> str:
    m = run.metrics
    recalls = "\n".join(f"| R@{k} | {v:.3f} |" for k, v in sorted(run.recalls.items()))
    q = m["queries"][run.traversal]
    return (f"# {m.get('name', run.path.name)}\n\n`{run.traversal}` -> `{m.get('database')}` ({m.get('dataset')}, split "
            f"{m.get('split')}): {q.get('queries')} queries, {shown} shown; head `{m.get('head')}`, regime "
            f"`{m.get('regime', 'none (eval)')}`, weights `{m.get('weights')}`\n\n| metric | value |\n|---|---|\n{recalls}\n\n"
            f"## config\n\n```yaml\n{yaml.safe_dump(to_dict(run.cfg), sort_keys=False)}```\n")
