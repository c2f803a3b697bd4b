"""What each optimiser step sees, decided up front and reproducible from (seed, stage, epoch, step).

A ``StepPlan`` lists, for every step of an epoch, the retrieval pairs and the distillation
frames or clips of this rank, and the frame keys (traversal, frame id, position) from which
the retrieval loss masks each anchor's in-batch near-duplicates. ``StepBatches`` turns step ``s`` of a plan into tensors, seeding
every random augmentation from the step itself, so a run resumed at step ``s`` (or prepared by
any data-loader worker) sees exactly the images an uninterrupted run would have seen.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from adapt.augment.lowlight import LowLight
from adapt.data.images import load_rgb, normalize, to_unit
from adapt.errors import AdaptError


@dataclass(frozen=True)
class FrameKeys:
    """What InfoNCE's near-duplicate mask needs to know of each training frame."""

    traversal: np.ndarray  # (N,) index of the frame's traversal
    ids: np.ndarray  # (N,) frame id in the full traversal (the positive window counts these)
    positions: np.ndarray | None  # (N, 2) metres, NaN rows for traversals without; None if none has


@dataclass(frozen=True)
class StepPlan:
    retrieval: list[list[tuple[int, int]]] | None  # per step: (anchor, positive) frame indices
    distill: list[np.ndarray] | None  # per step: (B,) frame indices or (B, clip_len) clips
    seed: int  # mixes into every augmentation seed, with stage, epoch, step and rank
    stage: int
    epoch: int
    rank: int
    keys: FrameKeys  # of the frames that the retrieval pairs index

    def __len__(self) -> int:
        return len(self.retrieval if self.retrieval is not None else self.distill)

    def step_seed(self, step: int) -> int:
        return int(np.random.SeedSequence([self.seed, self.stage, self.epoch, step, self.rank]).generate_state(1)[0])


class StepBatches(torch.utils.data.Dataset):
    """Item ``s`` is the whole batch of step ``s`` of ``plan`` (use with ``batch_size=None``).

    ``frames`` are the training frames (all traversals' train blocks, concatenated);
    ``retrieval_size``/``crop_ratio`` give the deterministic retrieval transform (resize and
    centre crop, as at evaluation); ``multicrop`` is the distillation method's ``crops``
    (``adapt.training.distill``); ``load_retrieval_images=False`` skips the retrieval images when the
    loop reads frozen backbone features from a cache instead.
    """

    def __init__(
        self,
        plan: StepPlan,
        frames: Sequence[Path],
        retrieval_size: tuple[int, int],
        crop_ratio: float = 1.0,
        multicrop: Callable | None = None,
        lowlight: LowLight | None = None,
        load_retrieval_images: bool = True,
        crop_source_side: int = 448,
        start: int = 0,
    ):
        self.plan, self.frames = plan, list(frames)
        self.size, self.crop_ratio = tuple(retrieval_size), crop_ratio
        self.multicrop, self.lowlight = multicrop, lowlight
        self.load_retrieval_images = load_retrieval_images
        self.crop_source_side = crop_source_side
        self.start = start

    def __len__(self) -> int:
        return len(self.plan) - self.start

    def _retrieval_image(self, i: int, g: torch.Generator) -> torch.Tensor:
        x = to_unit(load_rgb(self.frames[i], self.size, self.crop_ratio))
        return normalize(self.lowlight(x, g) if self.lowlight else x)

    def _crop_source(self, i: int) -> Image.Image:
        # crops only need this much resolution; decoding 960x540 frames smaller is much cheaper
        im = load_rgb(self.frames[i])
        scale = self.crop_source_side / min(im.size)
        if scale < 1:
            im = im.resize((round(im.width * scale), round(im.height * scale)), Image.BILINEAR)
        return im

    def __getitem__(self, item: int) -> dict:
        try:
            return self._batch(self.start + item)
        except AdaptError as e:
            if torch.utils.data.get_worker_info() is None:
                raise
            # raised in a worker, it would reach the training process as a RuntimeError that
            # carries the worker's traceback: hand it over instead, for the loop to raise
            return {"step": self.start + item, "error": e}

    def _batch(self, step: int) -> dict:
        seed = self.plan.step_seed(step)
        out: dict = {"step": step}
        g = torch.Generator().manual_seed(seed)
        if self.plan.retrieval is not None:
            pairs = np.asarray(self.plan.retrieval[step], dtype=np.int64)
            out["anchor_idx"], out["positive_idx"] = torch.from_numpy(pairs[:, 0]), torch.from_numpy(pairs[:, 1])
            keys = self.plan.keys
            for name, idx in (("anchor", pairs[:, 0]), ("positive", pairs[:, 1])):
                out[f"{name}_traversal"] = torch.from_numpy(keys.traversal[idx])
                out[f"{name}_id"] = torch.from_numpy(keys.ids[idx])
                if keys.positions is not None:
                    out[f"{name}_pos"] = torch.from_numpy(keys.positions[idx])
            if self.load_retrieval_images:
                out["anchor"] = torch.stack([self._retrieval_image(i, g) for i in pairs[:, 0]])
                out["positive"] = torch.stack([self._retrieval_image(i, g) for i in pairs[:, 1]])
        if self.plan.distill is not None:
            # torchvision's random transforms draw from torch's global generator: fork it so
            # the crops depend on this step's seed only, whichever process prepares them
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                views = [self.multicrop(self._sample(entry)) for entry in self.plan.distill[step]]
            n_t, n_s = len(views[0][0]), len(views[0][1])
            out["teacher"] = [torch.stack([v[0][j] for v in views]) for j in range(n_t)]
            out["student"] = [torch.stack([v[1][j] for v in views]) for j in range(n_s)]
        return out

    def _sample(self, entry):
        if np.ndim(entry) == 0:
            return self._crop_source(int(entry))
        return [self._crop_source(int(i)) for i in entry]
