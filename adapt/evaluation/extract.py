"""Batched descriptor extraction with an on-disk cache.

The cache key covers everything that determines a descriptor: the model's weights
fingerprint, the input size, the precision and the exact frame files (path, size, mtime),
so re-evaluating an unchanged model reads the descriptors back instead of running the ViT.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from adapt.data.images import FrameDataset
from adapt.utils.device import autocast
from adapt.utils.io import atomic_path

log = logging.getLogger(__name__)


def cache_key(fingerprint: str, frames, size, precision: str, crop_ratio: float = 1.0) -> str:
    h = hashlib.sha1()
    h.update(json.dumps({"model": fingerprint, "size": list(size), "crop": crop_ratio, "precision": precision}).encode())
    for f in frames:
        st = Path(f).stat()
        h.update(f"{Path(f).resolve()}|{st.st_size}|{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def inference_forward(model: torch.nn.Module, device: torch.device, precision: str):
    """``images -> descriptors`` for evaluation.

    Under bf16 the backbone runs on a bf16 copy of its weights rather than under autocast:
    autocast re-casts every activation around each LayerNorm and Linear, about a fifth of a
    ViT-S forward on CPU (reports/bench/compute.md). The head stays in its own precision
    under autocast, so Sinkhorn and VLAD assignments keep their fp32 arithmetic.
    """
    if precision != "bf16" or not hasattr(model, "backbone"):
        def forward(images):
            with autocast(device, precision):
                return model(images)

        return forward
    backbone = copy.deepcopy(model.backbone).to(device=device, dtype=torch.bfloat16)

    def forward(images):
        cls, patches, grid = backbone(images.to(torch.bfloat16))
        with autocast(device, precision):
            return model.head(patches.float(), cls.float(), grid)

    return forward


@torch.no_grad()
def extract_descriptors(
    model: torch.nn.Module,
    frames,
    size: tuple[int, int],
    *,
    batch_size: int = 32,
    device: torch.device = torch.device("cpu"),
    precision: str = "bf16",
    num_workers: int = 0,
    skip_bad: bool = False,
    crop_ratio: float = 1.0,
    cache_dir: str | Path | None = None,
    fingerprint: str | None = None,
    desc: str = "extract",
) -> tuple[np.ndarray, np.ndarray]:
    """(N, D) float32 descriptors and an (N,) bool mask of frames that decoded."""
    cache_file = None
    if cache_dir:
        fingerprint = fingerprint or model.fingerprint()
        cache_file = Path(cache_dir) / f"{cache_key(fingerprint, frames, size, precision, crop_ratio)}.npz"
        if cache_file.is_file():
            with np.load(cache_file, allow_pickle=False) as z:
                log.info("%s: %d descriptors from cache %s", desc, len(z["desc"]), cache_file.name)
                return z["desc"], z["ok"]
    model.eval().to(device)
    forward = inference_forward(model, device, precision)
    loader = torch.utils.data.DataLoader(
        FrameDataset(frames, size, skip_bad=skip_bad, crop_ratio=crop_ratio),
        batch_size=batch_size,
        num_workers=num_workers,
        pin_memory=device.type == "cuda",
    )
    chunks, oks = [], []
    for images, _, ok in tqdm(loader, desc=desc, unit="batch", leave=False):
        d = forward(images.to(device, non_blocking=True))
        chunks.append(d.float().cpu().numpy())
        oks.append(ok.numpy())
    desc_arr, ok_arr = np.concatenate(chunks), np.concatenate(oks).astype(bool)
    if cache_file is not None:
        with atomic_path(cache_file) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, desc=desc_arr, ok=ok_arr)
    return desc_arr, ok_arr
