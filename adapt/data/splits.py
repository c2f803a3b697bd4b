"""Contiguous temporal blocks per traversal, as in the paper: the first 60 % of a traversal
trains, the next 20 % validates, the last 20 % tests. A guard gap of at least the positive
window is dropped before each later block, so no two frames within the window fall into two
different blocks and adaptation never sees a near-duplicate of a test frame."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from adapt.errors import ConfigError

SPLITS = ("train", "val", "test")


def split_blocks(n: int, fractions: Sequence[float], guard: int) -> dict[str, np.ndarray]:
    """Frame indices of each block of an n-frame traversal, plus ``all``."""
    if len(fractions) != 3 or any(f < 0 for f in fractions) or abs(sum(fractions) - 1.0) > 1e-6:
        raise ConfigError(f"data.splits: expected three non-negative fractions summing to 1, got {list(fractions)}")
    if guard < 0:
        raise ConfigError(f"data.guard: must be >= 0, got {guard}")
    bounds = np.rint(np.cumsum([0.0, *fractions]) * n).astype(int)
    bounds[-1] = n
    blocks = {}
    for i, name in enumerate(SPLITS):
        start = bounds[i] + (guard if i > 0 else 0)
        blocks[name] = np.arange(min(start, bounds[i + 1]), bounds[i + 1])
    blocks["all"] = np.arange(n)
    return blocks
