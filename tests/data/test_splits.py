import numpy as np
import pytest

from adapt.recipes.build import build_route, cut_block
from adapt.config import load_config
from adapt.data.splits import select_blocks, split_blocks
from adapt.errors import ConfigError


@pytest.mark.parametrize("n, fractions, window", [(300, (0.6, 0.2, 0.2), 3), (200, (0.6, 0.0, 0.4), 1), (57, (0.5, 0.25, 0.25), 5)])
def test_no_positive_pair_straddles_two_blocks(n, fractions, window):
    blocks = split_blocks(n, fractions, guard=window)
    label = np.full(n, -1)
    for b, name in enumerate(("train", "val", "test")):
        assert (label[blocks[name]] == -1).all(), "blocks overlap"
        label[blocks[name]] = b
    for i in range(n):
        for j in range(i + 1, min(n, i + window + 1)):
            if label[i] >= 0 and label[j] >= 0:
                assert label[i] == label[j], f"frames {i} and {j} within +-{window} in two blocks"
    assert all(np.all(np.diff(blocks[k]) == 1) for k in ("train", "val", "test") if len(blocks[k]) > 1)
    assert len(blocks["all"]) == n


def test_block_sizes_follow_fractions():
    blocks = split_blocks(100, (0.6, 0.2, 0.2), guard=2)
    assert blocks["train"].tolist() == list(range(60))
    assert blocks["val"].tolist() == list(range(62, 80))
    assert blocks["test"].tolist() == list(range(82, 100))


def test_bad_fractions():
    with pytest.raises(ConfigError, match="data.splits"):
        split_blocks(10, (0.5, 0.2, 0.2), guard=0)


HZ, RADIUS = 16.0, 25.0


