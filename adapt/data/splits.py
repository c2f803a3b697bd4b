"""Contiguous blocks per traversal, as in the paper: the first 60 % of a traversal trains, the
next 20 % validates, the last 20 % tests (``data.splits``). Two rules keep the blocks honest.

Where the blocks are cut. A traversal with positions is cut by the fraction of the distance
travelled along it (arc length), one without by the fraction of its frames. Two passes of a
route at different speeds hold different numbers of frames per metre, so frame fractions would
end the database's train block and the query's at different places, and test queries near the
boundary would lose their true matches to the other traversal's val block. Arc-length fractions
cut both passes at the same places along the route. Traversals without positions are matched by
index (frame i of one is place i of the other, e.g. Gardens Point), so there frame fractions
already cut at the same places.

What is dropped between blocks (the guard). Before each block after the first, ``guard`` frames
are dropped so no +-window positive pair straddles two blocks. With positions, a later block
also drops every frame within ``guard_m`` metres of a frame kept in an earlier block: the
actual distance, not the distance travelled, so a robot that stands still at a boundary or
loops back to an earlier stretch cannot put a test place within the match radius of a frame
that adaptation trained on. ``guard_m`` should be at least the match radius (``select_blocks``
makes ``data.radius_m`` the default). Later blocks may then have holes where the route revisits
earlier places; the train block, always first, stays contiguous for the +-k positives and clips.

Across traversals (``route_blocks``). Adaptation trains on the train blocks of every traversal,
and a test query is matched against another traversal, so the guard within one traversal is
not enough: a query pass that starts 40 m before the database puts its test block's first
frames within the match radius of the database's train frames, and a loop route brings every
pass's test block back near every pass's train block. So the val and test blocks of a traversal
also drop every frame within ``guard_m`` metres of a train frame of any traversal whose
positions lie in the same metric frame (a route's recordings with odometry each start their
own). The train blocks are never cut by it: they are what the traversals are trained on, and
what they are is fixed before any val or test frame is dropped.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from adapt.data.traversal import Traversal
from adapt.errors import ConfigError

SPLITS = ("train", "val", "test")
_PAIRS_PER_CHUNK = 4_000_000  # distance-matrix entries computed at once (~64 MB)


def arc_length(positions: np.ndarray) -> np.ndarray:
    """(N,) metres travelled from the first frame to each frame."""
    steps = np.hypot(*np.diff(np.asarray(positions, dtype=np.float64), axis=0).T)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _bounds(n: int, fractions: Sequence[float], positions: np.ndarray | None) -> np.ndarray:
    """Start of each block and the end of the last: by frame count, or by arc length."""
    cum = np.cumsum([0.0, *fractions])
    s = None if positions is None else arc_length(positions)
    if s is None or s[-1] == 0:  # a traversal that never moves has no distance to share out
        bounds = np.rint(cum * n).astype(int)
    else:
        bounds = np.searchsorted(s, cum * s[-1] - 1e-9, side="left")
    # a block that ends where the traversal ends takes its last frame: with splits [1, 0, 0]
    # the train block is every frame, not all but the frame at the full arc length
    bounds[np.isclose(cum, cum[-1])] = n
    bounds[0] = 0
    return bounds


def _farther_than(points: np.ndarray, others: np.ndarray, metres: float) -> np.ndarray:
    """Mask of ``points`` whose distance to every one of ``others`` exceeds ``metres``."""
    out = np.empty(len(points), dtype=bool)
    rows = max(1, _PAIRS_PER_CHUNK // max(1, len(others)))
    for s in range(0, len(points), rows):
        d2 = ((points[s : s + rows, None, :] - others[None, :, :]) ** 2).sum(-1)
        out[s : s + rows] = d2.min(axis=1) > metres**2
    return out


def split_blocks(n: int, fractions: Sequence[float], guard: int, positions: np.ndarray | None = None, guard_m: float = 0.0) -> dict[str, np.ndarray]:
    """Frame indices of each block of an n-frame traversal, plus ``all``; ``positions`` (N, 2)
    metres switch to arc-length cuts and the ``guard_m`` metric guard (module docstring)."""
    if len(fractions) != 3 or any(f < 0 for f in fractions) or abs(sum(fractions) - 1.0) > 1e-6:
        raise ConfigError(f"data.splits: expected three non-negative fractions summing to 1, got {list(fractions)}")
    if guard < 0:
        raise ConfigError(f"data.guard: must be >= 0, got {guard}")
    if guard_m < 0:
        raise ConfigError(f"data.guard_m: must be >= 0, got {guard_m}")
    if positions is not None and len(positions) != n:
        raise ConfigError(f"split_blocks: {len(positions)} positions for {n} frames")
    bounds = _bounds(n, fractions, positions)
    blocks, earlier = {}, np.empty(0, dtype=np.int64)
    for i, name in enumerate(SPLITS):
        start = bounds[i] + (guard if i > 0 else 0)
        block = np.arange(min(start, bounds[i + 1]), bounds[i + 1])
        if positions is not None and guard_m > 0 and len(earlier) and len(block):
            block = block[_farther_than(positions[block], positions[earlier], guard_m)]
        blocks[name] = block
        earlier = np.concatenate([earlier, block])
    blocks["all"] = np.arange(n)
    return blocks


def select_blocks(
    n: int,
    fractions: Sequence[float],
    guard: int,
    positions: np.ndarray | None,
    guard_m: float,
    window: int,
    radius_m: float,
) -> dict[str, np.ndarray]:
    """``split_blocks`` with the -1 defaults of ``data.guard`` and ``data.guard_m`` resolved:
    a guard of -1 is the +-``window`` of the positive pairs, a guard_m of -1 the match radius
    ``radius_m`` where the traversal has positions (without them there is no metric guard)."""
    if guard == -1:
        guard = window
    if guard_m == -1:
        guard_m = radius_m if positions is not None else 0.0
    return split_blocks(n, fractions, guard, positions, guard_m)


def route_blocks(
    traversals: Mapping[str, Traversal],
    fractions: Sequence[float],
    guard: int,
    guard_m: float,
    window: int,
    radius_m: float,
    frames: Mapping[str, str] | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """``select_blocks`` of every traversal, whose val and test blocks then also drop every
    frame within the resolved ``guard_m`` of a train frame of any traversal of the same metric
    frame (module docstring). ``frames`` names the metric frame of each traversal with
    positions; None puts them all in one, as one dataset's GPS or map frame does."""
    blocks = {name: select_blocks(len(t), fractions, guard, t.positions, guard_m, window, radius_m) for name, t in traversals.items()}
    metres = radius_m if guard_m == -1 else guard_m
    located = {name: t for name, t in traversals.items() if t.positions is not None}
    if metres <= 0 or not located:
        return blocks
    frame_of = frames or dict.fromkeys(located, "")
    for frame in dict.fromkeys(frame_of[name] for name in located):
        members = [name for name in located if frame_of[name] == frame]
        trained = np.concatenate([located[name].positions[blocks[name]["train"]] for name in members])
        if not len(trained):
            continue
        for name in members:
            positions = located[name].positions
            for split in ("val", "test"):
                block = blocks[name][split]
                if len(block):
                    blocks[name][split] = block[_farther_than(positions[block], trained, metres)]
    return blocks
