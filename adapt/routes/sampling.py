"""Positions at image timestamps, and which frames of a recording to keep.

GPS fixes are projected to UTM metres (one zone per route, so traversals compare); odometry
stays in its own frame, which is only meaningful within one recording. Frames are kept by
time (``--fps``), by distance travelled along the track (``--every-metres``) or all of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adapt.data.geo import latlon_to_utm
from adapt.errors import ConfigError
from adapt.routes.sources.base import PoseSamples


@dataclass(frozen=True)
class Track:
    kind: str  # gps | odometry
    topic: str
    frame: str  # utm:<zone> or odometry:<source>#<frame id>: two tracks compare iff equal
    t: np.ndarray  # (N,) seconds
    xy: np.ndarray  # (N, 2) metres
    utm_zone: int | None = None

    @classmethod
    def from_samples(cls, s: PoseSamples, source: Path, zone: int | None = None) -> Track:
        if s.kind == "gps":
            east, north, zone = latlon_to_utm(s.values[:, 0], s.values[:, 1], zone)
            return cls("gps", s.topic, f"utm:{zone}", s.t, np.stack([east, north], axis=1), zone)
        return cls("odometry", s.topic, f"odometry:{Path(source).resolve()}#{s.frame}", s.t, s.values)

    @property
    def arc(self) -> np.ndarray:
        """Cumulative distance travelled at each sample, metres."""
        return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.xy, axis=0), axis=1))])

    @property
    def tolerance(self) -> float:
        """How far past the first or last sample a frame may lie and still get a position:
        a second, or two sample periods of a slow receiver."""
        period = float(np.median(np.diff(self.t))) if len(self.t) > 1 else 0.0
        return max(1.0, 2 * period)

    def covers(self, t: float) -> bool:
        return self.t[0] - self.tolerance <= t <= self.t[-1] + self.tolerance

    def at(self, t) -> np.ndarray:
        """(N, 2) positions linearly interpolated at times ``t`` (clamped at the ends)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        return np.stack([np.interp(t, self.t, self.xy[:, 0]), np.interp(t, self.t, self.xy[:, 1])], axis=1)

    def describe(self) -> dict:
        return {"kind": self.kind, "topic": self.topic, "frame": self.frame, "utm_zone": self.utm_zone, "samples": len(self.t)}


@dataclass(frozen=True)
class Sampling:
    fps: float | None = None
    every_metres: float | None = None

    def __post_init__(self):
        if self.fps is not None and self.every_metres is not None:
            raise ConfigError("--fps and --every-metres are alternatives; give one")
        for flag, v in (("--fps", self.fps), ("--every-metres", self.every_metres)):
            if v is not None and not v > 0:
                raise ConfigError(f"{flag}: must be > 0, got {v}")

    def describe(self) -> dict:
        if self.fps is not None:
            return {"mode": "fps", "fps": self.fps}
        if self.every_metres is not None:
            return {"mode": "distance", "every_metres": self.every_metres}
        return {"mode": "all"}


class Sampler:
    """Decides frame by frame; ``take`` is called only for frames actually written, so a
    corrupt frame that was due hands its turn to the next one."""

    def __init__(self, sampling: Sampling, track: Track | None):
        self.sampling, self.track = sampling, track
        self.arc = track.arc if track is not None else None
        self.next: float | None = None  # where the next frame is due, on the sampling axis

    def due(self, t: float) -> bool:
        step = self._step()
        if step is None:
            return True
        # a tenth of a step absorbs the jitter of recorded timestamps and positions
        return self.next is None or self._where(t) >= self.next - 0.1 * step

    def take(self, t: float) -> None:
        step = self._step()
        if step is None:
            return
        at = self._where(t)
        self.next = at + step if self.next is None else self.next + step
        # after a gap (in time or distance) the grid restarts instead of catching up in a burst
        if self.next <= at:
            self.next = at + step

    def _step(self) -> float | None:
        s = self.sampling
        return 1.0 / s.fps if s.fps is not None else s.every_metres

    def _where(self, t: float) -> float:
        """Seconds when sampling by time, metres travelled when sampling by distance."""
        if self.sampling.every_metres is None:
            return t
        return float(np.interp(t, self.track.t, self.arc))
