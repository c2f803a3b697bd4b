"""Map search with FAISS over 8448-d descriptors (SALAD's 64 x 128 + 256): exact inner
product against IVF-PQ, at 1k, 10k and 100k database frames.

    python benchmarks/search.py [--sizes 1000,10000,100000]

The database is a route: consecutive descriptors are a random walk on the unit sphere, so
nearby frames look alike as in real traversals (cosine ~0.5 ten frames apart); queries are
database frames with noise (cosine ~0.91 to their own frame, ~0.96 between consecutive frames). Figures: latency per query (batched, 1000 queries), index memory
(serialised size) and the agreement of IVF-PQ's top-1 with the exact top-1.
"""

from __future__ import annotations

import argparse
import time

import faiss
import numpy as np
from _common import machine, write

from adapt.evaluation.search import build_index, search

DIM = 8448
# 8-bit PQ codebooks need ~39 training points per centroid (256 x 39): smaller maps are
# searched exactly, which is also what adapt does by default
MIN_PQ_TRAIN = 9984
# per-dimension query noise: |noise| ~ 0.46, a query's cosine to its own frame ~0.91
NOISE = 0.005


def route_descriptors(n: int, rng: np.random.Generator, step: float = 0.3) -> np.ndarray:
    x = np.empty((n, DIM), dtype=np.float32)
    cur = rng.standard_normal(DIM).astype(np.float32)
    cur /= np.linalg.norm(cur)
    for i in range(n):
        cur = cur + step * rng.standard_normal(DIM).astype(np.float32) / np.sqrt(DIM)
        cur /= np.linalg.norm(cur)
        x[i] = cur
    return x


def latency(index, q: np.ndarray, k: int = 10) -> float:
    search(index, q[:10], k)
    t0 = time.perf_counter()
    search(index, q, k)
    return (time.perf_counter() - t0) / len(q)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--sizes", default="1000,10000,100000")
    p.add_argument("--queries", type=int, default=1000)
    p.add_argument("--pq-m", type=int, default=1056, help="sub-quantisers (bytes per vector); 1056 = 32x compression of the codes")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    rows, data = [], []
    for n in (int(s) for s in args.sizes.split(",")):
        db = route_descriptors(n, rng)
        pick = rng.choice(n, size=min(args.queries, n), replace=False)
        q = db[pick] + NOISE * rng.standard_normal((len(pick), DIM)).astype(np.float32)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        exact = build_index(db, "flat")
        t_exact = latency(exact, q)
        _, top_exact = search(exact, q, 1)
        if n < MIN_PQ_TRAIN:
            rows.append(f"| {n:,} | {t_exact * 1e3:.3f} | - | {n * DIM * 4 / 2**20:.0f} | - | - | - | - |")
            data.append({"n": n, "exact_ms": t_exact * 1e3})
            continue
        t0 = time.perf_counter()
        lists = int(max(1, min(1024, np.sqrt(n) * 4)))
        approx = build_index(db, "ivfpq", ivf_lists=lists, ivf_probe=16, pq_m=args.pq_m)
        t_build = time.perf_counter() - t0
        t_pq = latency(approx, q)
        _, top_pq = search(approx, q, 1)
        agree = float((top_pq[:, 0] == top_exact[:, 0]).mean())
        mem_exact, mem_pq = n * DIM * 4, faiss.serialize_index(approx).nbytes
        entry = {
            "n": n,
            "exact_ms": t_exact * 1e3,
            "ivfpq_ms": t_pq * 1e3,
            "exact_mib": mem_exact / 2**20,
            "ivfpq_mib": mem_pq / 2**20,
            "compression": mem_exact / mem_pq,
            "r1_agreement": agree,
            "ivfpq_build_s": t_build,
            "lists": lists,
        }
        data.append(entry)
        rows.append(
            f"| {n:,} | {entry['exact_ms']:.3f} | {entry['ivfpq_ms']:.3f} | {entry['exact_mib']:.0f} | {entry['ivfpq_mib']:.1f} | "
            f"{entry['compression']:.1f}x | **{agree:.3f}** | {t_build:.1f} |"
        )
        print(rows[-1], flush=True)
        del db, exact, approx
    body = (
        f"IVF-PQ: `IndexIVFPQ` with up to 1024 lists (4 sqrt(n)), 16 probed, {args.pq_m} sub-quantisers of 8 bits; "
        f"{args.queries} queries per size; latency is per query in a batched search for the top 10. Maps below "
        f"{MIN_PQ_TRAIN:,} frames are too small to train 8-bit PQ codebooks and are searched exactly.\n\n"
        "| database | exact ms/query | IVF-PQ ms/query | exact MiB | IVF-PQ MiB | compression | R@1 agreement with exact (target >= 0.95 at >= 16x) | IVF-PQ build s |\n"
        "| --- | --- | --- | --- | --- | --- | --- | --- |\n" + "\n".join(rows) + "\n"
    )
    write("search", "Map search: exact vs IVF-PQ over 8448-d descriptors", body, {"machine": machine(), "sizes": data, "pq_m": args.pq_m})


if __name__ == "__main__":
    main()
