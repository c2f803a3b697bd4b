"""What a reader read, for ``adapt data show``: per traversal its frames, how they were put in
temporal order, the time and distance steps between them and its split blocks; per (query,
database) pair the share of queries with a true match, over whole traversals and over the test
blocks that evaluation uses. Plain data; the command line formats it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from adapt.data.correspondence import GroundTruth, IndexWindow, Radius
from adapt.data.splits import SPLITS
from adapt.data.traversal import Route, Traversal, frame_text


@dataclass(frozen=True)
class Block:
    frames: int
    first: int | None  # frame index of the block's first and last frames (None when empty)
    last: int | None


@dataclass(frozen=True)
class TraversalSummary:
    name: str
    frames: int
    first: str  # file names of the first and last frames
    last: str
    order: str  # how the reader decided the temporal order
    time_unit: str  # "s" when the traversal has a clock, else "frames"
    time_step: tuple[float, float]  # (median, max) between consecutive frames
    distance_step: tuple[float, float] | None  # (median, max) metres; None without positions
    blocks: dict[str, Block]  # train, val, test
    guard_dropped: int  # frames in no block


@dataclass(frozen=True)
class PairSummary:
    query: str
    database: str
    rule: str  # the correspondence that decides true matches
    covered: int  # queries with at least one true match in the whole database
    queries: int
    test_covered: int  # test-block queries with a true match in the database's test block
    test_queries: int

    @property
    def coverage(self) -> float:
        return self.covered / self.queries if self.queries else 0.0

    @property
    def test_coverage(self) -> float:
        return self.test_covered / self.test_queries if self.test_queries else 0.0


def _steps(values: np.ndarray) -> tuple[float, float]:
    return (float(np.median(values)), float(values.max())) if len(values) else (0.0, 0.0)


def traversal_summary(t: Traversal, blocks: Mapping[str, np.ndarray]) -> TraversalSummary:
    distance = None
    if t.positions is not None:
        distance = _steps(np.hypot(*np.diff(t.positions, axis=0).T))
    kept = {}
    for k in SPLITS:
        b = blocks[k]
        kept[k] = Block(len(b), int(t.ids[b[0]]) if len(b) else None, int(t.ids[b[-1]]) if len(b) else None)
    return TraversalSummary(
        name=t.name,
        frames=len(t),
        first=frame_text(t.frames[0].name),
        last=frame_text(t.frames[-1].name),
        order=t.order,
        time_unit="s" if t.clock else "frames",
        time_step=_steps(np.diff(t.timestamps)),
        distance_step=distance,
        blocks=kept,
        guard_dropped=len(t) - sum(b.frames for b in kept.values()),
    )


def rule_of(route: Route, query: str, database: str) -> str:
    c = route.correspondence
    if isinstance(c, IndexWindow):
        return f"index +-{c.k} frames"
    if isinstance(c, Radius):
        return f"within {c.metres:g} m"
    if isinstance(c, GroundTruth):
        return "the dataset's ground-truth lists"
    per_pair = getattr(c, "rule", None)  # routes decide per pair (adapt.data.formats.route.PairRule)
    return f"{per_pair(query, database) or 'none'} (per pair)" if per_pair else type(c).__name__


def _covered(route: Route, query: Traversal, database: Traversal) -> int:
    return sum(len(p) > 0 for p in route.positives(query, database))


def summarize(
    route: Route, blocks: Mapping[str, Mapping[str, np.ndarray]], database: str, queries: Sequence[str]
) -> tuple[list[TraversalSummary], list[PairSummary]]:
    """Every traversal of ``route`` with its ``blocks`` (frame indices per split, as from
    ``adapt.commands.build.split_route``), and each query traversal against ``database``."""
    traversals = [traversal_summary(t, blocks[name]) for name, t in route.traversals.items()]
    db = route.traversal(database)
    db_test = db.subset(blocks[database]["test"])
    pairs = []
    for name in queries:
        q = route.traversal(name)
        q_test = q.subset(blocks[name]["test"])
        pairs.append(
            PairSummary(
                query=name,
                database=database,
                rule=rule_of(route, name, database),
                covered=_covered(route, q, db),
                queries=len(q),
                test_covered=_covered(route, q_test, db_test) if len(db_test) else 0,
                test_queries=len(q_test),
            )
        )
    return traversals, pairs
