"""DINO's multi-crop augmentation: a few large global crops (teacher and student) and many
small local crops (student only)."""

from __future__ import annotations

import torch
from torchvision.transforms import InterpolationMode, v2

from adapt.data.images import IMAGENET_MEAN, IMAGENET_STD

# covers +-3 sigma at DINO's largest blur radius (2 px), whatever the crop size
_BLUR_KERNEL = 13


def _blur(p: float) -> v2.Transform:
    return v2.RandomApply([v2.GaussianBlur(_BLUR_KERNEL, sigma=(0.1, 2.0))], p=p)


class MultiCrop:
    """``__call__(image) -> (teacher_crops, student_crops)``: lists of normalised (3, s, s)
    float tensors. The teacher gets the ``n_global`` global crops, the student those same
    crops followed by ``n_local`` local crops, so a DINO loss must skip the pairs where
    student view i is teacher view i (``skip_same_view``).

    Photometric recipe as in DINO: flip, colour jitter (0.4, 0.4, 0.2, 0.1; p 0.8), grayscale
    (p 0.2); Gaussian blur always on the first global crop and with p 0.1 on the second, which
    alone may be solarised (p 0.2), further global crops alternating between the two; local
    crops blurred with p 0.5. Accepts PIL images or (3, H, W) tensors (uint8, or float in
    [0, 1]); the photometric steps run on uint8, where solarisation's threshold is 128.
    """

    skip_same_view = True

    def __init__(
        self,
        n_global: int = 2,
        n_local: int = 8,
        global_size: int = 224,
        local_size: int = 112,
        global_scale: tuple[float, float] = (0.4, 1.0),
        local_scale: tuple[float, float] = (0.05, 0.4),
        mean: tuple[float, float, float] = IMAGENET_MEAN,
        std: tuple[float, float, float] = IMAGENET_STD,
    ):
        if n_global < 1 or n_local < 0:
            raise ValueError(f"need n_global >= 1 and n_local >= 0, got {n_global} and {n_local}")
        self.n_global, self.n_local = n_global, n_local
        to_uint8 = v2.Compose([v2.ToImage(), v2.ToDtype(torch.uint8, scale=True)])
        flip_jitter = v2.Compose(
            [
                v2.RandomHorizontalFlip(p=0.5),
                v2.RandomApply([v2.ColorJitter(brightness=0.4, contrast=0.4, saturation=0.2, hue=0.1)], p=0.8),
                v2.RandomGrayscale(p=0.2),
            ]
        )
        normalize = v2.Compose([v2.ToDtype(torch.float32, scale=True), v2.Normalize(mean, std)])

        def crop(size: int, scale: tuple[float, float]) -> v2.Transform:
            return v2.RandomResizedCrop(size, scale=scale, interpolation=InterpolationMode.BICUBIC, antialias=True)

        self._global = [
            v2.Compose([to_uint8, crop(global_size, global_scale), flip_jitter, _blur(1.0), normalize]),
            v2.Compose([to_uint8, crop(global_size, global_scale), flip_jitter, _blur(0.1), v2.RandomSolarize(128, p=0.2), normalize]),
        ]
        self._local = v2.Compose([to_uint8, crop(local_size, local_scale), flip_jitter, _blur(0.5), normalize])

    def global_crop(self, image, i: int) -> torch.Tensor:
        """The i-th global crop's augmentation (DINO's two recipes, alternating)."""
        return self._global[i % 2](image)

    def local_crop(self, image) -> torch.Tensor:
        return self._local(image)

    def __call__(self, image) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        teacher = [self.global_crop(image, i) for i in range(self.n_global)]
        return teacher, teacher + [self.local_crop(image) for _ in range(self.n_local)]
