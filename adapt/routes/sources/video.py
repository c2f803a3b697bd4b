"""Video files (mp4, mkv, avi, mov, webm, ...) decoded with PyAV.

Timestamps are the frames' presentation times. A packet the decoder rejects is skipped and
counted; a file that ends early (an interrupted recording) keeps the frames before the break,
and the shortfall against the container's frame count is reported. That holds for mkv and
for mp4 written with its index first (faststart); an mp4 whose index (moov atom) is at the
end, the default of most recorders, is unreadable once truncated.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import av
import numpy as np

from adapt.errors import DataError
from adapt.routes.sources.base import ImageItem, Source

# an mp4/mov index (moov atom) written at the end is lost with the end of the file
_INDEX_AT_END = (".mp4", ".mov", ".m4v", ".3gp")


def _truncation_hint(path: Path) -> str:
    if path.suffix.lower() not in _INDEX_AT_END:
        return ""
    return (
        "; if the recording was cut short: an mp4 whose index (moov atom) is at the end is unreadable once "
        "truncated (mkv and faststart mp4 keep the frames before the break)"
    )


def _open(path: Path):
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as e:
        raise DataError(f"cannot read video {path}: {e.strerror or e}{_truncation_hint(path)}") from None
    if not container.streams.video:
        container.close()
        raise DataError(f"{path} has no video stream{_truncation_hint(path)}")
    return container


class VideoSource(Source):
    def __init__(self, path: Path):
        super().__init__(Path(path), "video")
        with av.logging.Capture(), _open(self.path) as c:
            s = c.streams.video[0]
            self.rate = float(s.average_rate or s.guessed_rate or 0) or None
            expected = s.frames
            if not expected and c.duration and self.rate:
                expected = round(c.duration / 1e6 * self.rate)  # container duration is in microseconds
            self.image_count = int(expected) or None

    def images(self) -> Iterator[ImageItem]:
        n = 0
        # FFmpeg prints each decoding problem on stderr; they are counted instead
        with av.logging.Capture(), _open(self.path) as c:
            stream = c.streams.video[0]
            packets = c.demux(stream)
            while True:
                try:
                    packet = next(packets)
                except StopIteration:
                    break
                except av.error.FFmpegError:
                    self.count("unreadable_tail")  # demuxing broke off: keep what came before
                    break
                try:
                    frames = packet.decode()
                except av.error.FFmpegError:
                    self.count("corrupt_frames")
                    continue
                for frame in frames:
                    t = frame.time if frame.time is not None else n / (self.rate or 1.0)
                    yield ImageItem(float(t), f"{self.path.name}#{n}", lambda f=frame: np.ascontiguousarray(f.to_ndarray(format="rgb24")))
                    n += 1
        if self.image_count and n < self.image_count:
            self.count("missing_frames", self.image_count - n)
