"""The model ``adapt.load`` returns: a VPRModel that knows its own preprocessing
(``.transform``) and gives descriptors of images directly (``.describe``)."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

from adapt.data.decode import fit_to, to_rgb
from adapt.data.images import load_rgb, to_unit
from adapt.errors import DataError
from adapt.models.inference import inference_forward
from adapt.models.vpr import VPRModel
from adapt.utils.device import resolve_precision


class Preprocess:
    """The evaluation transform: an image (a file, a PIL image, or a uint8 H x W [x 3] array)
    -> the normalised (3, H, W) float tensor the network takes. A file goes through the very
    decoder evaluation uses (``load_rgb``, JPEG draft mode included), so its descriptor is the
    one ``adapt eval`` and ``adapt route map`` compute."""

    def __init__(self, size: tuple[int, int], crop_ratio: float = 1.0, mean=(0.485, 0.456, 0.406), std=(0.229, 0.224, 0.225)):
        self.size = (int(size[0]), int(size[1]))
        self.crop_ratio = float(crop_ratio)
        self.mean = torch.tensor(mean, dtype=torch.float32).view(3, 1, 1)
        self.std = torch.tensor(std, dtype=torch.float32).view(3, 1, 1)

    def image(self, image) -> Image.Image:
        """``image`` decoded, resized with its aspect ratio kept and centre-cropped to ``size``."""
        if isinstance(image, (str, os.PathLike)):
            return load_rgb(Path(image), self.size, self.crop_ratio)
        if isinstance(image, np.ndarray):
            if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
                raise DataError(f"an image array must be uint8 H x W or H x W x 1|3|4, got {image.dtype} {image.shape}")
            image = Image.fromarray(image[..., 0] if image.ndim == 3 and image.shape[2] == 1 else image)
        if not isinstance(image, Image.Image):
            raise DataError(f"not an image: a {type(image).__name__} (give a file path, a PIL image or a uint8 array)")
        return fit_to(to_rgb(image), self.size, self.crop_ratio)

    def __call__(self, image) -> torch.Tensor:
        return (to_unit(self.image(image)) - self.mean) / self.std

    def __repr__(self) -> str:
        return f"Preprocess(size={self.size}, crop_ratio={self.crop_ratio})"


class AdaptedModel(VPRModel):
    """``model(batch)`` -> descriptors of normalised (B, 3, H, W) images, as every VPRModel;
    ``model.transform(image)`` -> one such image; ``model.describe(images)`` -> (N, D) float32
    unit-norm numpy descriptors, run as evaluation runs them (a bf16 copy of the backbone
    under ``precision="bf16"``, the head in fp32; ``auto`` is bf16 where the device multiplies
    it natively, else fp32)."""

    def __init__(
        self, model: VPRModel, transform: Preprocess, *, precision: str = "auto", batch_size: int = 32, checkpoint_sha1: str = "", info: dict | None = None
    ):
        super().__init__(model.backbone, model.head)
        self.transform = transform
        self.precision = precision
        self.batch_size = batch_size
        # the sha1 of the model.pt read: what a route's map is tied to
        self.checkpoint_sha1 = checkpoint_sha1
        self.info = dict(info or {})
        self._forward = (None, None)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def _weights_key(self) -> tuple:
        # a parameter's _version counts its in-place writes (optimiser steps, load_state_dict)
        return (str(self.device), self.precision, *((p.data_ptr(), p._version) for p in self.parameters()))

    def descriptor_fn(self):
        """``batch -> (B, D) float32 numpy`` for normalised image batches: the inference copy
        of the backbone is made once and reused until the weights, device or precision change."""
        key = self._weights_key()
        if self._forward[0] != key:
            self.eval()
            forward = inference_forward(VPRModel(self.backbone, self.head), self.device, resolve_precision(self.precision, self.device))

            @torch.no_grad()
            def describe_batch(batch: torch.Tensor) -> np.ndarray:
                out = forward(batch.to(self.device, non_blocking=True))
                return F.normalize(out.float(), dim=-1).cpu().numpy()

            self._forward = (key, describe_batch)
        return self._forward[1]

    def describe(self, images, batch_size: int | None = None) -> np.ndarray:
        """(N, D) float32 L2-normalised descriptors of ``images``: a normalised (N, 3, H, W)
        tensor (``transform``'s output stacked), or one image or a list of images (file
        paths, PIL images, uint8 arrays), each put through ``transform``."""
        describe_batch = self.descriptor_fn()
        if isinstance(images, torch.Tensor):
            if images.ndim != 4 or images.shape[1] != 3:
                raise DataError(f"describe: a tensor must be a (N, 3, H, W) batch of transformed images, got {tuple(images.shape)}")
            batches: Iterable[torch.Tensor] = images.split(batch_size or self.batch_size)
        else:
            items = [images] if isinstance(images, (str, os.PathLike, Image.Image, np.ndarray)) else list(images)
            step = batch_size or self.batch_size
            batches = (torch.stack([self.transform(x) for x in items[i : i + step]]) for i in range(0, len(items), step))
        chunks = [describe_batch(b) for b in batches]
        return np.concatenate(chunks) if chunks else np.zeros((0, self.head.out_dim()), np.float32)
