"""QUT Gardens Point Walking: ``day_left/ day_right/ night_right/ ImageNNN.jpg``. Index i is the
same place in every traversal, so correspondence is by index (+-window)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adapt.data.formats.common import correspondence, require_dir
from adapt.data.images import list_images
from adapt.data.traversal import Route, Traversal
from adapt.errors import DataError

TRAVERSALS = ("day_left", "day_right", "night_right")


def load(root: Path, match: str, window: int, radius_m: float) -> Route:
    root = require_dir(root)
    traversals = {}
    for name in TRAVERSALS:
        folder = root / name
        if not folder.is_dir():
            continue
        files = list_images(folder)
        if not files:
            raise DataError(f"traversal '{name}' has no images in {folder}")
        traversals[name] = Traversal(
            name=name,
            frames=tuple(files),
            timestamps=np.arange(len(files), dtype=np.float64),
            condition=name.split("_")[0],
            order="natural sort",
        )
    if not traversals:
        raise DataError(f"data.root: {root} has none of the Gardens Point folders {', '.join(TRAVERSALS)}")
    return Route("gardens_point", traversals, correspondence(match, window, radius_m, default="index"))
