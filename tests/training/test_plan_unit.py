"""TrainFrames, clip_strides, distill_pool, largest_batches and PlanMaker, checked plan by plan against naive counts."""

from pathlib import Path

import numpy as np
import pytest

from adapt.data.formats.generic import read_traversal
from adapt.data.traversal import Traversal
from adapt.errors import ConfigError
from adapt.training.plan import PlanMaker, TrainFrames, clip_strides, distill_pool, largest_batches

WINDOW = 2
# train blocks of unequal lengths, one not starting at frame 0: offsets and ids must not be confused
BLOCKS = {"day": range(0, 18), "day_offset": range(3, 17), "night": range(0, 10)}


@pytest.fixture
def data(generic_route):
    return TrainFrames([read_traversal(generic_route / name).subset(np.asarray(block)) for name, block in BLOCKS.items()])


def maker(data, **kw):
    args = dict(batch_ret=3, batch_dist=4, pos_window=WINDOW, clips=False, clip_len=3, clip_stride=1, clip_spacing=2, steps_per_epoch=0, seed=11)
    return PlanMaker(data, **{**args, **kw})


def as_lists(plan):
    """A plan's batches as plain lists, so that two plans compare with ==."""
    dist = None if plan.distill is None else [d.tolist() for d in plan.distill]
    return plan.retrieval, dist


def naive_anchors(ids, k):
    return [i for i in range(len(ids)) if any(j != i and abs(ids[j] - ids[i]) <= k for j in range(len(ids)))]


def naive_clips(length, clip_len, stride, spacing):
    return [[s + stride * j for j in range(clip_len)] for s in range(0, length, spacing) if s + stride * (clip_len - 1) < length]


def test_train_frames_concatenate_traversals_with_their_keys(data):
    rows = [(t, i, name) for t, (name, block) in enumerate(BLOCKS.items()) for i in block]
    assert len(data) == len(rows) == 42
    assert [f.parent.parent.name for f in data.frames] == [name for _, _, name in rows]
    assert [int(f.stem) for f in data.frames] == [i for _, i, _ in rows]
    assert data.keys.traversal.tolist() == [t for t, _, _ in rows]
    assert data.keys.ids.tolist() == [i for _, i, _ in rows]
    assert data.offsets.tolist() == [0, 18, 32]
    # generic_route puts frame i of traversal ``seed`` at (10 i, 0.5 seed)
    np.testing.assert_array_equal(data.keys.positions, [[10.0 * i, 0.5 * t] for t, i, _ in rows])


def test_plans_are_a_pure_function_of_seed_stage_epoch_and_rank(data):
    p = maker(data)
    first = as_lists(p.plan(0, 0, retrieval=True, distill=True))
    p.plan(2, 5, retrieval=True, distill=True)  # leaves the sampler at another epoch
    assert as_lists(p.plan(0, 0, True, True)) == first == as_lists(maker(data).plan(0, 0, True, True))
    for other in (maker(data).plan(1, 0, True, True), maker(data).plan(0, 1, True, True), maker(data, seed=12).plan(0, 0, True, True)):
        ret, dist = as_lists(other)
        assert ret != first[0] and dist != first[1]
    ranks = [as_lists(maker(data, world_size=2, rank=r, batch_dist=2).plan(0, 0, True, True)) for r in (0, 1, 0)]
    assert ranks[0] == ranks[2] and ranks[0][0] != ranks[1][0] and ranks[0][1] != ranks[1][1]
    plan = p.plan(0, 0, True, True)
    assert (plan.seed, plan.stage, plan.epoch, plan.rank) == (11, 0, 0, 0) and plan.keys is data.keys


@pytest.mark.parametrize("world_size", [1, 2])
def test_steps_count_one_pass_of_the_pool_or_of_the_pairs(data, world_size):
    p = maker(data, world_size=world_size)
    g_ret, g_dist = 3 * world_size, 4 * world_size
    # the pair sampler gives round(m / g) batches (halves up) per traversal of m anchors
    pairs = sum(int(np.floor(len(naive_anchors(t.ids, WINDOW)) / g_ret + 0.5)) for t in data.traversals)
    assert p.steps(retrieval=True, distill=False) == pairs
    assert p.steps(retrieval=True, distill=True) == p.steps(retrieval=False, distill=True) == len(data) // g_dist
    for retrieval, distill in ((True, False), (True, True), (False, True)):
        plan = p.plan(0, 0, retrieval, distill)
        assert len(plan) == p.steps(retrieval, distill)
        assert (plan.retrieval is None) != retrieval and (plan.distill is None) != distill
    capped = maker(data, world_size=world_size, steps_per_epoch=2)
    assert capped.steps(True, False) == capped.steps(False, True) == len(capped.plan(0, 0, True, True)) == 2


