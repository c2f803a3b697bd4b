"""Evaluate a model on a route: descriptors -> FAISS search -> Recall@K and per-query results."""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import torch

from adapt.data.traversal import Route, Traversal, frame_text
from adapt.errors import DataError
from adapt.evaluation.extract import ExtractOptions, extract_descriptors
from adapt.evaluation.precision_recall import PRCurve, pr_curve, pr_summary
from adapt.evaluation.recall import recall_at_k
from adapt.evaluation.search import build_index, search
from adapt.evaluation.sequence import SequenceSettings, build_matcher
from adapt.evaluation.stats import chance_band, chance_recall

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SearchOptions:
    ks: tuple[int, ...] = (1, 5, 10)
    save_top_k: int = 10
    index: str = "flat"
    index_kwargs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SequenceOptions:
    """Sequence matching beside single-frame search: ``method`` a name of
    ``adapt.evaluation.sequence.MATCHERS``, or none."""

    method: str = "none"
    settings: SequenceSettings = field(default_factory=SequenceSettings)


@dataclass
class EvalResult:
    metrics: dict  # per query traversal: R@K, query counts
    per_query: pd.DataFrame  # one row per query frame
    skipped: list[str]  # undecodable files dropped under on_bad_image=skip
    seconds: dict  # wall time of extraction and search
    # per query traversal, the precision-recall curve of its top-1 answers by matching mode
    # ("single-frame" and the sequence method's name); absent where no query had a positive
    curves: dict[str, dict[str, PRCurve]] = field(default_factory=dict)


def _describe(model, traversal: Traversal, opts: ExtractOptions, fingerprint: str) -> tuple[np.ndarray, Traversal, list[str]]:
    desc, ok = extract_descriptors(model, traversal.frames, opts, fingerprint=fingerprint, desc=traversal.name)
    skipped = [frame_text(traversal.frames[i]) for i in np.flatnonzero(~ok)]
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
    sequence: SequenceOptions = SequenceOptions(),
) -> EvalResult:
    """Recall@K of each query traversal against ``database`` (both already cut to a split),
    single-frame and, with ``sequence``, along the route (``seq R@K``), each with the
    precision-recall of its top-1 answers over their scores (AUC-PR, R@100%P, R@99%P)."""
    if sequence.method != "none":
        for t in (database, *queries):
            check_temporal_order(t)
    t0 = time.perf_counter()
    fingerprint = model.fingerprint() if extract.cache_dir else ""
    db_desc, database, skipped = _describe(model, database, extract, fingerprint)
    described = []
    for q in queries:
        q_desc, q, bad = _describe(model, q, extract, fingerprint)
        described.append((q, q_desc))
        skipped += bad
    t_extract = time.perf_counter() - t0

    warn_trivial_ks(database.name, len(database), tuple(search_opts.ks))
    t0 = time.perf_counter()
    index = build_index(db_desc, search_opts.index, **search_opts.index_kwargs)
    k_max = max(max(search_opts.ks), search_opts.save_top_k)
    metrics, frames, curves = {}, [], {}
    for q, q_desc in described:
        scores, ranked = search(index, q_desc, k_max)
        positives = route.positives(q, database)
        warn_wide_ground_truth(q.name, database.name, len(database), chance_recall_at_1(positives, len(database)))
        result = recall_at_k(ranked, positives, search_opts.ks)
        curves[q.name] = {}
        metrics[q.name] = {
            **{f"R@{k}": v for k, v in result.recalls.items()},
            **confidence(scores[:, 0], result, curves[q.name], "single-frame"),
            "queries": result.n_evaluated,
            "queries_without_positive": int((~result.has_positive).sum()),
            "database_size": len(database),
            "chance": chance_levels(positives, len(database), search_opts.ks),
        }
        rows = _per_query(q, database, scores, ranked, positives, result, search_opts.save_top_k)
        if sequence.method != "none":
            seq_scores = match_along_route(q, q_desc @ db_desc.T, sequence)
            seq_ranked = np.argsort(-seq_scores, axis=1, kind="stable")[:, :k_max]
            seq_top = np.take_along_axis(seq_scores, seq_ranked, axis=1)
            # a map smaller than K leaves slots empty, marked -1 as FAISS marks them
            pad = k_max - seq_ranked.shape[1]
            seq_ranked = np.pad(seq_ranked, ((0, 0), (0, pad)), constant_values=-1)
            seq_top = np.pad(seq_top, ((0, 0), (0, pad)), constant_values=np.nan)
            seq = recall_at_k(seq_ranked, positives, search_opts.ks)
            metrics[q.name].update({f"seq R@{k}": v for k, v in seq.recalls.items()})
            metrics[q.name].update({f"seq {k}": v for k, v in confidence(seq_top[:, 0], seq, curves[q.name], sequence.method).items()})
            metrics[q.name]["sequence"] = {"method": sequence.method, **dataclasses.asdict(sequence.settings)}
            top = search_opts.save_top_k
            seq_ids = np.where(seq_ranked >= 0, database.ids[np.clip(seq_ranked, 0, None)], -1)
            rows["seq_top_ids"] = [r.tolist() for r in seq_ids[:, :top]]
            rows["seq_top_scores"] = [np.round(r, 6).tolist() for r in seq_top[:, :top].astype(np.float64)]
            rows["seq_top_correct"] = [c.tolist() for c in seq.correct[:, :top]]
        frames.append(rows)
    t_search = time.perf_counter() - t0
    return EvalResult(metrics, pd.concat(frames, ignore_index=True), skipped, {"extract": t_extract, "search": t_search}, curves)


