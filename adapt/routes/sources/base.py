"""What every recording source yields: timed images, decoded on demand, and position samples.

Decoding is deferred (``ImageItem.decode``) so a source sampled at 1 fps out of 30 decodes only
the frames it keeps. A frame whose bytes are damaged raises ``CorruptFrame``: ingestion skips
and counts it instead of losing the whole recording. ``Source.field_of_view`` is the camera's
horizontal field of view where the recording says it, so ingest can tell a zoomed camera.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from adapt.errors import DataError


class CorruptFrame(DataError):
    """One undecodable frame inside an otherwise readable source."""


@dataclass(frozen=True)
class ImageItem:
    t: float  # seconds on the source's clock (frame index when it has none)
    # the frame's own name in its recording: a folder's file name, else the recording's name and
    # the frame's number in it (drive.mp4#12), which ingest keeps beside the traversal's own name
    name: str
    decode: Callable[[], np.ndarray]  # -> (H, W, 3) uint8 RGB, or raises CorruptFrame
    copy_from: Path | None = None  # a JPEG file that can be copied as is once it decodes


@dataclass(frozen=True)
class PoseSamples:
    """Raw positions over time, before projection: (lat, lon) degrees for GPS, (x, y) metres
    in ``frame`` for odometry."""

    kind: str  # "gps" | "odometry"
    topic: str
    t: np.ndarray  # (N,) seconds, increasing
    values: np.ndarray  # (N, 2)
    frame: str = ""  # odometry frame id (not comparable across recordings)


@dataclass
class Source(ABC):
    path: Path
    kind: str  # video | folder | mcap | rosbag1
    topic: str | None = None  # image topic of a bag
    pose_topic: str | None = None  # its NavSatFix or Odometry topic
    image_count: int | None = None  # images in the source, for the progress bar
    clock: bool = True  # False: timestamps are frame indices (a folder without times in names)
    stats: dict[str, int] = field(default_factory=dict)  # problems met while reading

    @abstractmethod
    def images(self) -> Iterator[ImageItem]: ...

    def poses(self) -> PoseSamples | None:
        return None

    def field_of_view(self) -> float | None:
        """The horizontal field of view in degrees, where the recording says it (a bag's
        CameraInfo, a photo's EXIF); None where it does not."""
        return None

    def count(self, what: str, n: int = 1) -> None:
        self.stats[what] = self.stats.get(what, 0) + n


def sorted_samples(kind: str, topic: str, t: list[float], values: list[tuple[float, float]], frame: str = "") -> PoseSamples | None:
    """Samples in time order with duplicate stamps dropped (interpolation needs increasing t)."""
    if not t:
        return None
    t_arr = np.asarray(t, dtype=np.float64)
    order = np.argsort(t_arr, kind="stable")
    t_arr, v = t_arr[order], np.asarray(values, dtype=np.float64)[order]
    keep = np.concatenate([[True], np.diff(t_arr) > 0])
    return PoseSamples(kind, topic, t_arr[keep], v[keep], frame)


def horizontal_fov(width, focal) -> float | None:
    """2·atan(width / (2·focal)) in degrees, ``width`` and ``focal`` in one unit (pixels, or
    mm); None unless both are positive finite numbers (a missing or garbled calibration)."""
    try:
        w, f = float(width), float(focal)
    except (TypeError, ValueError, ZeroDivisionError):  # None, a string, a tuple of values
        return None
    if not (math.isfinite(w) and math.isfinite(f) and w > 0 and f > 0):
        return None
    return math.degrees(2.0 * math.atan(w / (2.0 * f)))