def test_retrieval_pairs_are_within_the_window_of_one_traversal(data):
    p = maker(data, batch_ret=4, batch_dist=2)
    plan = p.plan(0, 3, retrieval=True, distill=True)
    keys = data.keys
    # a distillation epoch is longer than one pass of the pairs: later passes must hold too
    assert len(plan.retrieval) > len(p.sampler)
    for batch in plan.retrieval:
        a, b = np.asarray(batch).T
        assert len(batch) == 4 and len(set(a.tolist())) == 4
        assert len(set(keys.traversal[a].tolist() + keys.traversal[b].tolist())) == 1
        assert np.all(a != b) and np.all(np.abs(keys.ids[a] - keys.ids[b]) <= WINDOW)


def test_two_ranks_get_disjoint_shares_of_the_same_steps(data):
    ranks = [maker(data, batch_ret=2, batch_dist=3, world_size=2, rank=r) for r in (0, 1)]
    plans = [r.plan(1, 2, retrieval=True, distill=True) for r in ranks]
    assert len(plans[0]) == len(plans[1]) == len(data) // 6
    # a single rank with the global batch draws the same pairs: the ranks split its batches
    whole = maker(data, batch_ret=4, batch_dist=3)
    whole.sampler.set_epoch((1 * 100_003 + 2) * 1_000)
    assert len(plans[0]) <= len(whole.sampler)
    for r0, r1, joint in zip(plans[0].retrieval, plans[1].retrieval, whole.sampler):
        assert r0 + r1 == joint
    for r0, r1 in zip(plans[0].retrieval, plans[1].retrieval):
        assert not {a for a, _ in r0} & {a for a, _ in r1}
        assert len(set(data.keys.traversal[np.asarray(r0 + r1).ravel()].tolist())) == 1
    # one epoch of distillation is one pass: no frame twice, on either rank
    drawn = np.concatenate([d for plan in plans for d in plan.distill])
    assert all(len(d) == 3 for plan in plans for d in plan.distill)
    assert len(np.unique(drawn)) == len(drawn) == len(plans[0]) * 6
    assert plans[0].step_seed(0) != plans[1].step_seed(0)


def test_clip_pools_respect_length_stride_and_spacing(data):
    clip_len, stride, spacing = 3, 2, 4
    pool = distill_pool(data, True, clip_len, stride, spacing)
    want = [off + np.asarray(c) for t, off in zip(data.traversals, data.offsets) for c in naive_clips(len(t), clip_len, stride, spacing)]
    np.testing.assert_array_equal(pool, want)
    assert np.all(data.keys.traversal[pool] == data.keys.traversal[pool[:, :1]])
    assert np.all(np.diff(data.keys.ids[pool], axis=1) == stride)
    np.testing.assert_array_equal(distill_pool(data, False, clip_len, stride, spacing), np.arange(len(data)))
    plan = maker(data, clips=True, clip_len=clip_len, clip_stride=stride, clip_spacing=spacing, batch_dist=2).plan(0, 0, False, True)
    rows = {tuple(r) for r in pool.tolist()}
    for step in plan.distill:
        assert step.shape == (2, clip_len) and {tuple(r) for r in step.tolist()} <= rows and len({tuple(r) for r in step.tolist()}) == 2


def timed(name, timestamps, positions=None, clock=True):
    n = len(timestamps)
    return Traversal(name, tuple(Path(f"{name}/{i:05d}.jpg") for i in range(n)), np.asarray(timestamps, dtype=float), positions, clock=clock)


def naive_stride(steps, target):
    """The k >= 1 whose k mean steps come nearest to ``target``, tried one k at a time."""
    mean = sum(steps) / len(steps)
    return min(range(1, len(steps) + 2), key=lambda k: abs(k * mean - target))


def walk(speeds):
    """Positions along x after each per-frame distance in ``speeds``, from 0."""
    return np.stack([np.concatenate([[0.0], np.cumsum(speeds)]), np.zeros(len(speeds) + 1)], axis=1)


