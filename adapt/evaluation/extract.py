"""Batched descriptor extraction with an on-disk cache.

The cache key covers everything that determines a descriptor: the model's weights
fingerprint, the input size, the precision, the bad-image policy and the exact frame files
(path, size, mtime), so re-evaluating an unchanged model reads the descriptors back instead
of running the ViT. An entry is trusted only when its stored frame count, frame names and
checksum match; anything else is recomputed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from adapt.data.images import FrameDataset, load_rgb
from adapt.errors import BadImageError
from adapt.models.inference import CompileCache, inference_forward
from adapt.utils.console import progress_bar
from adapt.utils.device import resolve_precision
from adapt.utils.io import atomic_path

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExtractOptions:
    size: tuple[int, int]  # network input (height, width)
    batch_size: int = 32
    device: torch.device = torch.device("cpu")
    precision: str = "auto"  # resolved for device on construction (adapt.utils.device.resolve_precision)
    num_workers: int = 0
    skip_bad: bool = False
    crop_ratio: float = 1.0
    cache_dir: str | None = None
    compile: bool = False  # torch.compile the backbone (see inference_forward)
    compiled: CompileCache = field(default_factory=CompileCache, compare=False, repr=False)  # for compile

    def __post_init__(self):
        # the cache key holds the precision that ran, never "auto"
        object.__setattr__(self, "precision", resolve_precision(self.precision, self.device))


# bump when inference_forward's arithmetic changes (bf16 weights instead of autocast was 2):
# descriptors of the same weights then differ in their last bits and may flip a near-tie;
# and when the eval transform changes (3: aspect-keeping resize and centre crop, no squash)
FORWARD_VERSION = 3


def frame_stamp(frame) -> bytes:
    """What identifies one frame file's content for a cache: resolved path, size and mtime.
    The path goes in as the file system's bytes, so a name that is not UTF-8 still hashes."""
    path = Path(frame).resolve()
    st = path.stat()
    return os.fsencode(path) + f"|{st.st_size}|{st.st_mtime_ns}\n".encode()


def cache_key(fingerprint: str, frames, size, precision: str, crop_ratio: float = 1.0, skip_bad: bool = False, batch_size: int | None = None) -> str:
    """``batch_size`` only for a model whose descriptors depend on their batch
    (``batch_dependent``); the frames' order is in the key for every model."""
    fields = {
        "model": fingerprint,
        "size": list(size),
        "crop": crop_ratio,
        "precision": precision,
        "forward": FORWARD_VERSION,
        "torch": torch.__version__,
        # an entry written under on_bad_image=skip holds zero rows for the frames it skipped:
        # an ``error`` run must decode them again and fail, not read that entry back
        "on_bad_image": "skip" if skip_bad else "error",
    }
    if batch_size is not None:
        fields["batch"] = batch_size
    h = hashlib.sha1()
    h.update(json.dumps(fields).encode())
    for f in frames:
        h.update(frame_stamp(f))
    return h.hexdigest()


def batch_dependent(model: torch.nn.Module) -> bool:
    """Whether the model's eval-mode descriptor of an image depends on the other images of its
    forward batch (CriSALAD under ``head.crisalad.eval_cross_image``)."""
    return bool(getattr(getattr(model, "head", None), "eval_cross_image", False))


def _checksum(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).view(np.uint8).ravel())
    return h.hexdigest()


def _frame_names(frames) -> np.ndarray:
    return np.array([os.fsencode(Path(f).resolve()) for f in frames], dtype=np.bytes_)


