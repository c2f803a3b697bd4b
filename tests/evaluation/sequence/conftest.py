"""Hand-made similarity matrices of drives along a map, and the naive contrast every test checks against."""

import numpy as np

from adapt.evaluation.sequence import FLAT

MAP = 60  # map frames of the hand-made routes


def naive_contrast(row, window):
    """Each value minus its window's mean over its window's spread, one map frame at a time."""
    n = len(row)
    w = n if window == 0 else min(window, n)  # 0: the whole row
    out = np.zeros(n)
    for j in range(n):
        start = min(max(j - w // 2, 0), n - w)
        local = row[start : start + w]
        mean = sum(local) / w
        spread = (sum((x - mean) ** 2 for x in local) / w) ** 0.5
        out[j] = (row[j] - mean) / spread if spread > FLAT else 0.0
    return out


def drive(path, n=MAP, seed=0):
    """(len(path), n) similarities of a drive that sees map frame path[t] at query t (None: off
    the route). Noise in [-0.3, 0.3], 0.9 at the true frame and a look-alike at 0.95 in every
    row, so that single-frame matching is wrong on every frame. The look-alikes stay 15 frames
    from the true frame and 8 from the map ends, where a drive is scored by fewer queries."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(-0.3, 0.3, (len(path), n))
    for t, j in enumerate(path):
        s[t, rng.choice([d for d in range(8, n - 8) if j is None or abs(d - j) >= 15])] = 0.95
        if j is not None:
            s[t, j] = 0.9
    return s


def wrong_frames(scores, path):
    """The queries on the route whose best-scoring map frame is not the true one."""
    best = scores.argmax(axis=1)
    return [t for t, j in enumerate(path) if j is not None and best[t] != j]
