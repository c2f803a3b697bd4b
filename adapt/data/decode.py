"""Decoding a frame and bringing it to the network's input size: PIL only, no torch, so that an
exported model runs with this transform alone (adapt.deploy.runtime)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from adapt.errors import BadImageError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _check_crop_ratio(crop_ratio: float) -> None:
    if not 0 < crop_ratio <= 1:
        raise ValueError(f"crop_ratio must lie in (0, 1], got {crop_ratio}")


def cover_size(image_size: tuple[int, int], size: tuple[int, int], crop_ratio: float = 1.0) -> tuple[int, int]:
    """(width, height) to resize an image of (width, height) ``image_size`` to, keeping its
    aspect ratio, so that it just covers (height, width) = ``size`` / ``crop_ratio``.

    The scale is set by whichever side is shorter relative to the target, so a 960x540 frame
    going to (224, 224) at crop_ratio 0.875 becomes 455x256 ("resize 256") before the centre
    crop to 224x224; a non-square ``size`` with the frame's own aspect ratio keeps the whole
    field of view. Rounding never takes a side below its target."""
    _check_crop_ratio(crop_ratio)
    (iw, ih), (h, w) = image_size, size
    tw, th = round(w / crop_ratio), round(h / crop_ratio)
    scale = max(tw / iw, th / ih)
    return max(tw, round(iw * scale)), max(th, round(ih * scale))


def load_rgb(path: Path, size: tuple[int, int] | None = None, crop_ratio: float = 1.0) -> Image.Image:
    """Decode ``path`` fully (truncated files fail here, not later) as RGB, optionally brought
    to (height, width) = ``size``: resized with its aspect ratio kept until it covers ``size``
    / ``crop_ratio`` (``cover_size``), then centre-cropped to ``size``; never squashed.
    crop_ratio 0.875 at 224 is the usual "resize 256, centre crop 224". JPEG draft mode lets
    libjpeg decode at a reduced scale first (several times faster for 960x540 frames going to
    224 px); the draft is asked for the covering size, so it never decodes below it."""
    _check_crop_ratio(crop_ratio)
    try:
        with Image.open(path) as im:
            if size is not None and im.format == "JPEG":
                im.draft("RGB", cover_size(im.size, size, crop_ratio))
            im = to_rgb(im)
            im.load()
    except Image.DecompressionBombError as e:
        raise BadImageError(path, f"{e} (PIL's decompression-bomb guard; the limit is set by PIL.Image.MAX_IMAGE_PIXELS = {Image.MAX_IMAGE_PIXELS})") from None
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError) as e:
        raise BadImageError(path, str(e) or type(e).__name__) from None
    return im if size is None else fit_to(im, size, crop_ratio)


def to_rgb(im: Image.Image) -> Image.Image:
    """``im`` as 8-bit RGB, a frame of more than 8 bits by its high byte: PIL reads 16-bit colour
    (PNG, PPM) that way itself, but its convert("RGB") of 16-bit grey (modes I;16*, and I, in
    which PIL holds 16-bit PGM scaled to 0..65535) clips every value above 255 to white. So a
    frame saved at 16 bits (8-bit v as v * 257) decodes to the v of its 8-bit twin.

    Float frames (mode F: 32-bit float TIFF) hold 0..1, as scikit-image, OpenCV and imageio
    write them; PIL's own convert would read them on the 0..255 scale and give black. 8-bit v
    saved as v / 255 decodes to v; anything outside 0..1 is refused (ValueError), not guessed
    at, since another scale would give other recall without a word."""
    if im.mode.startswith("I"):
        high = np.asarray(im.convert("I")).clip(0, 65535) >> 8
        im = Image.fromarray(high.astype(np.uint8))
    elif im.mode == "F":
        values = np.asarray(im, dtype=np.float64)
        finite = values[np.isfinite(values)]
        low, high = (float(finite.min()), float(finite.max())) if finite.size else (math.nan, math.nan)
        if finite.size < values.size or low < 0.0 or high > 1.0:
            odd = f", and {values.size - finite.size} NaN or inf" if finite.size < values.size else ""
            raise ValueError(f"a float frame must hold values in 0..1 (found {low:g}..{high:g}{odd})")
        im = Image.fromarray(np.rint(values * 255).astype(np.uint8))
    return im.convert("RGB")


def fit_to(im: Image.Image, size: tuple[int, int], crop_ratio: float = 1.0) -> Image.Image:
    """``im`` resized with its aspect ratio kept until it covers (height, width) = ``size`` /
    ``crop_ratio`` (``cover_size``), then centre-cropped to ``size``: the eval transform of a
    frame already decoded (a camera image in memory)."""
    h, w = size
    big = cover_size(im.size, size, crop_ratio)
    if im.size != big:
        im = im.resize(big, Image.BILINEAR)
    if big != (w, h):
        left, top = (big[0] - w) // 2, (big[1] - h) // 2
        im = im.crop((left, top, left + w, top + h))
    return im
