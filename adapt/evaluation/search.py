"""Nearest-neighbour search over L2-normalised descriptors with FAISS (inner product)."""

from __future__ import annotations

import faiss
import numpy as np

from adapt.errors import ConfigError

INDEXES = ("flat", "ivf", "hnsw", "ivfpq")
# ivfpq's 8-bit sub-quantisers each train 2^8 centroids, one training point per centroid at least
PQ_MIN_POINTS = 2**8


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
                    f"eval.index=ivfpq: the map holds {n} descriptors, product quantisation trains on >= {PQ_MIN_POINTS}; "
                    "use eval.index=flat or ivf"
                )
            index = faiss.IndexIVFPQ(quantizer, d, nlist, pq_m, 8, faiss.METRIC_INNER_PRODUCT)
        index.train(db)
        index.nprobe = min(ivf_probe, nlist)
    else:
        raise ConfigError(f"eval.index: unknown '{kind}'; valid: {', '.join(INDEXES)}")
    index.add(db)
    return index


def search(index, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(scores, ids), each (Q, k); ids are -1 where the database has fewer than k entries."""
    scores, ids = index.search(np.ascontiguousarray(queries, dtype=np.float32), k)
    return scores, ids
