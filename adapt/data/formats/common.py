"""Pieces shared by the dataset readers."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from adapt.data.correspondence import Correspondence, GroundTruth, IndexWindow, Radius
from adapt.errors import ConfigError, DataError
from adapt.utils.io import load_object_npy

log = logging.getLogger(__name__)


def require_dir(path: Path, what: str = "data.root") -> Path:
    path = Path(path)
    if not path.is_dir():
        raise DataError(f"{what}: folder not found: {path}")
    return path


def correspondence(match: str, window: int, radius_m: float, *, default: str, gt=None) -> Correspondence:
    """The rule ``match`` asks for; ``auto`` takes the dataset's natural ``default``."""
    rule = default if match == "auto" else match
    if rule == "index":
        return IndexWindow(window)
    if rule == "radius":
        return Radius(radius_m)
    if rule == "gt":
        if gt is None:
            raise ConfigError("data.match: 'gt' needs a dataset with ground-truth lists (e.g. the vprbench format)")
        return GroundTruth(gt)
    raise ConfigError(f"data.match: unknown rule '{match}'")


def read_vprbench_gt(path: Path, n_query: int, n_db: int) -> list[np.ndarray]:
    """VPR-Bench ``ground_truth_new.npy``: rows of (query index, [database indices]).

    Indices past the end of the database are dropped with a warning (the published Gardens
    Point file built for +-2 points at frames 200 and 201 of a 200-frame traversal); negative
    indices, query indices outside the query traversal, or a file that mostly points past the
    end are errors, since they mean the file belongs to another dataset.
    """
    raw = load_object_npy(path)
    rows: list[np.ndarray] = [np.empty(0, dtype=np.int64) for _ in range(n_query)]
    total = past_end = 0
    for entry in raw:
        if len(entry) != 2:
            raise DataError(f"{path}: expected rows of (query index, [database indices]), got {entry!r}")
        q, dbs = int(entry[0]), np.asarray(list(np.ravel(entry[1])), dtype=np.int64)
        if not 0 <= q < n_query:
            raise DataError(f"{path}: query index {q} outside the query traversal (0..{n_query - 1})")
        if (dbs < 0).any():
            raise DataError(f"{path}: negative database index for query {q}")
        total += len(dbs)
        past_end += int((dbs >= n_db).sum())
        rows[q] = np.unique(dbs[dbs < n_db])
    if total and past_end > total // 2:
        raise DataError(
            f"{path}: {past_end} of {total} database indices point past the database ({n_db} frames); "
            "wrong ground truth for this folder?"
        )
    if past_end:
        log.warning("%s: dropped %d database indices past the end (%d frames)", path, past_end, n_db)
    return rows
