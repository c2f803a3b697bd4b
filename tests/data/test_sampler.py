from collections import Counter

import numpy as np
import pytest

from adapt.data.sampler import TemporalPairSampler


def locate(traversals):
    """dataset index -> (traversal, frame id), built independently of the sampler."""
    out = []
    for t, tr in enumerate(traversals):
        ids = range(tr) if isinstance(tr, int) else tr
        out += [(t, int(i)) for i in ids]
    return out


def check_batch(batch, where, k, size):
    """One traversal, distinct anchors, each positive another frame of it within +-k ids."""
    assert len(batch) == size
    assert len({where[a][0] for pair in batch for a in pair}) == 1
    assert len({a for a, _ in batch}) == size
    for a, p in batch:
        (ta, ia), (tp, ip) = where[a], where[p]
        assert ta == tp and a != p and abs(ia - ip) <= k


@pytest.mark.parametrize("k", [1, 3])
def test_every_batch_is_one_traversal_and_epochs_cover_the_frames(k):
    traversals = [300, 150]
    if k > 1:
        traversals.append(list(range(0, 400, 2)))  # a frame gap of 2 ids: positives only for k >= 2
    where = locate(traversals)
    sizes = [300, 150, 200][: len(traversals)]
    per = [19, 9, 13][: len(traversals)]  # round(m / 16): top-up, 6 sit out, top-up
    sampler = TemporalPairSampler(traversals, batch_size=16, k=k, seed=3)
    for epoch in range(4):
        sampler.set_epoch(epoch)
        batches = list(sampler)
        assert len(batches) == len(sampler) == sum(per)
        for batch in batches:
            check_batch(batch, where, k, 16)
        for t, (n, m) in enumerate(zip(per, sizes)):
            mine = [b for b in batches if where[b[0][0]][0] == t]
            seen = Counter(a for b in mine for a, _ in b)
            assert len(mine) == n
            if n * 16 >= m:  # every anchor at least once, the top-up ones twice
                assert len(seen) == m and max(seen.values()) == 2
            else:  # each at most once, the rest sat out
                assert len(seen) == n * 16 and max(seen.values()) == 1
        # the traversals' batches are interleaved, not one traversal after the other
        order = [where[b[0][0]][0] for b in batches]
        assert order != sorted(order)


def test_positives_are_uniform_over_the_window_and_never_the_anchor():
    sampler = TemporalPairSampler([50], batch_size=48, k=2, seed=0)
    offsets = []
    for epoch in range(200):
        sampler.set_epoch(epoch)
        offsets += [p - a for batch in sampler for a, p in batch if 2 <= a < 48]
    counts = np.array([offsets.count(d) for d in (-2, -1, 1, 2)])
    assert 0 not in offsets and set(offsets) == {-2, -1, 1, 2}
    assert np.all(np.abs(counts / counts.sum() - 0.25) < 0.02)


def test_paper_batch_on_a_gardens_point_train_block():
    # 60 % of 200 frames, batch 64, +-3: infeasible under the old exclusion rule
    sampler = TemporalPairSampler([list(range(120))], batch_size=64, k=3)
    where = locate([list(range(120))])
    for epoch in range(3):
        sampler.set_epoch(epoch)
        batches = list(sampler)
        assert len(batches) == 2
        for batch in batches:
            check_batch(batch, where, 3, 64)
        assert {a for b in batches for a, _ in b} == set(range(120))


def test_id_gaps_without_positives():
    traversals = [[0, 1, 2, 10, 20, 21, 22, 23, 40]]  # 10 and 40 have nothing within +-1
    sampler = TemporalPairSampler(traversals, batch_size=2, k=1, seed=0)
    where = locate(traversals)
    anchors = {a for batch in sampler for a, _ in batch}
    assert where.index((0, 10)) not in anchors and where.index((0, 40)) not in anchors
    for batch in sampler:
        check_batch(batch, where, 1, 2)


def test_deterministic_in_seed_and_epoch():
    a, b = TemporalPairSampler([200, 100], 8, seed=1), TemporalPairSampler([200, 100], 8, seed=1)
    assert list(a) == list(b)
    b.set_epoch(1)
    assert list(a) != list(b)
    a.set_epoch(1)
    assert list(a) == list(b)
    assert list(TemporalPairSampler([200, 100], 8, seed=2)) != list(TemporalPairSampler([200, 100], 8, seed=1))


def test_shards_are_disjoint_slices_of_one_single_traversal_global_batch():
    traversals = [500, 300]
    where = locate(traversals)
    for replicas in (2, 3):
        shards = [TemporalPairSampler(traversals, 8, seed=5, num_replicas=replicas, rank=r) for r in range(replicas)]
        for s in shards:
            s.set_epoch(2)
        per_rank = [list(s) for s in shards]
        single = TemporalPairSampler(traversals, 8 * replicas, seed=5)
        single.set_epoch(2)
        assert len({len(b) for b in per_rank}) == 1 and len(per_rank[0]) == len(single)
        for batches, whole in zip(zip(*per_rank), single):
            anchors = [{a for a, _ in b} for b in batches]
            assert all(len(a) == 8 for a in anchors)
            assert all(x.isdisjoint(y) for i, x in enumerate(anchors) for y in anchors[i + 1 :])
            assert sum(batches, []) == whole
            check_batch(whole, where, 3, 8 * replicas)


def test_rejects_impossible_settings():
    with pytest.raises(ValueError, match="traversal night is too short for a batch of 64 distinct anchors: 40 of its 40"):
        TemporalPairSampler([200, 40], 32, k=3, num_replicas=2, names=["day", "night"])
    with pytest.raises(ValueError, match="0 of its 100 frames have another frame within"):
        TemporalPairSampler([list(range(0, 300, 3))], 4, k=2)
    with pytest.raises(ValueError, match="increasing"):
        TemporalPairSampler([[3, 2, 1]], 1)
    with pytest.raises(ValueError, match="k must be"):
        TemporalPairSampler([100], 4, k=0)
