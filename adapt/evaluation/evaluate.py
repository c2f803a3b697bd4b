"""Evaluate a model on a route: descriptors -> FAISS search -> Recall@K and per-query results."""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import torch

from adapt.data.traversal import Route, Traversal
from adapt.errors import DataError
from adapt.evaluation.extract import ExtractOptions, extract_descriptors
from adapt.evaluation.recall import recall_at_k
from adapt.evaluation.search import build_index, search
from adapt.evaluation.stats import chance_band, chance_recall

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SearchOptions:
    ks: tuple[int, ...] = (1, 5, 10)
    save_top_k: int = 10
    index: str = "flat"
    index_kwargs: dict = field(default_factory=dict)


@dataclass
class EvalResult:
    metrics: dict  # per query traversal: R@K, query counts
    per_query: pd.DataFrame  # one row per query frame
    skipped: list[str]  # undecodable files dropped under on_bad_image=skip
    seconds: dict  # wall time of extraction and search


def _describe(model, traversal: Traversal, opts: ExtractOptions, fingerprint: str) -> tuple[np.ndarray, Traversal, list[str]]:
    desc, ok = extract_descriptors(model, traversal.frames, opts, fingerprint=fingerprint, desc=traversal.name)
    skipped = [str(traversal.frames[i]) for i in np.flatnonzero(~ok)]
    if skipped:
        log.warning("%s: skipped %d undecodable images (first: %s)", traversal.name, len(skipped), skipped[0])
    keep = np.flatnonzero(ok)
    if len(keep) == 0:
        raise DataError(f"traversal '{traversal.name}': no decodable images")
    return desc[keep], traversal.subset(keep), skipped


def evaluate(
    model: torch.nn.Module,
    route: Route,
    database: Traversal,
    queries: Sequence[Traversal],
    extract: ExtractOptions,
    search_opts: SearchOptions = SearchOptions(),
) -> EvalResult:
    """Recall@K of each query traversal against ``database`` (both already cut to a split)."""
    t0 = time.perf_counter()
    fingerprint = model.fingerprint() if extract.cache_dir else ""
    db_desc, database, skipped = _describe(model, database, extract, fingerprint)
    described = []
    for q in queries:
        q_desc, q, bad = _describe(model, q, extract, fingerprint)
        described.append((q, q_desc))
        skipped += bad
    t_extract = time.perf_counter() - t0

    t0 = time.perf_counter()
    index = build_index(db_desc, search_opts.index, **search_opts.index_kwargs)
    k_max = max(max(search_opts.ks), search_opts.save_top_k)
    metrics, frames = {}, []
    for q, q_desc in described:
        scores, ranked = search(index, q_desc, k_max)
        positives = route.positives(q, database)
        result = recall_at_k(ranked, positives, search_opts.ks)
        metrics[q.name] = {
            **{f"R@{k}": v for k, v in result.recalls.items()},
            "queries": result.n_evaluated,
            "queries_without_positive": int((~result.has_positive).sum()),
            "database_size": len(database),
            "chance": chance_levels(positives, len(database), search_opts.ks),
        }
        frames.append(_per_query(q, database, scores, ranked, positives, result, search_opts.save_top_k))
    t_search = time.perf_counter() - t0
    return EvalResult(metrics, pd.concat(frames, ignore_index=True), skipped, {"extract": t_extract, "search": t_search})


def chance_levels(positives, database: int, ks) -> dict:
    """Per K, the Recall@K that retrieval at random would score on these queries (``R@K``)
    and the upper end of its 95 % range (``R@K band``): a result inside the band is no
    evidence of any place recognition. Queries without a positive are left out, as in
    ``recall_at_k``."""
    counts = [len(p) for p in positives if len(p)]
    out = {}
    for k in ks:
        if not counts:
            out[f"R@{k}"], out[f"R@{k} band"] = float("nan"), float("nan")
            continue
        mean, upper = chance_band(chance_recall(counts, database, k))
        out[f"R@{k}"], out[f"R@{k} band"] = round(mean, 6), round(upper, 6)
    return out


def _per_query(q: Traversal, db: Traversal, scores, ranked, positives, result, top_k: int) -> pd.DataFrame:
    """Rows that ``adapt inspect`` reads back: ids are original frame ids of each traversal."""
    ranked = ranked[:, :top_k]
    # FAISS pads with id -1 and score -FLT_MAX when the database has fewer than top_k frames
    scores = np.where(ranked >= 0, scores[:, :top_k].astype(np.float64), np.nan)
    top_ids = np.where(ranked >= 0, db.ids[np.clip(ranked, 0, None)], -1)
    rows = {
        "query_traversal": q.name,
        "query_id": q.ids,
        "query_frame": [str(f) for f in q.frames],
        "database": db.name,
        "top_ids": [r.tolist() for r in top_ids],
        "top_scores": [np.round(s, 6).tolist() for s in scores],
        "top_correct": [c.tolist() for c in result.correct[:, :top_k]],
        "first_positive_rank": result.first_positive_rank,
        "positive_ids": [db.ids[p].tolist() for p in positives],
    }
    if q.positions is not None:
        rows["query_x"], rows["query_y"] = q.positions[:, 0], q.positions[:, 1]
    return pd.DataFrame(rows)
