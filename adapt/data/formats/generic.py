"""The generic traversal format, also written by ``adapt synth`` and route ingestion:

    ROOT/<traversal>/frames/*.jpg|png
    ROOT/<traversal>/poses.csv   optional: frame,t,x,y[,yaw]  (frame = file name in frames/)
    ROOT/<traversal>/meta.json   optional: {"condition": ..., ...}

Frames are ordered by poses.csv when present, else by natural sort of the file names. The rows
of poses.csv must be in time order (t never decreasing): a traversal's frames are a video, and
a t that goes backwards means a broken export, which sorting by t would hide.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adapt.data.formats.common import correspondence, numeric_column, read_csv_table, require_dir
from adapt.data.images import list_images
from adapt.data.traversal import Route, Traversal
from adapt.errors import DataError
from adapt.utils.io import read_json_object


def read_traversal(folder: Path) -> Traversal:
    frames_dir = folder / "frames"
    if not frames_dir.is_dir():
        raise DataError(f"traversal folder {folder} has no frames/ folder")
    meta = read_json_object(folder / "meta.json") if (folder / "meta.json").is_file() else {}
    files = list_images(frames_dir)
    if not files:
        raise DataError(f"traversal '{folder.name}' has no images in {frames_dir}")
    positions = None
    timestamps = np.arange(len(files), dtype=np.float64)
    order = "natural sort"
    poses_csv = folder / "poses.csv"
    if poses_csv.is_file():
        poses = read_csv_table(poses_csv, ("frame", "t", "x", "y"))
        by_name = {p.name: p for p in files}
        names = poses["frame"].astype(str)
        unknown = [f for f in names if f not in by_name]
        if unknown:
            raise DataError(f"{poses_csv}: frame '{unknown[0]}' is not in {frames_dir}")
        repeated = names[names.duplicated()]
        if len(repeated):
            raise DataError(f"{poses_csv}: frame '{repeated.iloc[0]}' has more than one row ({len(repeated)} repeated rows)")
        files = [by_name[f] for f in names]
        timestamps = numeric_column(poses, "t", poses_csv)
        back = np.flatnonzero(np.diff(timestamps) < 0)
        if len(back):
            i = back[0] + 1
            raise DataError(
                f"{poses_csv}: t goes backwards at row {i + 1} (frame '{names.iloc[i]}': t={timestamps[i]:g} after "
                f"t={timestamps[i - 1]:g}; {len(back)} such rows): rows must be in time order"
            )
        positions = np.stack([numeric_column(poses, c, poses_csv) for c in ("x", "y")], axis=1)
        order = "poses.csv"
    return Traversal(
        name=folder.name,
        frames=tuple(files),
        timestamps=timestamps,
        positions=positions,
        condition=str(meta.get("condition", "")),
        order=order,
        clock=order == "poses.csv",
    )


def load(root: Path, match: str, window: int, radius_m: float) -> Route:
    root = require_dir(root)
    folders = sorted(p for p in root.iterdir() if p.is_dir() and (p / "frames").exists())
    if not folders:
        raise DataError(f"data.root: {root} holds no traversal folders (<name>/frames/)")
    traversals = {f.name: read_traversal(f) for f in folders}
    has_positions = all(t.positions is not None for t in traversals.values())
    rule = correspondence(match, window, radius_m, default="radius" if has_positions else "index")
    return Route(root.name, traversals, rule)
