"""The VPR-Bench folder layout shared by Corridor, 17-Places, Living Room, Nordland, SPEDTest...:

ROOT/ref/*.jpg        database
ROOT/query/*.jpg      queries
ROOT/ground_truth_new.npy   rows of (query index, [ref indices]), a pickled object array
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adapt.data.formats.common import correspondence, read_vprbench_gt, require_dir
from adapt.data.images import list_images
from adapt.data.traversal import Route, Traversal
from adapt.errors import DataError

GT_FILE = "ground_truth_new.npy"


def load(root: Path, match: str, window: int, radius_m: float) -> Route:
    root = require_dir(root)
    traversals = {}
    for name in ("ref", "query"):
        files = list_images(root / name)
        if not files:
            raise DataError(f"traversal '{name}' has no images in {root / name}")
        traversals[name] = Traversal(name, tuple(files), np.arange(len(files), dtype=np.float64), order="natural sort")
    gt = None
    if (root / GT_FILE).is_file():
        rows = read_vprbench_gt(root / GT_FILE, len(traversals["query"]), len(traversals["ref"]))
        gt = {("query", "ref"): rows}
    elif match in ("auto", "gt"):
        raise DataError(f"{root / GT_FILE}: ground truth not found (set data.match=index to match by frame index)")
    return Route(root.name, traversals, correspondence(match, window, radius_m, default="gt", gt=gt))
