"""The generic traversal format, also written by ``adapt synth`` and route ingestion:

    ROOT/<traversal>/frames/*.jpg|png
    ROOT/<traversal>/poses.csv   optional: frame,t,x,y[,yaw]  (frame = file name in frames/)
    ROOT/<traversal>/meta.json   optional: {"condition": ..., ...}

Frames are ordered by poses.csv when present, else by natural sort of the file names.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from adapt.data.formats.common import correspondence, require_dir
from adapt.data.images import list_images
from adapt.data.traversal import Route, Traversal
from adapt.errors import DataError


def read_traversal(folder: Path) -> Traversal:
    frames_dir = folder / "frames"
    if not frames_dir.is_dir():
        raise DataError(f"traversal folder {folder} has no frames/ folder")
    meta = {}
    if (folder / "meta.json").is_file():
        try:
            meta = json.loads((folder / "meta.json").read_text())
        except json.JSONDecodeError as e:
            raise DataError(f"{folder / 'meta.json'}: invalid JSON ({e})") from None
    files = list_images(frames_dir)
    if not files:
        raise DataError(f"traversal '{folder.name}' has no images in {frames_dir}")
    positions = None
    timestamps = np.arange(len(files), dtype=np.float64)
    order = "natural sort"
    poses_csv = folder / "poses.csv"
    if poses_csv.is_file():
        poses = pd.read_csv(poses_csv)
        missing = {"frame", "t", "x", "y"} - set(poses.columns)
        if missing:
            raise DataError(f"{poses_csv}: missing columns {', '.join(sorted(missing))}")
        by_name = {p.name: p for p in files}
        unknown = [f for f in poses["frame"].astype(str) if f not in by_name]
        if unknown:
            raise DataError(f"{poses_csv}: frame '{unknown[0]}' is not in {frames_dir}")
        files = [by_name[f] for f in poses["frame"].astype(str)]
        timestamps = poses["t"].to_numpy(np.float64)
        positions = poses[["x", "y"]].to_numpy(np.float64)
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