def along(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s`` along the polyline ``path`` (naive walk, segment by segment)."""
    out = []
    for d in s:
        for a, b in zip(path[:-1], path[1:]):
            seg = float(np.hypot(*(b - a)))
            if d <= seg:
                out.append(a + (b - a) * d / seg)
                break
            d -= seg
        else:
            out.append(path[-1])
    return np.array(out)


# 1525 m: east 500 m, north 300 m, west, then south to 15 m from the first leg (a loop)
PATH = np.array([[0.0, 0.0], [500.0, 0.0], [500.0, 300.0], [60.0, 300.0], [60.0, 15.0]])


def drive(speeds_mps, offset=0.0) -> np.ndarray:
    """Positions at 16 Hz of a vehicle along PATH with the given per-second speeds."""
    per_frame = np.repeat(np.asarray(speeds_mps, dtype=float), int(HZ)) / HZ
    s = np.concatenate([[0.0], np.cumsum(per_frame)])
    length = float(np.hypot(*np.diff(PATH, axis=0).T).sum())
    return along(PATH, s[s <= length]) + [0.0, offset]


def naive_min_distance(a: np.ndarray, b: np.ndarray) -> float:
    return min(float(np.hypot(*(p - q))) for p in a[::4] for q in b) if len(a) and len(b) else np.inf


def test_no_test_place_within_the_radius_of_a_train_frame():
    # 10 m/s with a 20 s stop at 915 m, the 60 % point: a frame guard alone would keep the
    # standing frames in the val block; the loop brings the test stretch back near the start
    speeds = [10.0] * 91 + [5.0] + [0.0] * 20 + [10.0] * 70
    pos = drive(speeds)
    blocks = split_blocks(len(pos), (0.6, 0.2, 0.2), guard=3, positions=pos, guard_m=RADIUS)
    train, val, test = (pos[blocks[k]] for k in ("train", "val", "test"))
    assert len(train) and len(val) and len(test)
    for i in blocks["test"]:
        for j in blocks["train"]:
            assert np.hypot(*(pos[i] - pos[j])) > RADIUS, f"test frame {i} within {RADIUS} m of train frame {j}"
    assert naive_min_distance(val, train) > RADIUS and naive_min_distance(test, val) > RADIUS
    # the stop and the loop are what the metric guard is for: frame guards alone would leak
    frames_only = split_blocks(len(pos), (0.6, 0.2, 0.2), guard=3, positions=pos, guard_m=0.0)
    assert naive_min_distance(pos[frames_only["val"]], pos[frames_only["train"]]) < 1.0
    assert naive_min_distance(pos[frames_only["test"]], pos[frames_only["train"]]) <= RADIUS


def test_two_passes_at_different_speeds_keep_test_matches():
    slow = drive([6.0] * 250, offset=0.0)
    fast = drive([9.0] * 80 + [0.0] * 10 + [13.0] * 70, offset=2.0)  # another lane, another pace
    cut = {k: split_blocks(len(p), (0.6, 0.2, 0.2), guard=3, positions=p, guard_m=RADIUS) for k, p in (("db", slow), ("q", fast))}
    db_test, q_test = slow[cut["db"]["test"]], fast[cut["q"]["test"]]
    assert len(q_test) > 50
    for i, p in enumerate(q_test):
        assert min(np.hypot(*(p - d)) for d in db_test) <= RADIUS, f"test query {i} has no match in the test database"
    # cut by frame fractions instead, the faster pass's test block starts elsewhere on the route
    by_frames = {k: split_blocks(len(p), (0.6, 0.2, 0.2), guard=3) for k, p in (("db", slow), ("q", fast))}
    db_f, q_f = slow[by_frames["db"]["test"]], fast[by_frames["q"]["test"]]
    assert any(min(np.hypot(*(p - d)) for d in db_f) > RADIUS for p in q_f)


def test_arc_length_cut_of_an_even_route_equals_the_frame_cut():
    pos = np.stack([np.arange(100) * 2.0, np.zeros(100)], axis=1)
    by_arc = split_blocks(100, (0.6, 0.2, 0.2), guard=2, positions=pos, guard_m=0.0)
    by_frames = split_blocks(100, (0.6, 0.2, 0.2), guard=2)
    assert all(by_arc[k].tolist() == by_frames[k].tolist() for k in ("train", "val", "test"))


@pytest.mark.parametrize("fractions, train, val", [((1.0, 0.0, 0.0), 40, 0), ((0.5, 0.5, 0.0), 20, 18)])
def test_a_block_that_ends_the_traversal_keeps_its_last_frame(fractions, train, val):
    # arc-length cuts used to hand the frame at the full length to the next (empty) block
    pos = np.stack([np.arange(40) * 3.0, np.zeros(40)], axis=1)
    for positions in (pos, None):
        blocks = split_blocks(40, fractions, guard=2, positions=positions, guard_m=0.0)
        assert blocks["train"].tolist() == list(range(train))
        assert blocks["val"].tolist() == list(range(train + 2, 40))[:val]
        assert blocks["test"].tolist() == []


def test_select_blocks_resolves_the_sentinels():
    # 10 m spacing: the guard -1 is the window (3 frames), guard_m -1 the radius (25 m) only
    # where there are positions; explicit values pass through
    pos = np.stack([np.arange(100) * 10.0, np.zeros(100)], axis=1)
    fr = (0.6, 0.2, 0.2)
    assert select_blocks(100, fr, -1, None, -1, 3, 25.0)["val"][0] == 63
    assert select_blocks(100, fr, -1, pos, -1, 3, 25.0)["val"][0] == 63
    assert select_blocks(100, fr, 0, pos, -1, 3, 25.0)["val"][0] == 62  # the first frame > 25 m past train's 59
    assert select_blocks(100, fr, 0, pos, 0.0, 3, 25.0)["val"][0] == 60
    assert select_blocks(100, fr, 1, pos, 45.0, 3, 25.0)["val"][0] == 64
    assert select_blocks(100, fr, 0, None, -1, 3, 25.0)["val"][0] == 60


@pytest.mark.parametrize(
    "over, first_test_id",
    [([], 27), (["data.guard=0"], 26), (["data.guard=0", "data.guard_m=0"], 24), (["data.guard=0", "data.radius_m=5"], 24)],
)
def test_cut_block_resolves_the_guard_defaults(generic_route, over, first_test_id):
    """10 m spacing: the test block starts at frame 24, 10 m past val's last frame 23."""
    d = load_config(None, [f"data.root={generic_route}", *over]).data
    t = build_route(d).traversal("night")
    assert cut_block(t, d, "test").ids.tolist() == list(range(first_test_id, 30))
    assert cut_block(t, d, "train").ids.tolist() == list(range(18))
