"""A folder of frame images, ordered by a timestamp in the file names, else by natural sort.

A name carries a timestamp when its last number is a decimal (``t_12.250.png``: seconds) or
a Unix time of 10, 13, 16 or 19 digits (seconds, ms, us, ns: ``1699999999123456789.jpg``).
Only when every file has one is the folder timed; otherwise timestamps are frame indices.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from adapt.data.images import list_images, load_rgb, natural_key
from adapt.errors import BadImageError, DataError
from adapt.routes.sources.base import CorruptFrame, ImageItem, Source

_NUMBER = re.compile(r"\d+(?:\.\d+)?")
_UNIX_DIGITS = {10: 1.0, 13: 1e-3, 16: 1e-6, 19: 1e-9}


def name_timestamp(path: Path) -> float | None:
    numbers = _NUMBER.findall(path.stem)
    if not numbers:
        return None
    last = numbers[-1]
    if "." in last:
        return float(last)
    scale = _UNIX_DIGITS.get(len(last))
    return int(last) * scale if scale else None


def _decode(path: Path) -> np.ndarray:
    try:
        return np.asarray(load_rgb(path))
    except BadImageError as e:
        raise CorruptFrame(str(e)) from None


class FolderSource(Source):
    def __init__(self, path: Path):
        super().__init__(Path(path), "folder")
        files = list_images(self.path)
        if not files:
            raise DataError(f"{self.path}: no image files ({', '.join(('.jpg', '.png', '...'))})")
        stamps = [name_timestamp(f) for f in files]
        self.clock = all(s is not None for s in stamps)
        if self.clock:
            order = sorted(range(len(files)), key=lambda i: (stamps[i], natural_key(files[i])))
            self.files, self.times = [files[i] for i in order], [float(stamps[i]) for i in order]
        else:
            self.files, self.times = files, [float(i) for i in range(len(files))]
        self.image_count = len(self.files)

    def images(self) -> Iterator[ImageItem]:
        for f, t in zip(self.files, self.times):
            jpeg = f.suffix.lower() in (".jpg", ".jpeg")
            yield ImageItem(t, f.name, lambda f=f: _decode(f), copy_from=f if jpeg else None)
