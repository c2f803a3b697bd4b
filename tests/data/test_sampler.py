import itertools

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


def check_batch(batch, where, k, exclusion):
    anchors = [where[a] for a, _ in batch]
    for (a, p) in batch:
        (ta, ia), (tp, ip) = where[a], where[p]
        assert ta == tp and a != p and abs(ia - ip) <= k
    for (ta, ia), (tb, ib) in itertools.combinations(anchors, 2):
        assert ta != tb or abs(ia - ib) >= exclusion
    # consequence: no other pair's anchor or positive lies within +-k of an anchor
    for (a, _), (b, q) in itertools.permutations(batch, 2):
        for other in (b, q):
            (ta, ia), (to, io) = where[a], where[other]
            assert ta != to or abs(ia - io) > k


@pytest.mark.parametrize("k", [1, 3])
def test_rule_holds_over_many_batches_and_epochs(k):
    traversals = [300, 150, list(range(0, 400, 2))]  # the third has a frame gap of 2 ids
    where = locate(traversals)
    sampler = TemporalPairSampler(traversals, batch_size=16, k=k, seed=3)
    for epoch in range(4):
        sampler.set_epoch(epoch)
        batches = list(sampler)
        # with k = 1 the frames of the third traversal (2 ids apart) have no positive
        n_anchors = 450 + (200 if k > 1 else 0)
        assert len(batches) == len(sampler) == n_anchors // 16
        anchors = [a for batch in batches for a, _ in batch]
        assert len(anchors) == len(set(anchors))  # each frame is an anchor at most once
        for batch in batches:
            assert len(batch) == 16
            check_batch(batch, where, k, 2 * k + 1)


def test_tight_batches_stay_full():
    # 600 frames in batches of 64 at exclusion 7: a batch spans most of the traversal
    sampler = TemporalPairSampler([600], batch_size=64, k=3)
    where = locate([600])
    for epoch in range(3):
        sampler.set_epoch(epoch)
        assert len(sampler) == 9
        for batch in sampler:
            check_batch(batch, where, 3, 7)


def test_wider_exclusion_and_id_gaps_without_positives():
    traversals = [[0, 1, 2, 10, 20, 21, 22, 23, 40]]  # 10 and 40 have nothing within +-1
    sampler = TemporalPairSampler(traversals, batch_size=2, k=1, exclusion=5, seed=0)
    where = locate(traversals)
    anchors = {a for batch in sampler for a, _ in batch}
    assert where.index((0, 10)) not in anchors and where.index((0, 40)) not in anchors
    for batch in sampler:
        check_batch(batch, where, 1, 5)


def test_deterministic_in_seed_and_epoch():
    a, b = TemporalPairSampler([200], 8, seed=1), TemporalPairSampler([200], 8, seed=1)
    assert list(a) == list(b)
    b.set_epoch(1)
    assert list(a) != list(b)
    assert list(TemporalPairSampler([200], 8, seed=2)) != list(a)


def test_shards_are_slices_of_one_global_batch_that_obeys_the_rule():
    traversals = [500, 300]
    where = locate(traversals)
    shards = [TemporalPairSampler(traversals, 8, seed=5, num_replicas=3, rank=r) for r in range(3)]
    for s in shards:
        s.set_epoch(2)
    per_rank = [list(s) for s in shards]
    assert len({len(b) for b in per_rank}) == 1 and len(per_rank[0]) == 800 // 24
    for batches in zip(*per_rank):
        assert all(len(b) == 8 for b in batches)
        check_batch([pair for b in batches for pair in b], where, 3, 7)
    single = TemporalPairSampler(traversals, 24, seed=5)
    single.set_epoch(2)
    assert [sum(b, []) for b in zip(*per_rank)] == list(single)


def test_rejects_impossible_settings():
    with pytest.raises(ValueError, match="2k \\+ 1"):
        TemporalPairSampler([100], 4, k=3, exclusion=6)
    with pytest.raises(ValueError, match="at most"):
        TemporalPairSampler([100], 20, k=3)  # 100 frames fit only 15 anchors 7 apart
    with pytest.raises(ValueError, match="increasing"):
        TemporalPairSampler([[3, 2, 1]], 1)
