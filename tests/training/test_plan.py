"""Plans carry each retrieval pair's frame keys; every step's pairs are one traversal's."""

from pathlib import Path

import numpy as np
import pytest

from adapt.data.traversal import Traversal
from adapt.errors import ConfigError
from adapt.training.batches import StepBatches
from adapt.training.plan import PlanMaker, TrainFrames


def traversal(name, ids, positions=None):
    ids = np.asarray(ids)
    return Traversal(name, tuple(Path(f"{name}/{i}.jpg") for i in ids), ids.astype(float), positions, ids=ids)


def planner(data, **kw):
    args = dict(batch_ret=8, batch_dist=2, pos_window=2, clips=False, clip_len=3, clip_stride=1, clip_spacing=1, steps_per_epoch=0, seed=4)
    return PlanMaker(data, **{**args, **kw})


def test_step_batches_carry_each_pairs_traversal_id_and_position():
    gps = np.stack([np.arange(30.0) * 2, np.zeros(30)], 1)
    data = TrainFrames([traversal("a", range(100, 130), gps), traversal("b", range(5, 25)), traversal("c", range(0, 40))])
    plan = planner(data).plan(0, 1, retrieval=True, distill=False)
    batches = StepBatches(plan, data.frames, (8, 8), load_retrieval_images=False)
    assert len(batches) == 4 + 3 + 5  # round(m / 8) per traversal
    expected = [(t, int(i), None if t.positions is None else tuple(t.positions[n])) for t in data.traversals for n, i in enumerate(t.ids)]
    for s in range(len(batches)):
        out = batches[s]
        for side in ("anchor", "positive"):
            idx = out[f"{side}_idx"].numpy()
            assert [data.traversals[k] for k in out[f"{side}_traversal"].tolist()] == [expected[i][0] for i in idx]
            assert out[f"{side}_id"].tolist() == [expected[i][1] for i in idx]
            for row, i in zip(out[f"{side}_pos"].numpy(), idx):
                want = expected[i][2]
                assert np.isnan(row).all() if want is None else tuple(row) == want
        assert len(set(out["anchor_traversal"].tolist() + out["positive_traversal"].tolist())) == 1


def test_no_positions_no_position_keys():
    data = TrainFrames([traversal("a", range(20))])
    out = StepBatches(planner(data).plan(0, 0, True, False), data.frames, (8, 8), load_retrieval_images=False)[0]
    assert "anchor_pos" not in out and out["anchor_id"].shape == (8,)


def test_a_traversal_too_short_for_a_batch_is_a_config_error():
    data = TrainFrames([traversal("day", range(120)), traversal("night", range(40))])
    with pytest.raises(ConfigError, match="train.batch_ret/infonce.pos_window: traversal 'night' is too short for a batch of 64"):
        planner(data, batch_ret=64, pos_window=3)
    assert planner(TrainFrames([traversal("day", range(120))]), batch_ret=64, pos_window=3).steps(True, False) == 2


def has_a_negative(ids, k):
    """Naive: some frame of the block lies more than k ids from another, so InfoNCE has a negative."""
    return any(abs(a - b) > k for a in ids for b in ids)


def test_a_pos_window_that_spans_a_train_block_is_refused_naming_the_numbers():
    # a gap (frames a guard dropped) counts as the time it is: the block spans ids 0..12
    short = traversal("night", [0, 1, 2, 3, 7, 8, 9, 12])
    data = TrainFrames([traversal("day", range(120)), short])
    for k in range(1, 16):
        if has_a_negative(short.ids, k):
            assert planner(data, batch_ret=2, pos_window=k).steps(True, False) > 0
            continue
        with pytest.raises(ConfigError) as e:
            planner(data, batch_ret=2, pos_window=k)
        assert str(e.value) == (
            f"infonce.pos_window={k}: the train block of traversal 'night' spans 12 frame ids (0..12), so every frame of it is "
            "a positive of every other and InfoNCE has no negative; set it below 12 or train on longer blocks"
        )
    # distillation alone pairs no frames: any window is fine
    assert planner(data, batch_ret=2, pos_window=50, retrieval=False).steps(False, True) > 0


def has_a_metric_negative(t, k, radius):
    """Naive: a pair of the block more than k ids apart and not within ``radius`` metres."""
    for a in range(len(t)):
        for b in range(len(t)):
            if abs(int(t.ids[a]) - int(t.ids[b])) > k and not np.hypot(*(t.positions[a] - t.positions[b])) <= radius:
                return True
    return False


def test_a_mask_radius_that_covers_a_train_block_is_refused_naming_the_numbers():
    # 9 frames 1.5 m apart: the block spans 12 m; a NaN position is never masked by the radius
    gps = np.stack([np.arange(9) * 1.5, np.zeros(9)], 1)
    short = traversal("night", range(9), gps)
    long = traversal("day", range(120), np.stack([np.arange(120.0), np.zeros(120)], 1))
    for radius in (0.0, 5.0, 11.9, 12.0, 30.0):
        for k in (1, 3):
            data = TrainFrames([long, short])
            if radius == 0 or has_a_metric_negative(short, k, radius):
                assert planner(data, batch_ret=2, pos_window=k, mask_radius_m=radius).steps(True, False) > 0
                continue
            with pytest.raises(ConfigError) as e:
                planner(data, batch_ret=2, pos_window=k, mask_radius_m=radius)
            assert str(e.value) == (
                f"infonce.mask_radius_m: {radius:g} m (-1 takes data.radius_m) covers the train block of traversal 'night', whose "
                "positions span 12 m, so every frame of it is masked from every other and InfoNCE has no negative; "
                "set infonce.mask_radius_m below 12 (0 masks by frame ids only) or train on longer blocks"
            )
    holes = gps.copy()
    holes[4] = np.nan
    assert has_a_metric_negative(traversal("night", range(9), holes), 1, 30.0)
    assert planner(TrainFrames([long, traversal("night", range(9), holes)]), batch_ret=2, pos_window=1, mask_radius_m=30.0).steps(True, False) > 0
    # scanned in chunks, the answer is the same
    from adapt.training.plan import check_mask_radius

    with pytest.raises(ConfigError):
        check_mask_radius([short], 1, 12.0, chunk=2)
    check_mask_radius([short], 1, 11.9, chunk=2)
