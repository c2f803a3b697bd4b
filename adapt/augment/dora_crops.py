"""DoRA's clip augmentation (``train.distill=dora``): one crop box for the whole clip, so an object
tracked through the frames stays where the teacher's attention found it, and per-frame local crops.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchvision import transforms
from torchvision.transforms import InterpolationMode, v2
from torchvision.transforms.v2 import functional as TF

from adapt.augment.multicrop import _blur
from adapt.data.images import IMAGENET_MEAN, IMAGENET_STD

# DoRA crops the clip to 300 px before its 224 px global crops
PRECROP_PER_GLOBAL = 300 / 224


class DoRAClipCrops:
    """``__call__(frames) -> (teacher_crops, student_crops)`` for a clip of T >= 1 equal-size
    frames: ``n_global`` tensors (T, 3, global_size, global_size) for the teacher (the student
    sees them masked) and ``n_local`` tensors (T, 3, local_size, local_size) for the student.

    As DoRA: the clip is first cropped with one random box of ``precrop_scale`` of its area and
    resized to ``precrop_size``; each global crop is one random box of ``global_scale`` of that,
    with one horizontal flip decision, shared by every frame of the clip; colour jitter (0.4,
    0.4, 0.2, 0.1; p 0.8), grayscale (p 0.2) and blur (p 0.1) are drawn per frame. Local crops
    draw their own box (``local_scale`` of the pre-crop) for every frame, with jitter, grayscale
    and blur (p 0.5) and no flip. No solarisation. Every draw comes from torch's generator.
    """

    skip_same_view = False

    def __init__(
        self,
        n_global: int = 1,
        n_local: int = 8,
        global_size: int = 224,
        local_size: int = 112,
        global_scale: tuple[float, float] = (0.4, 1.0),
        local_scale: tuple[float, float] = (0.05, 0.4),
        precrop_scale: tuple[float, float] = (0.2, 1.0),
        precrop_size: int | None = None,
        mean: tuple[float, float, float] = IMAGENET_MEAN,
        std: tuple[float, float, float] = IMAGENET_STD,
    ):
        if n_global < 1 or n_local < 0:
            raise ValueError(f"need n_global >= 1 and n_local >= 0, got {n_global} and {n_local}")
        self.n_global, self.n_local = n_global, n_local
        self.global_size, self.global_scale, self.precrop_scale = global_size, global_scale, precrop_scale
        self.precrop_size = precrop_size or round(global_size * PRECROP_PER_GLOBAL)
        self._to_uint8 = v2.Compose([v2.ToImage(), v2.ToDtype(torch.uint8, scale=True)])
        jitter = [
            v2.RandomApply([v2.ColorJitter(brightness=0.4, contrast=0.4, saturation=0.2, hue=0.1)], p=0.8),
            v2.RandomGrayscale(p=0.2),
        ]
        normalize = [v2.ToDtype(torch.float32, scale=True), v2.Normalize(mean, std)]
        self._global_photo = v2.Compose([*jitter, _blur(0.1), *normalize])
        local_crop = v2.RandomResizedCrop(local_size, scale=local_scale, interpolation=InterpolationMode.BICUBIC, antialias=True)
        self._local = v2.Compose([local_crop, *jitter, _blur(0.5), *normalize])

    def _clip_crop(self, clip: torch.Tensor, size: int, scale: tuple[float, float]) -> torch.Tensor:
        """One RandomResizedCrop box (default aspect range 3/4-4/3) applied to all frames."""
        top, left, h, w = transforms.RandomResizedCrop.get_params(clip[0], scale, (3 / 4, 4 / 3))
        return TF.resized_crop(clip, top, left, h, w, [size, size], interpolation=InterpolationMode.BILINEAR, antialias=True)

    def crop_clip(self, frames: Sequence) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The geometric part, as uint8: the pre-cropped clip (T, 3, P, P) that local crops come
        from, and the ``n_global`` global crops (T, 3, S, S), each one box and flip for all T."""
        clip = [self._to_uint8(f) for f in frames]
        if not clip or any(c.shape != clip[0].shape for c in clip):
            raise ValueError(f"a clip needs >= 1 frames of one size, got sizes {[tuple(c.shape[-2:]) for c in clip]}")
        pre = self._clip_crop(torch.stack(clip), self.precrop_size, self.precrop_scale)
        crops = []
        for _ in range(self.n_global):
            crop = self._clip_crop(pre, self.global_size, self.global_scale)
            crops.append(TF.horizontal_flip(crop) if torch.rand(()) < 0.5 else crop)
        return pre, crops

    def __call__(self, frames: Sequence) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        pre, crops = self.crop_clip(frames)
        teacher = [torch.stack([self._global_photo(frame) for frame in crop]) for crop in crops]
        student = [torch.stack([self._local(frame) for frame in pre]) for _ in range(self.n_local)]
        return teacher, student
