"""The ``@utm_east@utm_north@...`` file-name layout of the common VPR dataset downloaders
(St Lucia, Pittsburgh, San Francisco, ...):

    ROOT/database/@<east>@<north>@<zone>@<letter>@<lat>@<lon>@...@<timestamp>@...jpg
    ROOT/queries/...         (or ROOT/images/test/{database,queries}/)

Positions come from the file names; two frames match within ``radius_m`` (default 25 m).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adapt.data.formats.common import correspondence, require_dir
from adapt.data.images import list_images
from adapt.data.traversal import Route, Traversal
from adapt.errors import DataError

TRAVERSALS = ("database", "queries")


def parse_name(path: Path) -> tuple[float, float, float | None]:
    """(easting, northing, timestamp or None) from an ``@``-separated file name."""
    fields = path.stem.split("@")
    try:
        east, north = float(fields[1]), float(fields[2])
    except (IndexError, ValueError):
        raise DataError(f"{path}: file name is not of the form @utm_east@utm_north@...") from None
    stamp = None
    if len(fields) > 13 and fields[13]:
        try:
            stamp = float(fields[13])
        except ValueError:
            stamp = None
    return east, north, stamp


def _folder(root: Path, name: str) -> Path:
    for candidate in (root / name, root / "images" / "test" / name):
        if candidate.is_dir():
            return candidate
    raise DataError(f"data.root: {root} has no {name}/ folder (nor images/test/{name}/)")


def load(root: Path, match: str, window: int, radius_m: float) -> Route:
    root = require_dir(root)
    traversals = {}
    for name in TRAVERSALS:
        folder = _folder(root, name)
        files = list_images(folder)
        if not files:
            raise DataError(f"traversal '{name}' has no images in {folder}")
        parsed = [parse_name(f) for f in files]
        stamps = [p[2] for p in parsed]
        if all(s is not None for s in stamps):
            order = np.argsort(stamps, kind="stable")
            files, parsed = [files[i] for i in order], [parsed[i] for i in order]
            timestamps = np.array([p[2] for p in parsed], dtype=np.float64)
        else:
            timestamps = np.arange(len(files), dtype=np.float64)
        positions = np.array([(p[0], p[1]) for p in parsed], dtype=np.float64)
        traversals[name] = Traversal(name, tuple(files), timestamps, positions)
    return Route(root.name, traversals, correspondence(match, window, radius_m, default="radius"))