def test_clip_strides_in_seconds_and_metres_follow_each_traversal_s_mean_step():
    rng = np.random.default_rng(0)
    fast = timed("fast", np.arange(300) / 16 + rng.uniform(0, 0.004, 300), walk(np.r_[np.full(150, 0.6), np.zeros(40), np.full(109, 0.9)]))
    slow = timed("slow", np.arange(40) * 1.02, walk(np.full(39, 9.0)))
    # St Lucia's one-second clock: three frames a second tie, the mean step is still a third of a second
    coarse = timed("coarse", np.arange(61) // 3, walk(np.full(60, 5.0)))
    traversals = [fast, slow, coarse]
    for seconds in (2.0, 0.5):
        want = [naive_stride(np.diff(t.timestamps).tolist(), seconds) for t in traversals]
        assert clip_strides(traversals, 1, seconds=seconds) == want
    assert clip_strides(traversals, 1, seconds=2.0) == [32, 2, 6]
    for metres in (15.0, 4.0):
        want = [naive_stride([float(np.hypot(*(b - a))) for a, b in zip(t.positions[:-1], t.positions[1:])], metres) for t in traversals]
        assert clip_strides(traversals, 1, metres=metres) == want
    assert clip_strides(traversals, 1, metres=15.0) == [24, 2, 3]
    assert clip_strides(traversals, 4) == [4, 4, 4]  # off: the frame stride of every traversal
    # the pool takes each traversal's own stride: its clips span about 2 s in each
    data = TrainFrames(traversals)
    strides = clip_strides(traversals, 1, seconds=2.0)
    pool = distill_pool(data, True, 4, strides, 5)
    want = [off + np.asarray(c) for t, off, k in zip(traversals, data.offsets, strides) for c in naive_clips(len(t), 4, k, 5)]
    np.testing.assert_array_equal(pool, want)
    gaps = np.diff(np.concatenate([t.timestamps for t in traversals])[pool], axis=1)
    assert np.all(np.abs(gaps[data.keys.traversal[pool[:, 0]] < 2] - 2.0) < 0.1)
    np.testing.assert_array_equal(distill_pool(data, True, 4, 3, 5), distill_pool(data, True, 4, [3, 3, 3], 5))


def test_clip_strides_name_the_traversal_and_key_that_cannot_give_them():
    walked = walk(np.full(9, 2.0))
    cases = [
        (
            timed("gp", np.arange(10), walked, clock=False),
            dict(seconds=2.0),
            "video.clip_stride_s=2: traversal 'gp' has no timestamps (its frames are ordered by natural sort)",
        ),
        (timed("blind", np.arange(10)), dict(metres=15.0), "video.clip_stride_m=15: traversal 'blind' has no positions"),
        (timed("parked", np.arange(10), np.zeros((10, 2))), dict(metres=15.0), "video.clip_stride_m=15: the train block of traversal 'parked' never moves"),
        (timed("frozen", np.zeros(10), walked), dict(seconds=2.0), "video.clip_stride_s=2: the train block of traversal 'frozen' spans no time"),
    ]
    for t, kw, message in cases:
        with pytest.raises(ConfigError) as err:
            clip_strides([timed("ok", np.arange(10), walked), t], 1, **kw)
        assert message in str(err.value) and "\n" not in str(err.value)
    # a one-frame block has no step to measure and forms no clip
    assert clip_strides([timed("one", [5.0], walked[:1])], 1, seconds=2.0) == [1]


def test_traversals_too_short_for_a_clip_give_none(data):
    # span of (5 - 1) * 3 = 12 frames: only the 18- and 14-frame blocks hold such a clip
    pool = distill_pool(data, True, 5, 3, 1)
    assert set(data.keys.traversal[pool[:, 0]].tolist()) == {0, 1} and len(pool) == (18 - 12) + (14 - 12)
    assert distill_pool(data, True, 20, 1, 1).shape == (0, 20)
    with pytest.raises(ConfigError, match="train.batch_dist: 1 20-frame clips per step, only 0 in the train blocks"):
        maker(data, clips=True, clip_len=20, batch_dist=1)


@pytest.mark.parametrize("world_size", [1, 2])
@pytest.mark.parametrize("clips", [False, True])
def test_largest_batches_are_what_the_plan_maker_accepts(data, world_size, clips):
    shape = dict(pos_window=WINDOW, clips=clips, clip_len=3, clip_stride=2, clip_spacing=3)
    ret, dist = largest_batches(data, world_size=world_size, **shape)
    assert ret == min(len(naive_anchors(t.ids, WINDOW)) for t in data.traversals) // world_size
    assert dist == len(distill_pool(data, clips, 3, 2, 3)) // world_size > 0
    for rank in range(world_size):
        p = maker(data, batch_ret=ret, batch_dist=dist, world_size=world_size, rank=rank, **shape)
        assert len(p.plan(0, 0, True, True)) == 1
    with pytest.raises(ConfigError, match=r"train\.batch_ret/\S*pos_window: traversal 'night' is too short"):
        maker(data, batch_ret=ret + 1, batch_dist=dist, world_size=world_size, **shape)
    pool = len(distill_pool(data, clips, 3, 2, 3))
    with pytest.raises(ConfigError, match=f"train.batch_dist: {(dist + 1) * world_size} .* only {pool} in the train blocks"):
        maker(data, batch_ret=ret, batch_dist=dist + 1, world_size=world_size, **shape)


def test_without_retrieval_no_pair_sampler_limits_the_batch(data):
    p = maker(data, batch_ret=100, retrieval=False)
    assert p.sampler is None
    plan = p.plan(0, 0, retrieval=False, distill=True)
    assert plan.retrieval is None and len(plan) == len(data) // 4
