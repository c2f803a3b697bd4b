"""Image files: listing in natural order, decoding with clear errors, and the eval transform."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import torch
from PIL import Image, UnidentifiedImageError

from adapt.errors import BadImageError, DataError

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".ppm", ".tif", ".tiff", ".webp")
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def natural_key(path: Path) -> list:
    """Sort key that puts Image2 before Image10."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def list_images(folder: Path) -> list[Path]:
    """Image files directly in ``folder``, in natural order; a missing folder is an error."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"folder not found: {folder}")
    return sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTS and p.is_file()), key=natural_key)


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
            im = im.convert("RGB")
            im.load()
    except Image.DecompressionBombError as e:
        raise BadImageError(path, f"{e} (PIL's decompression-bomb guard; the limit is set by PIL.Image.MAX_IMAGE_PIXELS = {Image.MAX_IMAGE_PIXELS})") from None
    except (OSError, UnidentifiedImageError, SyntaxError, ValueError) as e:
        raise BadImageError(path, str(e) or type(e).__name__) from None
    return im if size is None else fit_image(im, size, crop_ratio)


def fit_image(im: Image.Image, size: tuple[int, int], crop_ratio: float = 1.0) -> Image.Image:
    """``im`` resized with its aspect ratio kept until it covers (height, width) = ``size`` /
    ``crop_ratio``, then centre-cropped to ``size`` (``load_rgb``'s transform)."""
    _check_crop_ratio(crop_ratio)
    h, w = size
    big = cover_size(im.size, size, crop_ratio)
    if im.size != big:
        im = im.resize(big, Image.BILINEAR)
    if big != (w, h):
        left, top = (big[0] - w) // 2, (big[1] - h) // 2
        im = im.crop((left, top, left + w, top + h))
    return im


def to_unit(im: Image.Image) -> torch.Tensor:
    """uint8 HWC PIL image -> float CHW tensor in [0, 1]."""
    return torch.from_numpy(np.asarray(im, dtype=np.uint8).copy()).permute(2, 0, 1).float().div_(255)


def normalize(x: torch.Tensor) -> torch.Tensor:
    """[0, 1] CHW tensor -> ImageNet-normalised, as every backbone here was trained."""
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    return (x - mean) / std


def to_tensor(im: Image.Image) -> torch.Tensor:
    """uint8 HWC PIL image -> normalised float CHW tensor (ImageNet statistics)."""
    return normalize(to_unit(im))


class FrameDataset(torch.utils.data.Dataset):
    """Frames resized to a fixed size for descriptor extraction. With ``skip_bad`` an
    undecodable file yields a zero image and ``ok=False`` so the caller can drop and count it;
    otherwise it raises naming the file."""

    def __init__(self, frames: list[Path], size: tuple[int, int], skip_bad: bool = False, crop_ratio: float = 1.0):
        self.frames = list(frames)
        self.size = tuple(size)
        self.skip_bad = skip_bad
        self.crop_ratio = crop_ratio

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int):
        try:
            return to_tensor(load_rgb(self.frames[i], self.size, self.crop_ratio)), i, True
        except BadImageError:
            if not self.skip_bad:
                raise
            return torch.zeros(3, *self.size), i, False
