"""A folder of frame images, ordered by a timestamp in the file names, else by natural sort.

A name carries a timestamp when its last number is a decimal (``t_12.250.png``: seconds) or
a Unix time of 10, 13, 16 or 19 digits (seconds, ms, us, ns: ``1699999999123456789.jpg``).
Only when every file has one is the folder timed; otherwise timestamps are frame indices.
The field of view comes from the first frame's EXIF (``FocalLengthIn35mmFilm``), where a
camera wrote it.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from adapt.data.images import list_images, load_rgb, natural_key
from adapt.errors import BadImageError, DataError
from adapt.routes.sources.base import CorruptFrame, ImageItem, Source, horizontal_fov

_NUMBER = re.compile(r"\d+(?:\.\d+)?")
_UNIX_DIGITS = {10: 1.0, 13: 1e-3, 16: 1e-6, 19: 1e-9}
_EXIF_IFD, _FOCAL_35MM = 0x8769, 0xA405  # the Exif sub-IFD and its FocalLengthIn35mmFilm tag
# the 35 mm frame is 36 mm wide: a 35 mm equivalent focal length f gives 2·atan(36 / 2f)
_FILM_WIDTH_MM = 36.0


def name_timestamp(path: Path) -> float | None:
    numbers = _NUMBER.findall(path.stem)
    if not numbers:
        return None
    last = numbers[-1]
    if "." in last:
        return float(last)
    scale = _UNIX_DIGITS.get(len(last))
    return int(last) * scale if scale else None


def exif_fov(path: Path) -> float | None:
    """Horizontal field of view in degrees from the EXIF FocalLengthIn35mmFilm of ``path``,
    read from the header without decoding pixels; None when absent, zero or unreadable."""
    try:
        with Image.open(path) as im:
            focal = im.getexif().get_ifd(_EXIF_IFD).get(_FOCAL_35MM)
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError, TypeError, KeyError, Image.DecompressionBombError):
        return None  # a damaged header: ingest meets (and counts) the frame itself later
    return horizontal_fov(_FILM_WIDTH_MM, focal) if focal is not None else None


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

    def field_of_view(self) -> float | None:
        return exif_fov(self.files[0])
