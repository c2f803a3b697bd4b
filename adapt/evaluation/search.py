"""Nearest-neighbour search over L2-normalised descriptors with FAISS (inner product)."""

from __future__ import annotations

import faiss
import numpy as np
import torch

from adapt.errors import ConfigError

INDEXES = ("flat", "ivf", "hnsw", "ivfpq")
# ivfpq's 8-bit sub-quantisers each train 2^8 centroids, one training point per centroid at least
PQ_MIN_POINTS = 2**8
# below this many queries FAISS scans a flat map on one thread per query; one matrix product
# over torch's threads reads the map about twice as fast (reports/bench/localize.md, search
# flat). torch's, not numpy's: OpenBLAS threads spin on after a product and slow the next
# forward pass on the same cores
FEW_QUERIES = 20


def build_index(db: np.ndarray, kind: str = "flat", *, ivf_lists: int = 64, ivf_probe: int = 8, pq_m: int = 32, hnsw_m: int = 32):
    """An inner-product index over ``db`` (N, D). flat is exact; ivf/ivfpq/hnsw trade exactness
    for speed and memory on large maps (ivfpq stores pq_m bytes per descriptor)."""
    db = np.ascontiguousarray(db, dtype=np.float32)
    n, d = db.shape
    if kind == "flat":
        index = faiss.IndexFlatIP(d)
    elif kind == "hnsw":
        index = faiss.IndexHNSWFlat(d, hnsw_m, faiss.METRIC_INNER_PRODUCT)
    elif kind in ("ivf", "ivfpq"):
        # FAISS needs ~39 training points per list; shrink the list count for small maps
        nlist = max(1, min(ivf_lists, n // 39))
        quantizer = faiss.IndexFlatIP(d)
        if kind == "ivf":
            index = faiss.IndexIVFFlat(quantizer, d, nlist, faiss.METRIC_INNER_PRODUCT)
        else:
            if d % pq_m:
                raise ConfigError(f"eval.pq_m: {pq_m} must divide the descriptor size {d}")
            if n < PQ_MIN_POINTS:
                raise ConfigError(
                    f"eval.index=ivfpq: the map holds {n} descriptors, product quantisation trains on >= {PQ_MIN_POINTS}; use eval.index=flat or ivf"
                )
            index = faiss.IndexIVFPQ(quantizer, d, nlist, pq_m, 8, faiss.METRIC_INNER_PRODUCT)
        index.train(db)
        index.nprobe = min(ivf_probe, nlist)
    else:
        raise ConfigError(f"eval.index: unknown '{kind}'; valid: {', '.join(INDEXES)}")
    index.add(db)
    return index


def search(index, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(scores, ids), each (Q, k), best first; ids are -1 where the database has fewer than k
    entries (their scores the lowest float32, as FAISS pads)."""
    queries = np.ascontiguousarray(queries, dtype=np.float32)
    if type(index) is faiss.IndexFlatIP and len(queries) < FEW_QUERIES and index.ntotal:
        return _flat_few(index, queries, k)
    return index.search(queries, k)


def _flat_few(index: faiss.IndexFlatIP, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact inner-product search of a few queries as one matrix product with the map's own
    storage (no copy); ties go to the lower id, as FAISS orders them."""
    db = faiss.rev_swig_ptr(index.get_xb(), index.ntotal * index.d).reshape(index.ntotal, index.d)
    all_scores = (torch.from_numpy(queries) @ torch.from_numpy(db).T).numpy()
    top = min(k, index.ntotal)
    best = np.sort(np.argpartition(-all_scores, top - 1, axis=1)[:, :top], axis=1)
    order = np.argsort(-np.take_along_axis(all_scores, best, axis=1), axis=1, kind="stable")
    ids = np.take_along_axis(best, order, axis=1)
    scores = np.take_along_axis(all_scores, ids, axis=1)
    if top < k:
        ids = np.pad(ids, ((0, 0), (0, k - top)), constant_values=-1)
        scores = np.pad(scores, ((0, 0), (0, k - top)), constant_values=np.finfo(np.float32).min)
    return scores, ids
