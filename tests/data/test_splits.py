from pathlib import Path

import numpy as np
import pytest

from adapt.commands.build import build_route, cut_blocks, split_route
from adapt.config import load_config
from adapt.data.formats.route import PairRule
from adapt.data.splits import route_blocks, select_blocks, split_blocks
from adapt.data.traversal import Route, Traversal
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
    route = build_route(d)
    assert cut_blocks(route, d, ["night"], "test")[0].ids.tolist() == list(range(first_test_id, 30))
    assert cut_blocks(route, d, ["night"], "train")[0].ids.tolist() == list(range(18))


# ----------------------------------------------------------------- the guard across traversals


def traversal(name: str, positions: np.ndarray) -> Traversal:
    return Traversal(name, tuple(Path(f"{name}/{i:05d}.jpg") for i in range(len(positions))), np.arange(len(positions), dtype=float), positions)


def naive_guarded(traversals: dict, per_traversal: dict, metres: float) -> dict:
    """Each traversal's own val and test blocks less every frame within ``metres`` of a train
    frame of any traversal, one pair of frames at a time."""
    trained = [t.positions[j] for name, t in traversals.items() for j in per_traversal[name]["train"]]
    out = {}
    for name, t in traversals.items():
        out[name] = {k: [i for i in per_traversal[name][k] if all(np.hypot(*(t.positions[i] - q)) > metres for q in trained)] for k in ("val", "test")}
    return out


def assert_route_guard(traversals: dict, fractions, metres: float) -> dict:
    """route_blocks against per-traversal split_blocks and the naive guard: train blocks
    unchanged, val and test exactly what the naive guard keeps; returns both splits."""
    own = {name: split_blocks(len(t), fractions, guard=3, positions=t.positions, guard_m=metres) for name, t in traversals.items()}
    got = route_blocks(traversals, fractions, guard=3, guard_m=metres, window=3, radius_m=RADIUS)
    want = naive_guarded(traversals, own, metres)
    for name in traversals:
        assert got[name]["train"].tolist() == own[name]["train"].tolist()
        assert got[name]["all"].tolist() == own[name]["all"].tolist()
        for k in ("val", "test"):
            assert got[name][k].tolist() == want[name][k], f"{name} {k}"
    return own, got


def leaks(traversals: dict, blocks: dict, split: str) -> dict[str, int]:
    """Per traversal, its ``split`` frames within RADIUS of a train frame of another traversal."""
    out = {}
    for name, t in traversals.items():
        others = [traversals[o].positions[blocks[o]["train"]] for o in traversals if o != name]
        out[name] = sum(naive_min_distance(t.positions[[i]], np.concatenate(others)) <= RADIUS for i in blocks[name][split])
    return out


def test_a_pass_that_starts_earlier_keeps_no_test_frame_near_the_others_train_frames():
    # a 300 m road at 1 m; 'early' starts 40 m before the others, so its cuts come 40 m
    # sooner: with a 30 m val block the others' train frames reach into its test block
    road = lambda start, lane: np.stack([np.arange(start, start + 300.0), np.full(300, lane)], axis=1)
    traversals = {"db": traversal("db", road(0.0, 0.0)), "q": traversal("q", road(0.0, 3.0)), "early": traversal("early", road(-40.0, 1.5))}
    own, got = assert_route_guard(traversals, (0.6, 0.1, 0.3), RADIUS)
    assert leaks(traversals, own, "test")["early"] > 5  # what the guard within one traversal let through
    assert leaks(traversals, own, "val")["early"] == len(own["early"]["val"]) > 0
    assert all(n == 0 for k in ("val", "test") for n in leaks(traversals, got, k).values())
    assert len(got["early"]["test"]) > 40 and len(got["early"]["val"]) == 0
    # the others start together: nothing of theirs is dropped that their own guard kept
    assert all(got[n][k].tolist() == own[n][k].tolist() for n in ("db", "q") for k in ("val", "test"))


def test_a_loop_keeps_no_test_frame_near_another_pass_s_train_start():
    # the loop ends on a stretch 15 m beside its first leg; 'late' starts recording 200 m along
    # it, so its test block at the loop's end lies beside the start, which only 'full' trained on
    loop = np.array([[0.0, 0.0], [400.0, 0.0], [400.0, 200.0], [0.0, 200.0], [0.0, 15.0], [150.0, 15.0]])
    length = float(np.hypot(*np.diff(loop, axis=0).T).sum())
    traversals = {
        "full": traversal("full", along(loop, np.arange(0.0, length, 2.0))),
        "late": traversal("late", along(loop, np.arange(200.0, length, 2.0)) + [0.0, 2.0]),
    }
    own, got = assert_route_guard(traversals, (0.6, 0.2, 0.2), RADIUS)
    late = traversals["late"].positions
    assert naive_min_distance(late[own["late"]["test"]], late[own["late"]["train"]]) > RADIUS  # its own guard sees nothing
    assert leaks(traversals, own, "test")["late"] > 50
    assert all(n == 0 for k in ("val", "test") for n in leaks(traversals, got, k).values())
    assert len(got["late"]["test"]) > 10


