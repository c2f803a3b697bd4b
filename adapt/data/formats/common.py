"""Pieces shared by the dataset readers."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from adapt.data.correspondence import Correspondence, GroundTruth, IndexWindow, Radius
from adapt.errors import ConfigError, DataError
from adapt.utils.io import first_line, load_object_npy

log = logging.getLogger(__name__)


def read_csv_table(path: Path, columns: tuple[str, ...]) -> pd.DataFrame:
    """A CSV with at least ``columns`` and one row, or a DataError naming the file: empty, not
    UTF-8, malformed or short of a column."""
    try:
        table = pd.read_csv(path, encoding="utf-8")
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: empty file (expected a header {','.join(columns)} and one row per frame)") from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as e:
        raise DataError(f"{path}: malformed CSV ({first_line(e)})") from None
    missing = set(columns) - set(table.columns)
    if missing:
        raise DataError(f"{path}: missing columns {', '.join(sorted(missing))}")
    if table.empty:
        raise DataError(f"{path}: no rows")
    return table


def numeric_column(table: pd.DataFrame, column: str, path: Path) -> np.ndarray:
    """``table[column]`` as finite float64, or a DataError naming the first bad row: a NaN
    position matches no place and would turn Recall@K into nan."""
    values = pd.to_numeric(table[column], errors="coerce").to_numpy(np.float64)
    bad = np.flatnonzero(~np.isfinite(values))
    if len(bad):
        raise DataError(
            f"{path}: column '{column}' is not a finite number in {len(bad)} of {len(values)} rows (first: row {bad[0] + 1}, {table[column].iloc[bad[0]]!r})"
        )
    return values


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
    if (isinstance(raw, np.ndarray) and raw.ndim == 0) or not isinstance(raw, (np.ndarray, list, tuple)):
        raise DataError(f"{path}: expected rows of (query index, [database indices]), got a single {type(raw).__name__}")
    if len(raw) == 0:
        raise DataError(f"{path}: no ground-truth rows")
    rows: list[np.ndarray] = [np.empty(0, dtype=np.int64) for _ in range(n_query)]
    seen: set[int] = set()
    total = past_end = 0
    for entry in raw:
        if np.ndim(entry) == 0 or len(entry) != 2 or np.ndim(entry[0]) != 0:
            raise DataError(f"{path}: expected rows of (query index, [database indices]), got {entry!r}")
        try:
            q, dbs = int(entry[0]), np.asarray(list(np.ravel(entry[1])), dtype=np.int64)
        except OverflowError:
            raise DataError(f"{path}: an index of the row for query {entry[0]} does not fit in 64 bits") from None
        if not 0 <= q < n_query:
            raise DataError(f"{path}: query index {q} outside the query traversal (0..{n_query - 1})")
        if q in seen:
            raise DataError(f"{path}: query index {q} has more than one row")
        seen.add(q)
        if (dbs < 0).any():
            raise DataError(f"{path}: negative database index for query {q}")
        total += len(dbs)
        past_end += int((dbs >= n_db).sum())
        rows[q] = np.unique(dbs[dbs < n_db])
    if total and past_end > total // 2:
        raise DataError(f"{path}: {past_end} of {total} database indices point past the database ({n_db} frames); wrong ground truth for this folder?")
    if past_end:
        log.warning("%s: dropped %d database indices past the end (%d frames)", path, past_end, n_db)
    return rows
