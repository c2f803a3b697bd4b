"""Traversals (one ordered pass along a route) and routes (several passes plus how they correspond)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from adapt.data.correspondence import Correspondence
from adapt.errors import DataError


def frame_text(path: str | os.PathLike) -> str:
    """A frame's path as text that every writer takes, for what leaves the program (per-query
    rows, metrics, listings): a name that is not UTF-8 (a Latin-1 camera export, b'\\xff0001.png')
    reaches Python with surrogate escapes, which parquet, pandas' JSON and a UTF-8 stdout refuse;
    its undecodable bytes are written as \\xNN instead. The file itself is opened by its Path."""
    return os.fsencode(path).decode("utf-8", "backslashreplace")


@dataclass(frozen=True)
class Traversal:
    name: str  # e.g. "day_left", "night"
    frames: tuple[Path, ...]  # image files in temporal order
    timestamps: np.ndarray  # (N,) seconds; frame index when the source has no clock
    positions: np.ndarray | None = None  # (N, 2) metres (UTM easting/northing or local x/y)
    condition: str = ""  # free-form tag: day, night, dusk, ...
    ids: np.ndarray = field(default=None)  # (N,) frame index in the full traversal
    latlon: np.ndarray | None = None  # (N, 2) degrees, when the source is geographic
    # how the reader put the frames in temporal order: timestamp | frame number | natural sort |
    # poses.csv (``adapt data show`` reports it; never by position)
    order: str = "natural sort"
    clock: bool = False  # True when ``timestamps`` are seconds, False when they are frame numbers

    def __post_init__(self):
        n = len(self.frames)
        if self.ids is None:
            object.__setattr__(self, "ids", np.arange(n))
        for attr in ("timestamps", "positions", "ids", "latlon"):
            v = getattr(self, attr)
            if v is not None and len(v) != n:
                raise DataError(f"traversal '{self.name}': {attr} has {len(v)} rows for {n} frames")

    def __len__(self) -> int:
        return len(self.frames)

    def subset(self, index: np.ndarray) -> Traversal:
        """Frames at ``index`` (positions into this traversal); ``ids`` keep the originals."""
        index = np.asarray(index, dtype=np.int64)

        def take(a):
            return None if a is None else a[index]

        return replace(
            self,
            frames=tuple(self.frames[i] for i in index),
            timestamps=self.timestamps[index],
            positions=take(self.positions),
            ids=self.ids[index],
            latlon=take(self.latlon),
        )


@dataclass(frozen=True)
class Route:
    name: str  # dataset or route name
    traversals: dict[str, Traversal]  # by name
    correspondence: Correspondence  # which frames of two traversals show the same place

    def __post_init__(self):
        for t in self.traversals.values():
            if len(t) == 0:
                raise DataError(f"traversal '{t.name}' of route '{self.name}' has no images")
        self.correspondence.check(self)

    def traversal(self, name: str) -> Traversal:
        if name not in self.traversals:
            raise DataError(f"route '{self.name}' has no traversal '{name}'; available: {', '.join(self.traversals)}")
        return self.traversals[name]

    def positives(self, query: Traversal, database: Traversal) -> list[np.ndarray]:
        """For each query frame, the positions in ``database`` of frames of the same place."""
        return self.correspondence.positives(query, database)