def save_cache_entry(path: Path, frames, desc: np.ndarray, ok: np.ndarray) -> None:
    """The descriptors with what ``read_cache_entry`` verifies: the frame count, the frames'
    names, the skipped frames (``ok``) and a checksum of the arrays."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, desc=desc, ok=ok, count=np.int64(len(frames)), frames=_frame_names(frames), checksum=np.array(_checksum(desc, ok)))


def read_cache_entry(path: Path, frames, skip_bad: bool) -> tuple[np.ndarray, np.ndarray] | None:
    """(desc, ok) of a cache entry that is complete and belongs to ``frames``, else None with a
    warning saying why: the key alone is no proof (a stale, truncated or tampered entry)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            desc, ok, count, names, checksum = (z[k] for k in ("desc", "ok", "count", "frames", "checksum"))
    except Exception as e:  # noqa: BLE001 - whatever is wrong with the file, it is recomputed
        return _reject(path, f"unreadable ({type(e).__name__})")
    n = len(frames)
    if int(count) != n or desc.ndim != 2 or len(desc) != n or ok.shape != (n,) or ok.dtype != bool:
        return _reject(path, f"holds {len(desc)} descriptors for {int(count)} frames, not the {n} asked for")
    if names.shape != (n,) or (names != _frame_names(frames)).any():
        return _reject(path, "lists other frames")
    if str(checksum) != _checksum(desc, ok):
        return _reject(path, "checksum mismatch")
    if not skip_bad and not ok.all():
        return _reject(path, "skipped frames, and on_bad_image is 'error'")
    return desc, ok


def _reject(path: Path, reason: str) -> None:
    log.warning("descriptor cache %s %s: recomputing", path, reason)
    return None


@torch.no_grad()
def extract_descriptors(
    model: torch.nn.Module, frames, opts: ExtractOptions, *, fingerprint: str | None = None, desc: str = "extract"
) -> tuple[np.ndarray, np.ndarray]:
    """(N, D) float32 descriptors and an (N,) bool mask of frames that decoded.

    The frames go through the model ``opts.batch_size`` at a time in their order, the last
    batch shorter: for a ``batch_dependent`` model these batches are what each image attends
    across, so batch size and order are part of the cache key, and an undecodable frame under
    ``skip_bad`` is left out of its batch (its row stays zero) rather than attended to."""
    coupled = batch_dependent(model)
    cache_file = None
    if opts.cache_dir:
        fingerprint = fingerprint or model.fingerprint()
        key = cache_key(fingerprint, frames, opts.size, opts.precision, opts.crop_ratio, opts.skip_bad, opts.batch_size if coupled else None)
        cache_file = Path(opts.cache_dir) / f"{key}.npz"
        cached = read_cache_entry(cache_file, frames, opts.skip_bad) if cache_file.is_file() else None
        if cached is not None:
            log.info("%s: %d descriptors from cache %s", desc, len(cached[0]), cache_file.name)
            return cached
    model.eval().to(opts.device)
    forward = inference_forward(model, opts.device, opts.precision, opts.compile, fingerprint, opts.compiled, opts.batch_size)
    # workers flag a bad frame instead of raising: a worker's exception reaches this process
    # as a RuntimeError carrying the worker's traceback, not as the one-line BadImageError
    loader = torch.utils.data.DataLoader(
        FrameDataset(frames, opts.size, skip_bad=True, crop_ratio=opts.crop_ratio),
        batch_size=opts.batch_size,
        num_workers=opts.num_workers,
        pin_memory=opts.device.type == "cuda",
    )
    chunks, oks = [], []
    for images, index, ok in progress_bar(loader, desc=desc, unit="batch", leave=False):
        if not opts.skip_bad and not ok.all():
            bad = frames[int(index[~ok][0])]
            load_rgb(bad, opts.size, opts.crop_ratio)  # raises, naming the file and why
            raise BadImageError(bad, "undecodable in the loader, decodable on a second read (changed while read?)")
        if coupled and not ok.all():
            d = torch.zeros(len(images), model.head.out_dim())
            if ok.any():
                d[ok] = forward(images[ok].to(opts.device, non_blocking=True)).float().cpu()
        else:
            d = forward(images.to(opts.device, non_blocking=True))
        chunks.append(d.float().cpu().numpy())
        oks.append(ok.numpy())
    desc_arr, ok_arr = np.concatenate(chunks), np.concatenate(oks).astype(bool)
    if cache_file is not None:
        save_cache_entry(cache_file, frames, desc_arr, ok_arr)
    return desc_arr, ok_arr
