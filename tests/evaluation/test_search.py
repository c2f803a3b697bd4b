"""FAISS search, and the few-query path over a flat map that must give FAISS's answers."""

import faiss
import numpy as np
import pytest

from adapt.evaluation import search as search_mod
from adapt.evaluation.search import FEW_QUERIES, build_index, search


def unit(rng, n, d):
    x = rng.standard_normal((n, d)).astype(np.float32)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


@pytest.mark.parametrize("n, queries, k", [(500, 1, 5), (500, 7, 10), (40, FEW_QUERIES - 1, 40), (3, 2, 5), (1, 1, 1)])
def test_few_queries_on_a_flat_map_match_faiss(n, queries, k):
    rng = np.random.default_rng(n + queries + k)
    index = build_index(unit(rng, n, 64))
    q = unit(rng, queries, 64)
    scores, ids = search(index, q, k)
    want_scores, want_ids = index.search(q, k)
    assert scores.shape == ids.shape == (queries, k) and scores.dtype == np.float32
    np.testing.assert_array_equal(ids, want_ids)
    np.testing.assert_allclose(scores, want_scores, rtol=1e-5, atol=1e-6)


def test_ties_go_to_the_lower_id_and_padding_is_faiss_padding():
    db = np.array([[1, 0], [0, 1], [1, 0], [0, 1]], dtype=np.float32)
    index = build_index(db)
    scores, ids = search(index, np.array([[1, 0]], dtype=np.float32), 6)
    assert ids.tolist() == [[0, 2, 1, 3, -1, -1]]
    assert scores[0, :4].tolist() == [1, 1, 0, 0] and (scores[0, 4:] == np.finfo(np.float32).min).all()


def test_many_queries_and_other_indexes_go_to_faiss(monkeypatch):
    calls = []
    monkeypatch.setattr(search_mod, "_flat_few", lambda *a: calls.append(a) or (None, None))
    rng = np.random.default_rng(0)
    db = unit(rng, 600, 32)
    search(build_index(db), unit(rng, FEW_QUERIES, 32), 5)
    search(build_index(db, "ivf", ivf_lists=4), unit(rng, 1, 32), 5)
    assert calls == []
    search(build_index(db), unit(rng, 1, 32), 5)
    assert len(calls) == 1 and isinstance(calls[0][0], faiss.IndexFlatIP)
