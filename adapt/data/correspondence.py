"""How frames of two traversals of one route correspond: the ground truth of place recognition.

All three rules answer the same question for (possibly split) traversals: for each query frame,
which database frames show the same place. They work on the original frame ids that
``Traversal.subset`` keeps, so a test block is matched against the full ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from adapt.errors import DataError

if TYPE_CHECKING:
    from adapt.data.traversal import Route, Traversal


class Correspondence(Protocol):
    def check(self, route: Route) -> None: ...

    def positives(self, query: Traversal, database: Traversal) -> list[np.ndarray]: ...


def _local(db_ids: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Positions in ``db_ids`` (sorted or not) of the original ids in ``wanted`` that are present."""
    order = np.argsort(db_ids, kind="stable")
    sorted_ids = db_ids[order]
    at = np.searchsorted(sorted_ids, wanted)
    at = np.clip(at, 0, len(sorted_ids) - 1)
    hit = sorted_ids[at] == wanted
    return np.sort(order[at[hit]])


@dataclass(frozen=True)
class IndexWindow:
    """Frame i of one traversal and frame j of another show the same place when |i - j| <= k
    (Gardens Point, and any set of traversals recorded at the same places)."""

    k: int

    def check(self, route: Route) -> None:
        lengths = {name: len(t) for name, t in route.traversals.items()}
        if len(set(lengths.values())) > 1:
            listed = ", ".join(f"{n} {v}" for n, v in lengths.items())
            raise DataError(f"route '{route.name}': index correspondence needs traversals of equal length, got {listed}")

    def positives(self, query: Traversal, database: Traversal) -> list[np.ndarray]:
        d = np.abs(query.ids[:, None] - database.ids[None, :])
        return [np.flatnonzero(row <= self.k) for row in d]


@dataclass(frozen=True)
class Radius:
    """Two frames show the same place when their positions are within ``metres``."""

    metres: float

    def check(self, route: Route) -> None:
        missing = [n for n, t in route.traversals.items() if t.positions is None]
        if missing:
            raise DataError(f"route '{route.name}': radius correspondence needs positions; none for {', '.join(missing)}")

    def positives(self, query: Traversal, database: Traversal) -> list[np.ndarray]:
        q, db = query.positions, database.positions
        out = []
        # chunked so a 10k x 100k route does not build one huge distance matrix
        for s in range(0, len(q), 1024):
            d2 = ((q[s : s + 1024, None, :] - db[None, :, :]) ** 2).sum(-1)
            out.extend(np.flatnonzero(row <= self.metres**2) for row in d2)
        return out


@dataclass(frozen=True)
class GroundTruth:
    """Explicit lists from the dataset: ``table[(query_name, db_name)][qid]`` is the array of
    database frame ids showing query frame ``qid`` (VPR-Bench ``ground_truth_new.npy``)."""

    table: dict[tuple[str, str], list[np.ndarray]]

    def check(self, route: Route) -> None:
        for (qn, dn), rows in self.table.items():
            for name in (qn, dn):
                if name not in route.traversals:
                    raise DataError(f"route '{route.name}': ground truth names unknown traversal '{name}'")
            if len(rows) != len(route.traversals[qn]):
                raise DataError(f"route '{route.name}': ground truth has {len(rows)} query rows, traversal '{qn}' has {len(route.traversals[qn])} frames")

    def positives(self, query: Traversal, database: Traversal) -> list[np.ndarray]:
        key = (query.name, database.name)
        if key not in self.table:
            pairs = ", ".join(f"{q}->{d}" for q, d in self.table)
            raise DataError(f"no ground truth for queries '{query.name}' against '{database.name}'; have {pairs}")
        rows = self.table[key]
        return [_local(database.ids, np.asarray(rows[qid], dtype=np.int64)) for qid in query.ids]