@functools.cache
def warn_trivial_ks(database: str, size: int, ks: tuple[int, ...]) -> None:
    """One line when a K reaches the database size: every query then retrieves the whole map,
    so its R@K is 1 wherever a true match exists and says nothing of the method. A warning, not
    an error: the default Ks on a short test block are a common, harmless case. Said once per
    database (a training monitor evaluates the same map again and again)."""
    trivial = [f"R@{k}" for k in sorted(set(ks)) if k >= size]
    if trivial:
        log.warning(
            "database '%s' holds %d frames: %s retrieve all of them (K >= the database size) and are 1.0 for every query with a true match",
            database,
            size,
            " and ".join(trivial),
        )


WIDE_CHANCE = 0.5  # above it, a random guess is right more often than not: R@1 measures the ground truth


def chance_recall_at_1(positives, database: int) -> float:
    """R@1 at random over the queries with a true match (``chance_recall`` at K = 1)."""
    counts = [len(p) for p in positives if len(p)]
    return float(chance_recall(counts, database, 1).mean()) if counts else 0.0


@functools.cache
def warn_wide_ground_truth(query: str, database: str, size: int, chance: float) -> None:
    """One line when the ground truth (``data.match`` with its window or radius) makes most of
    the map a true match of a query: R@1 is then near 1 by chance and says nothing of the
    method. A warning, as for trivial Ks; said once per pair and width."""
    if chance >= WIDE_CHANCE:
        log.warning(
            "ground truth of '%s' against '%s': a query's true matches are %.0f%% of the %d database frames on average "
            "(R@1 by chance %.2f), so R@1 says little of the method; narrow data.window or data.radius_m, or use a longer database",
            query,
            database,
            100 * chance,
            size,
            chance,
        )


def check_temporal_order(t: Traversal) -> None:
    """Sequence matching reads a traversal as the video it was: frames in the order taken."""
    back = np.flatnonzero(np.diff(t.ids) <= 0)
    if not len(back):
        back = np.flatnonzero(np.diff(t.timestamps) < 0)
    if len(back):
        i = int(back[0])
        raise DataError(
            f"traversal '{t.name}': frame {t.frames[i + 1]} comes after {t.frames[i]} but was taken before it; "
            "sequence matching needs frames in the order they were taken (or set eval.sequence.method=none)"
        )


def match_along_route(q: Traversal, similarities: np.ndarray, sequence: SequenceOptions) -> np.ndarray:
    """(Q, N) sequence scores of ``q``'s frames against the map; a gap in the frame ids (frames
    a split guard or an unreadable image left out) starts a new stream, as a robot's would
    restart where its video breaks."""
    matcher = build_matcher(sequence.method, similarities.shape[1], **dataclasses.asdict(sequence.settings))
    out = np.empty(similarities.shape, dtype=np.float64)
    starts = [0, *(np.flatnonzero(np.diff(q.ids) > 1) + 1).tolist(), len(q)]
    for a, b in zip(starts[:-1], starts[1:]):
        out[a:b] = matcher.match(similarities[a:b].astype(np.float64))
    return out


def confidence(top_scores: np.ndarray, result, curves: dict, mode: str) -> dict:
    """AUC-PR, R@100%P and R@99%P of the top-1 answers accepted by their score; the curve goes
    into ``curves[mode]``."""
    try:
        curves[mode] = pr_curve(np.asarray(top_scores, np.float64), result.correct[:, 0], result.has_positive)
        return pr_summary(curves[mode])
    except ValueError:
        # no query with a true match, or no answer at all: no curve to summarise
        return {"AUC-PR": float("nan"), "R@100%P": float("nan"), "R@99%P": float("nan")}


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
        "query_frame": [frame_text(f) for f in q.frames],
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
