"""The ``@utm_east@utm_north@...`` file-name layout of the common VPR dataset downloaders
(St Lucia, Pittsburgh, San Francisco, ...). Split on ``@``, a name's fields are

    1 easting, 2 northing, 3 zone number, 4 zone letter, 5 latitude, 6 longitude, 7 pano_id,
    8 tile_num, 9 heading, 10 pitch, 11 roll, 12 height, 13 timestamp, 14 note

(field 0 is the empty text before the first ``@``). Folders:

    ROOT/database/ (or gallery/) and ROOT/queries/, or the same under ROOT/images/test/

Positions come from the file names; two frames match within ``radius_m`` (default 25 m).

Frames are ordered by timestamp when every frame of a folder has one: seconds, or St Lucia's
``YYYYMMDD_hhmmss`` (read as seconds; Python's float would take it for the number
YYYYMMDDhhmmss, whose steps jump by 41 at every minute). Frames of one second tie there, and
ties are broken by the frame number of pano_id (below), since the file names they would
otherwise keep sort by easting; ties without frame numbers are an error. The St Lucia
downloaders leave the timestamp empty and put the frame number in pano_id as
``<sequence>_<frame:05d>`` (e.g. ``100909_0845_00123``); then that frame number orders the frames
and serves as their clock-free timestamps. A folder with neither is an error: its file names
sort by UTM easting, and ordering by them would scramble the +-k positives, the clips and the
temporal split blocks.
"""

from __future__ import annotations

import calendar
import re
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from adapt.data.formats.common import correspondence, require_dir
from adapt.data.images import list_images
from adapt.data.traversal import Route, Traversal
from adapt.errors import DataError

TRAVERSALS = ("database", "queries")
# folder names the downloaders use for each traversal, first match wins
FOLDERS = {"database": ("database", "gallery"), "queries": ("queries",)}
_FRAME = re.compile(r"(?:(.*)_)?(\d+)")  # pano_id as [<sequence>_]<frame>
_DATE_TIME = re.compile(r"\d{8}_\d{6}")  # St Lucia's timestamp, YYYYMMDD_hhmmss


class Name(NamedTuple):
    east: float
    north: float
    timestamp: float | None
    pano_id: str


def parse_name(path: Path) -> Name:
    """Easting, northing, timestamp (None when empty or not a number) and pano_id of a file."""
    fields = path.stem.split("@")
    try:
        east, north = float(fields[1]), float(fields[2])
    except (IndexError, ValueError):
        raise DataError(f"{path}: file name is not of the form @utm_east@utm_north@...") from None
    return Name(east, north, _seconds(fields[13]) if len(fields) > 13 else None, fields[7] if len(fields) > 7 else "")


def _seconds(stamp: str) -> float | None:
    """A timestamp field in seconds: a number, or YYYYMMDD_hhmmss read as UTC (only differences
    matter, and local time would jump at a clock change); None when empty or neither."""
    if _DATE_TIME.fullmatch(stamp):
        try:
            return float(calendar.timegm(time.strptime(stamp, "%Y%m%d_%H%M%S")))
        except ValueError:  # e.g. month 13
            return None
    try:
        return float(stamp) if stamp else None
    except ValueError:
        return None


def temporal_order(folder: Path, names: list[Name]) -> tuple[np.ndarray, np.ndarray, str]:
    """(permutation into temporal order, timestamps in that order, how it was decided)."""
    stamps = [n.timestamp for n in names]
    parsed = [_FRAME.fullmatch(n.pano_id) for n in names]
    if all(s is not None for s in stamps):
        stamps = np.asarray(stamps, dtype=np.float64)
        _, first, counts = np.unique(stamps, return_index=True, return_counts=True)
        tied = np.isin(stamps, stamps[first[counts > 1]])
        unnumbered = tied & np.array([m is None for m in parsed])
        if unnumbered.any():
            at = np.flatnonzero(unnumbered)[0]
            raise DataError(
                f"{folder}: {int(tied.sum())} frames share their timestamp with another (e.g. {stamps[at]:.0f} s) and "
                f"{int(unnumbered.sum())} of them have no frame number in pano_id (field 7) to order them; "
                "their names would sort by UTM easting"
            )
        frames = np.array([int(m.group(2)) if m else 0 for m in parsed], dtype=np.int64)
        order = np.lexsort((frames, stamps))
        return order, stamps[order], "timestamp"
    if not all(parsed):
        missing = sum(s is None for s in stamps)
        raise DataError(
            f"{folder}: cannot put frames in temporal order: {missing} of {len(names)} file names have no timestamp "
            "(field 13) and not all have a frame number in pano_id (field 7, e.g. 100909_0845_00123); "
            "their names would sort by UTM easting"
        )
    sequences = sorted({m.group(1) or "" for m in parsed})
    if len(sequences) > 1:
        raise DataError(
            f"{folder}: pano_ids come from {len(sequences)} sequences ({', '.join(sequences[:3])}, ...): "
            "frame numbers give no single temporal order without timestamps"
        )
    frames = np.array([int(m.group(2)) for m in parsed], dtype=np.int64)
    if len(np.unique(frames)) < len(frames):
        raise DataError(f"{folder}: frame numbers in pano_id repeat, so they give no temporal order")
    order = np.argsort(frames, kind="stable")
    return order, frames[order].astype(np.float64), "frame number"


def _folder(root: Path, name: str) -> Path:
    for candidate in (base / alias for alias in FOLDERS[name] for base in (root, root / "images" / "test")):
        if candidate.is_dir():
            return candidate
    names = " or ".join(f"{a}/" for a in FOLDERS[name])
    raise DataError(f"data.root: {root} has no {names} folder (nor under images/test/)")


def load(root: Path, match: str, window: int, radius_m: float) -> Route:
    root = require_dir(root)
    traversals = {}
    for name in TRAVERSALS:
        folder = _folder(root, name)
        files = list_images(folder)
        if not files:
            raise DataError(f"traversal '{name}' has no images in {folder}")
        names = [parse_name(f) for f in files]
        order, timestamps, how = temporal_order(folder, names)
        positions = np.array([(names[i].east, names[i].north) for i in order], dtype=np.float64)
        traversals[name] = Traversal(name, tuple(files[i] for i in order), timestamps, positions, order=how, clock=how == "timestamp")
    return Route(root.name, traversals, correspondence(match, window, radius_m, default="radius"))
