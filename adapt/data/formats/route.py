"""A route's traversals as an ``adapt.data`` Route, for training (``data.format=route``) and
evaluation.

Which frames of two recordings show the same place is decided per pair, from what the pair
has: positions in one frame (GPS of the same UTM zone) match within ``radius_m``; otherwise
recordings of equal length match by index (+-window frames); otherwise the pair has no
ground truth, and Recall@K over it counts no query. Odometry never matches across recordings:
each starts its own frame.

A route with a single recording still needs a query and a database for the evaluation inside
``adapt.commands.fit``: it gets ``T.even`` and ``T.odd``, the even and odd frames of that
recording. They keep the recording's frame ids, so (held-out) frames within +-window of each
other are the positives: a self-check that descriptors still tell places along the route
apart, not a cross-condition result.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from adapt.data.correspondence import IndexWindow, Radius
from adapt.data.formats import generic
from adapt.data.formats.common import numeric_column, read_csv_table, require_dir
from adapt.data.traversal import Route, Traversal
from adapt.errors import ConfigError, DataError
from adapt.utils.io import read_json_object

FORMAT = "route"
HALVES = ("even", "odd")


def read_meta(folder: Path) -> dict:
    """A traversal folder's ``meta.json`` (written by ``adapt route ingest``)."""
    return read_json_object(folder / "meta.json")


def read_traversal(folder: Path) -> Traversal:
    """One ingested traversal: the generic reader, plus the clock of ``timestamps.csv`` that
    recordings without positions keep beside their frames."""
    t = generic.read_traversal(folder)
    stamps = folder / "timestamps.csv"
    if t.positions is None and stamps.is_file():
        table = read_csv_table(stamps, ("frame", "t"))
        if list(table["frame"].astype(str)) != [f.name for f in t.frames]:
            raise DataError(f"{stamps}: frames do not match {folder / 'frames'}")
        t = replace(t, timestamps=numeric_column(table, "t", stamps), clock=True)
    return t


def frame_sources(folder: Path) -> dict[str, str]:
    """Frame file name -> the frame's name in the recording it was ingested from (the
    ``source`` column of ``poses.csv`` or ``timestamps.csv``); empty for a traversal ingested
    before ingest kept them."""
    table_file = next((folder / n for n in ("poses.csv", "timestamps.csv") if (folder / n).is_file()), None)
    if table_file is None:
        return {}
    table = read_csv_table(table_file, ("frame",))
    if "source" not in table:
        return {}
    return {str(f): str(s) for f, s in zip(table["frame"], table["source"]) if isinstance(s, str) and s}


def halves(t: Traversal) -> dict[str, Traversal]:
    """The even and odd frames of ``t`` (original frame ids kept), named T.even and T.odd."""
    n = len(t) - len(t) % 2  # equal halves
    return {f"{t.name}.{h}": replace(t.subset(np.arange(i, n, 2)), name=f"{t.name}.{h}") for i, h in enumerate(HALVES)}


@dataclass(frozen=True)
class PairRule:
    """Per-pair correspondence (see the module docstring); ``forced`` (data.match index or
    radius) replaces the choice for pairs of different recordings."""

    window: int
    radius_m: float
    frames: Mapping[str, str]  # traversal -> position frame, '' without positions
    recordings: Mapping[str, str]  # traversal -> the recording it comes from
    lengths: Mapping[str, int]  # traversal -> frames in its recording
    forced: str = "auto"

    def rule(self, a: str, b: str) -> str | None:
        """index | radius | None (no ground truth) for traversals ``a`` and ``b``."""
        if self.recordings[a] == self.recordings[b]:
            return "index"  # one recording: frame ids share a clock
        if self.forced == "radius":
            if not (self.frames[a] and self.frames[b]):
                raise DataError(f"data.match=radius: traversal '{a if not self.frames[a] else b}' has no positions")
            return "radius"
        if self.forced == "index":
            if self.lengths[a] != self.lengths[b]:
                raise DataError(f"data.match=index: '{a}' has {self.lengths[a]} frames, '{b}' {self.lengths[b]}")
            return "index"
        if self.frames[a] and self.frames[a] == self.frames[b] and not self.frames[a].startswith("odometry:"):
            return "radius"
        return "index" if self.lengths[a] == self.lengths[b] else None

    def position_frame(self, name: str) -> str:
        """The metric frame of traversal ``name``'s positions, for the split guard across
        traversals (``adapt.data.splits.route_blocks``): its GPS frame, else its recording's own
        (odometry starts a frame per recording, and T.even and T.odd share their recording's)."""
        frame = self.frames[name]
        return frame if frame and not frame.startswith("odometry:") else f"recording:{self.recordings[name]}"

    def check(self, route: Route) -> None:
        """Nothing to check for the route as a whole: pairs without a rule have no positives."""

    def positives(self, query: Traversal, database: Traversal) -> list[np.ndarray]:
        rule = self.rule(query.name, database.name)
        if rule == "radius":
            return Radius(self.radius_m).positives(query, database)
        if rule == "index":
            return IndexWindow(self.window).positives(query, database)
        return [np.empty(0, dtype=np.int64) for _ in range(len(query))]


def load(root: Path, match: str = "auto", window: int = 3, radius_m: float = 25.0) -> Route:
    """The route folder ``root`` (``ROOT/NAME``) as a Route; the reader of ``data.format=route``."""
    root = require_dir(root)
    folders = sorted(p for p in (root / "traversals").glob("*") if (p / "frames").is_dir() and not p.name.startswith("."))
    if not folders:
        raise DataError(f"data.root: {root} is not a route with traversals (expected {root}/traversals/<name>/frames)")
    if match not in ("auto", "index", "radius"):
        raise ConfigError(f"data.match={match}: a route's recordings have no ground-truth lists; use auto, index or radius")
    traversals, frames, recordings, lengths = {}, {}, {}, {}
    for folder in folders:
        t, meta = read_traversal(folder), read_meta(folder)
        parts = halves(t) if len(folders) == 1 else {}
        for name, tr in {t.name: t, **parts}.items():
            traversals[name] = tr
            frames[name] = (meta.get("positions") or {}).get("frame", "") if t.positions is not None else ""
            recordings[name], lengths[name] = t.name, len(t)
    return Route(root.name, traversals, PairRule(window, radius_m, frames, recordings, lengths, match))