def test_the_guard_across_traversals_follows_guard_m_and_metric_frames():
    a = traversal("a", np.stack([np.arange(0.0, 200.0, 2.0), np.zeros(100)], axis=1))
    b = traversal("b", a.positions + [-40.0, 0.0])
    ts, fr = {"a": a, "b": b}, (0.6, 0.2, 0.2)
    own = {n: select_blocks(len(t), fr, -1, t.positions, -1, 3, RADIUS) for n, t in ts.items()}
    guarded = route_blocks(ts, fr, -1, -1, 3, RADIUS)  # -1: the match radius
    assert len(guarded["b"]["val"]) < len(own["b"]["val"])
    assert naive_min_distance(b.positions[guarded["b"]["val"]], a.positions[own["a"]["train"]]) > RADIUS
    # guard_m=0 turns it off; traversals in different metric frames never guard each other
    off = route_blocks(ts, fr, -1, 0.0, 3, RADIUS)
    apart = route_blocks(ts, fr, -1, -1, 3, RADIUS, frames={"a": "odometry:a", "b": "odometry:b"})
    for n in ts:
        assert off[n]["val"].tolist() == select_blocks(len(ts[n]), fr, -1, ts[n].positions, 0.0, 3, RADIUS)["val"].tolist()
        assert all(apart[n][k].tolist() == own[n][k].tolist() for k in ("train", "val", "test"))
    # a traversal without positions is neither guarded nor guards
    blind = traversal("c", a.positions)
    blind = Traversal("c", blind.frames, blind.timestamps, None)
    mixed = route_blocks({"b": b, "c": blind}, fr, -1, -1, 3, RADIUS)
    assert mixed["c"]["val"].tolist() == select_blocks(100, fr, -1, None, -1, 3, RADIUS)["val"].tolist()
    assert mixed["b"]["val"].tolist() == own["b"]["val"].tolist()


def test_split_route_reads_a_route_s_metric_frames():
    # two recordings of a route, the second 40 m behind: guarded when their GPS shares a UTM
    # zone, not when each has its own odometry frame (both start at 0, 0 of their own)
    a = traversal("a", np.stack([np.arange(0.0, 200.0, 2.0), np.zeros(100)], axis=1))
    b = traversal("b", a.positions + [-40.0, 0.0])
    d = load_config(None, []).data
    lengths, recordings = {"a": 100, "b": 100}, {"a": "a", "b": "b"}
    for frames, guarded in (({"a": "utm:56J", "b": "utm:56J"}, True), ({"a": "odometry:/x#odom", "b": "odometry:/y#odom"}, False)):
        route = Route("r", {"a": a, "b": b}, PairRule(3, RADIUS, frames, recordings, lengths))
        val = split_route(route, d)["b"]["val"]
        assert (len(val) < len(select_blocks(100, d.splits, d.guard, b.positions, d.guard_m, d.window, d.radius_m)["val"])) == guarded
    rule = PairRule(3, RADIUS, {"T.even": "odometry:/x#odom", "T.odd": "odometry:/x#odom", "u": ""}, {"T.even": "T", "T.odd": "T", "u": "u"}, {})
    assert rule.position_frame("T.even") == rule.position_frame("T.odd") != rule.position_frame("u")
    assert PairRule(3, RADIUS, {"g": "utm:56J"}, {"g": "g"}, {}).position_frame("g") == "utm:56J"


def test_a_pass_that_starts_earlier_loses_its_val_frames_near_the_others_train(generic_route):
    """night starts 40 m before day and day_offset: its val block (170-190 m) lies within
    25 m of their train frames (up to 170 m); its test block and every train block stay."""
    poses = generic_route / "night" / "poses.csv"
    rows = poses.read_text().splitlines()
    shifted = [rows[0]] + [",".join([f, t, f"{float(x) - 40:.3f}", *rest]) for f, t, x, *rest in (r.split(",") for r in rows[1:])]
    poses.write_text("\n".join(shifted) + "\n")
    d = load_config(None, [f"data.root={generic_route}"]).data
    route = build_route(d)
    night = route.traversal("night")
    own = select_blocks(30, d.splits, d.guard, night.positions, d.guard_m, d.window, d.radius_m)
    assert own["val"].tolist() == [21, 22, 23]
    val, test, train = (cut_blocks(route, d, ["night"], k)[0] for k in ("val", "test", "train"))
    assert len(val) == 0 and test.ids.tolist() == own["test"].tolist() and train.ids.tolist() == list(range(18))
    assert [t.ids.tolist() for t in cut_blocks(route, d, ["day", "day_offset"], "val")] == [[21, 22, 23]] * 2
