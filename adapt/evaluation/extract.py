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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from adapt.data.images import FrameDataset
from adapt.utils.device import autocast
from adapt.utils.io import atomic_path

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExtractOptions:
    size: tuple[int, int]  # network input (height, width)
    batch_size: int = 32
    device: torch.device = torch.device("cpu")
    precision: str = "bf16"
    num_workers: int = 0
    skip_bad: bool = False
    crop_ratio: float = 1.0
    cache_dir: str | None = None
    compile: bool = False  # torch.compile the backbone (see inference_forward)


# bump when inference_forward's arithmetic changes (bf16 weights instead of autocast was 2):
# descriptors of the same weights then differ in their last bits and may flip a near-tie;
# and when the eval transform changes (3: aspect-keeping resize and centre crop, no squash)
FORWARD_VERSION = 3


def cache_key(fingerprint: str, frames, size, precision: str, crop_ratio: float = 1.0) -> str:
    h = hashlib.sha1()
    h.update(json.dumps({
        "model": fingerprint, "size": list(size), "crop": crop_ratio, "precision": precision,
        "forward": FORWARD_VERSION, "torch": torch.__version__,
    }).encode())
    for f in frames:
        st = Path(f).stat()
        h.update(f"{Path(f).resolve()}|{st.st_size}|{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


# the one compiled backbone kept: freezing makes its weights constants of the graph, so it
# is valid only for the weights fingerprint, device and precision it was compiled for
_compiled: dict[tuple, torch.nn.Module] = {}


def _compiled_backbone(make_backbone, key: tuple) -> torch.nn.Module:
    """The graph compiled for ``key``; ``make_backbone()`` builds the module only on a miss."""
    if key not in _compiled:
        _compiled.clear()
        log.info("torch.compile of the backbone (inductor, weight freezing): the first batch compiles")
        _compiled[key] = torch.compile(make_backbone(), dynamic=False, options={"freezing": True})
    return _compiled[key]


def inference_forward(model: torch.nn.Module, device: torch.device, precision: str, compile: bool = False, fingerprint: str | None = None):
    """``images -> descriptors`` for evaluation, run under ``torch.no_grad``.

    Under bf16 the backbone runs on a bf16 copy of its weights rather than under autocast:
    autocast re-casts every activation around each LayerNorm and Linear, about a fifth of a
    ViT-S forward on CPU (reports/bench/compute.md). The head stays in its own precision
    under autocast, so Sinkhorn and VLAD assignments keep their fp32 arithmetic.

    ``compile`` runs the backbone through torch.compile with weight freezing, which prepacks
    the weights for oneDNN and fuses bias, GELU and the residual adds into the GEMMs, after
    5-15 s of compilation. On the 2-core AMX build machine it was 1.1-1.4x eager bf16 under
    glibc's default malloc but 0.93-1.17x once ``keep_freed_memory`` removed the page faults
    (reports/bench/compute.md), so it is off by default; the GPU figure is not measured yet.
    The compiled graph is reused for every traversal of these weights.
    """
    if not hasattr(model, "backbone") or (precision != "bf16" and not compile):
        def forward(images):
            with autocast(device, precision):
                return model(images)

        return forward
    dtype = torch.bfloat16 if precision == "bf16" else None

    def inference_copy():
        return copy.deepcopy(model.backbone).to(device=device, dtype=dtype)

    if compile:
        backbone = _compiled_backbone(inference_copy, (fingerprint or model.fingerprint(), str(device), precision))
    else:
        backbone = inference_copy()

    def forward(images):
        if dtype is None:
            with autocast(device, precision):
                cls, patches, grid = backbone(images)
        else:
            cls, patches, grid = backbone(images.to(dtype))
        with autocast(device, precision):
            return model.head(patches.float(), cls.float(), grid)

    return forward


@torch.no_grad()
def extract_descriptors(
    model: torch.nn.Module, frames, opts: ExtractOptions, *, fingerprint: str | None = None, desc: str = "extract"
) -> tuple[np.ndarray, np.ndarray]:
    """(N, D) float32 descriptors and an (N,) bool mask of frames that decoded."""
    cache_file = None
    if opts.cache_dir:
        fingerprint = fingerprint or model.fingerprint()
        cache_file = Path(opts.cache_dir) / f"{cache_key(fingerprint, frames, opts.size, opts.precision, opts.crop_ratio)}.npz"
        if cache_file.is_file():
            with np.load(cache_file, allow_pickle=False) as z:
                log.info("%s: %d descriptors from cache %s", desc, len(z["desc"]), cache_file.name)
                return z["desc"], z["ok"]
    model.eval().to(opts.device)
    forward = inference_forward(model, opts.device, opts.precision, opts.compile, fingerprint)
    loader = torch.utils.data.DataLoader(
        FrameDataset(frames, opts.size, skip_bad=opts.skip_bad, crop_ratio=opts.crop_ratio),
        batch_size=opts.batch_size,
        num_workers=opts.num_workers,
        pin_memory=opts.device.type == "cuda",
    )
    chunks, oks = [], []
    for images, _, ok in tqdm(loader, desc=desc, unit="batch", leave=False):
        n = len(images)
        if opts.compile and n < opts.batch_size:
            # the compiled graph has one static batch shape: pad the last batch, not recompile
            images = torch.cat([images, images.new_zeros(opts.batch_size - n, *images.shape[1:])])
        d = forward(images.to(opts.device, non_blocking=True))[:n]
        chunks.append(d.float().cpu().numpy())
        oks.append(ok.numpy())
    desc_arr, ok_arr = np.concatenate(chunks), np.concatenate(oks).astype(bool)
    if cache_file is not None:
        with atomic_path(cache_file) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, desc=desc_arr, ok=ok_arr)
    return desc_arr, ok_arr
