"""Oxford RobotCar style: per traversal a folder of images named by their microsecond UNIX
timestamp, plus a GPS/INS csv; each image's position is interpolated at its timestamp.

    ROOT/<traversal>/stereo/centre/<timestamp>.png   (or images/, or the folder itself)
    ROOT/<traversal>/gps/ins.csv                      (or gps/gps.csv, ins.csv, gps.csv)

The csv needs a ``timestamp`` column and either ``northing``/``easting`` (metres) or
``latitude``/``longitude`` (degrees, converted to UTM).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from adapt.data.formats.common import correspondence, require_dir
from adapt.data.geo import latlon_to_utm
from adapt.data.images import list_images
from adapt.data.traversal import Route, Traversal
from adapt.errors import DataError

log = logging.getLogger(__name__)

IMAGE_DIRS = ("stereo/centre", "images", ".")
GPS_FILES = ("gps/ins.csv", "gps/gps.csv", "ins.csv", "gps.csv")


def _first(folder: Path, candidates, what: str) -> Path:
    for c in candidates:
        if (folder / c).exists():
            return folder / c
    raise DataError(f"traversal {folder}: no {what} (looked for {', '.join(candidates)})")


def read_traversal(folder: Path) -> Traversal:
    image_dir = next((folder / d for d in IMAGE_DIRS if (folder / d).is_dir() and list_images(folder / d)), None)
    if image_dir is None:
        raise DataError(f"traversal '{folder.name}' has no images in {folder} ({', '.join(IMAGE_DIRS)})")
    files = list_images(image_dir)
    try:
        stamps = np.array([int(f.stem) for f in files], dtype=np.int64)
    except ValueError:
        raise DataError(f"{image_dir}: image names must be integer timestamps, e.g. 1418381798076167.png") from None
    order = np.argsort(stamps, kind="stable")
    files, stamps = [files[i] for i in order], stamps[order]
    csv = _first(folder, GPS_FILES, "GPS/INS csv")
    gps = pd.read_csv(csv)
    if "timestamp" not in gps.columns:
        raise DataError(f"{csv}: missing column 'timestamp'")
    gps = gps.sort_values("timestamp")
    t = gps["timestamp"].to_numpy(np.float64)
    latlon = None
    if {"northing", "easting"} <= set(gps.columns):
        east, north = gps["easting"].to_numpy(np.float64), gps["northing"].to_numpy(np.float64)
    elif {"latitude", "longitude"} <= set(gps.columns):
        lat, lon = gps["latitude"].to_numpy(np.float64), gps["longitude"].to_numpy(np.float64)
        east, north, _ = latlon_to_utm(lat, lon)
        latlon = np.stack([np.interp(stamps, t, lat), np.interp(stamps, t, lon)], axis=1)
    else:
        raise DataError(f"{csv}: needs northing/easting or latitude/longitude columns")
    outside = int(((stamps < t[0]) | (stamps > t[-1])).sum())
    if outside:
        log.warning("%s: %d images outside the GPS time range take the nearest fix", folder.name, outside)
    positions = np.stack([np.interp(stamps, t, east), np.interp(stamps, t, north)], axis=1)
    return Traversal(folder.name, tuple(files), stamps / 1e6, positions, latlon=latlon, order="timestamp", clock=True)


def load(root: Path, match: str, window: int, radius_m: float) -> Route:
    root = require_dir(root)
    folders = sorted(p for p in root.iterdir() if p.is_dir())
    if not folders:
        raise DataError(f"data.root: {root} holds no traversal folders")
    traversals = {f.name: read_traversal(f) for f in folders}
    return Route(root.name, traversals, correspondence(match, window, radius_m, default="radius"))
