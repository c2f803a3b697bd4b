"""Run an ``adapt export`` folder: images -> (N, D) float32 unit descriptors, with the
preprocessing its ``model.json`` describes, on the runtime its format names
(``adapt.deploy.runtimes``). No PyTorch here:
decoding and resizing are PIL (``adapt.data.decode``), normalisation is numpy, so a robot
needs only the export, the ``[deploy]`` extra and a route's map.

    model = ExportedModel("routes/NAME/export/openvino")
    desc = model.describe(["frame.jpg", pil_image])          # (2, model.dim), rows of norm 1
    desc, ok = model.extract(files, skip_bad=True)           # as extract_descriptors does
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from adapt.data.decode import fit_to, load_rgb, to_rgb
from adapt.deploy.runtimes import RUNTIMES
from adapt.errors import AdaptError, BadImageError, ConfigError, DataError
from adapt.utils.confine import check_name
from adapt.utils.io import first_line, read_json_object

EXPORT_VERSION = 1  # model.json's layout; a reader refuses a newer one
PRECISIONS = ("default", "f32")  # the runtime's own choice (OpenVINO CPU: bf16 where AMX has it), or fp32


def read_export(folder: str | Path) -> dict:
    """An export's ``model.json``, checked for what the runtime reads; DataError naming it."""
    path = Path(folder) / "model.json"
    if not path.is_file():
        raise DataError(f"{folder}: not an adapt export (no model.json); write one with `adapt export RUN_OR_ROUTE --format openvino`")
    meta = read_json_object(path)
    version = meta.get("adapt_export")
    if not isinstance(version, int) or version > EXPORT_VERSION:
        raise DataError(f"{path}: adapt_export {version!r} is not an export layout this adapt reads (1..{EXPORT_VERSION})")
    if meta.get("format") not in RUNTIMES:
        raise DataError(f"{path}: format {meta.get('format')!r}; valid: {', '.join(RUNTIMES)}")
    try:
        pre = Preprocessing.of(meta)
        int(meta["descriptor"]["dim"])
        if len(pre.size) != 2 or len(pre.mean) != 3 or len(pre.std) != 3:
            raise ValueError("size needs (height, width), mean and std 3 channels each")
        # the model file lies in the export's folder: a path in model.json reads nothing else
        check_name(meta["file"], "file")
    except (KeyError, TypeError, ValueError, AdaptError) as e:
        raise DataError(f"{path}: incomplete or malformed ({type(e).__name__}: {first_line(e)})") from None
    return meta


@dataclass(frozen=True)
class Preprocessing:
    """A file or a decoded PIL image -> (3, H, W) float32, as ``adapt.data.images.to_tensor``
    of ``load_rgb`` gives it to the torch model: resized to cover, centre-cropped, scaled to
    [0, 1], mean/std normalised."""

    size: tuple[int, int]  # (height, width)
    crop_ratio: float
    mean: tuple[float, float, float]
    std: tuple[float, float, float]

    @classmethod
    def of(cls, meta: dict) -> Preprocessing:
        pre = meta["preprocessing"]
        return cls(tuple(int(s) for s in pre["size"]), float(pre["crop_ratio"]), tuple(pre["mean"]), tuple(pre["std"]))

    def __call__(self, image: str | Path | Image.Image) -> np.ndarray:
        if isinstance(image, Image.Image):
            im = fit_to(to_rgb(image), self.size, self.crop_ratio)
        else:
            im = load_rgb(Path(image), self.size, self.crop_ratio)
        x = np.asarray(im, dtype=np.uint8).transpose(2, 0, 1).astype(np.float32) / np.float32(255)
        mean, std = (np.asarray(v, dtype=np.float32).reshape(3, 1, 1) for v in (self.mean, self.std))
        return (x - mean) / std


class ExportedModel:
    """An export loaded for inference on the CPU. ``precision="f32"`` asks OpenVINO for fp32
    arithmetic (its CPU plugin otherwise picks bf16 on AMX machines); ONNX Runtime always runs
    the graph's fp32. ``threads`` caps the runtime's threads (default: all cores)."""

    def __init__(self, folder: str | Path, *, precision: str = "default", threads: int | None = None):
        if precision not in PRECISIONS:
            raise ConfigError(f"precision {precision!r}; valid: {', '.join(PRECISIONS)}")
        self.folder = Path(folder)
        self.meta = read_export(self.folder)
        self.preprocess = Preprocessing.of(self.meta)
        self.size = self.preprocess.size  # (height, width)
        self.dim = int(self.meta["descriptor"]["dim"])
        fmt, file = self.meta["format"], self.folder / self.meta["file"]
        if not file.is_file():
            raise DataError(f"{self.folder}: model.json names {self.meta['file']}, which is missing")
        try:
            self._run = RUNTIMES[fmt](file, precision, threads)
        except AdaptError:
            raise
        except Exception as e:  # noqa: BLE001 - ONNX Runtime's load errors derive from Exception only
            raise DataError(f"{file}: cannot load the {fmt} model ({first_line(e)})") from None
        self.precision: str = self._run.precision  # what the runtime computes in

    @property
    def source(self) -> dict:
        """Where the weights came from: run dir or route, config and checkpoint sha1."""
        return self.meta["source"]

    @property
    def transform(self) -> Preprocessing:
        """One image -> (3, H, W) float32: what ``adapt.Localizer`` decodes ahead with."""
        return self.preprocess

    @property
    def checkpoint_sha1(self) -> str | None:
        """The sha1 of the ``model.pt`` exported (None off the shelf): a route's map must match it."""
        return self.source.get("checkpoint_sha1")

    def forward(self, batch: np.ndarray) -> np.ndarray:
        """(N, 3, H, W) preprocessed float32 -> (N, D) float32 descriptors."""
        batch = np.ascontiguousarray(batch, dtype=np.float32)
        if batch.ndim != 4 or batch.shape[1:] != (3, *self.size):
            raise ValueError(f"expected a (N, 3, {self.size[0]}, {self.size[1]}) batch, got {batch.shape}")
        return np.asarray(self._run(batch), dtype=np.float32)

    def extract(self, images: Sequence, batch_size: int = 32, skip_bad: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(N, D) descriptors and an (N,) bool mask of the images that decoded. With ``skip_bad``
        an unreadable file gets a zero row and ``ok=False``; otherwise it raises naming it."""
        if batch_size < 1:
            raise ConfigError(f"batch_size: must be >= 1, got {batch_size}")
        desc = np.zeros((len(images), self.dim), dtype=np.float32)
        ok = np.ones(len(images), dtype=bool)
        for start in range(0, len(images), batch_size):
            rows, arrays = [], []
            for i, image in enumerate(images[start : start + batch_size], start):
                try:
                    arrays.append(self.preprocess(image))
                    rows.append(i)
                except BadImageError:
                    if not skip_bad:
                        raise
                    ok[i] = False
            if arrays:
                desc[rows] = self.forward(np.stack(arrays))
        return desc, ok

    def describe(self, images: Sequence | np.ndarray, batch_size: int = 32) -> np.ndarray:
        """(N, D) float32 descriptors of files or PIL images (an unreadable one raises), or of
        an (N, 3, H, W) batch that ``transform`` already made."""
        if isinstance(images, np.ndarray) and images.ndim == 4:
            return self.forward(images)
        return self.extract(images, batch_size)[0]
