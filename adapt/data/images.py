"""Image files: listing in natural order, decoding with clear errors, and the eval transform."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import torch
from PIL import Image

# decoding and resizing need no torch (adapt.deploy.runtime uses them without it)
from adapt.data.decode import IMAGENET_MEAN, IMAGENET_STD, cover_size, load_rgb  # noqa: F401
from adapt.errors import BadImageError, DataError

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".ppm", ".tif", ".tiff", ".webp")


def natural_key(path: Path) -> list:
    """Sort key that puts Image2 before Image10."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def list_images(folder: Path) -> list[Path]:
    """Image files directly in ``folder``, in natural order; a missing folder is an error."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"folder not found: {folder}")
    return sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTS and p.is_file()), key=natural_key)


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
