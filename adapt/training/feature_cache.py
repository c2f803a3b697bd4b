"""Frozen-backbone token cache: with the backbone frozen and the retrieval transform
deterministic, every frame's CLS and patch tokens are computed once, stored in fp16 (in memory
or in a memory-mapped file on disk), and head epochs never run the ViT again. A file on disk
is reused only when its record (frame count, frame names, shape, checksum) matches."""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path

import numpy as np
import torch

from adapt.data.images import FrameDataset
from adapt.evaluation.extract import FORWARD_VERSION, frame_stamp
from adapt.utils.console import progress_bar
from adapt.utils.device import autocast, resolve_precision
from adapt.utils.io import atomic_path, atomic_write_json

log = logging.getLogger(__name__)


def _record(path: Path) -> Path:
    return path.with_suffix(".json")


def _names(frames) -> list[str]:
    # surrogateescape keeps a name that is not UTF-8 representable in JSON, one-to-one
    return [os.fsdecode(os.fsencode(Path(f).resolve())) for f in frames]


def _sha256(array: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(array).view(np.uint8).ravel()).hexdigest()


def _entry_matches(path: Path, frames, shape) -> bool:
    """Whether the token file at ``path`` is the complete entry for ``frames``: its record
    names the same frame count, frames and shape, and the bytes have the recorded checksum."""
    why = None
    try:
        rec = json.loads(_record(path).read_text())
    except (OSError, ValueError) as e:
        why = f"has no readable record ({type(e).__name__})"
    else:
        if not isinstance(rec, dict) or rec.get("frames") != len(frames) or rec.get("shape") != list(shape):
            why = f"record does not describe {len(frames)} frames of tokens {list(shape)}"
        elif rec.get("names") != _names(frames):
            why = "record lists other frames"
        elif path.stat().st_size != np.prod(shape) * 2 or rec.get("sha256") != _sha256(np.fromfile(path, dtype=np.float16)):
            why = "checksum mismatch"
    if why:
        log.warning("token cache %s %s: recomputing", path, why)
    return why is None


class FeatureCache:
    def __init__(self, tokens: np.ndarray | torch.Tensor, grid: tuple[int, int]):
        self.tokens = tokens  # (N, 1 + h*w, C) fp16: CLS first, then the patch grid
        self.grid = grid

    def get(self, index: torch.Tensor, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
        """(cls (B, C), patches (B, h*w, C)) as float32 for the frames at ``index``."""
        rows = self.tokens[index.numpy()] if isinstance(self.tokens, np.ndarray) else self.tokens[index]
        x = torch.as_tensor(rows).to(device=device, dtype=torch.float32)
        return x[:, 0], x[:, 1:]

    @classmethod
    @torch.no_grad()
    def build(
        cls,
        backbone: torch.nn.Module,
        frames: list[Path],
        size: tuple[int, int],
        *,
        crop_ratio: float = 1.0,
        device: torch.device = torch.device("cpu"),
        precision: str = "auto",
        batch_size: int = 32,
        disk_dir: str | Path | None = None,
        fingerprint: str = "",
    ) -> FeatureCache:
        h, w = backbone.grid(*size)
        shape = (len(frames), 1 + h * w, backbone.embed_dim)
        precision = resolve_precision(precision, device)
        path = None
        if disk_dir:
            key = hashlib.sha1(json.dumps([fingerprint, list(size), crop_ratio, precision, FORWARD_VERSION]).encode())
            for f in frames:
                key.update(frame_stamp(f))
            path = Path(disk_dir) / f"{key.hexdigest()}.f16"
            if path.is_file() and _entry_matches(path, frames, shape):
                return cls(np.memmap(path, dtype=np.float16, mode="r", shape=shape), (h, w))
        backbone.eval().to(device)
        loader = torch.utils.data.DataLoader(FrameDataset(frames, size, crop_ratio=crop_ratio), batch_size=batch_size)
        chunks = []
        for images, _, _ in progress_bar(loader, desc="feature cache", unit="batch", leave=False):
            with autocast(device, precision):
                c, p, _ = backbone(images.to(device))
            chunks.append(torch.cat([c[:, None], p], 1).to(torch.float16).cpu())
        tokens = torch.cat(chunks)
        if path is None:
            return cls(tokens, (h, w))
        array = tokens.numpy()
        with atomic_path(path) as tmp:
            array.tofile(tmp)
        # written after the tokens: an entry without its record is never trusted
        atomic_write_json(_record(path), {"frames": len(frames), "names": _names(frames), "shape": list(shape), "sha256": _sha256(array)})
        return cls(np.memmap(path, dtype=np.float16, mode="r", shape=shape), (h, w))


@torch.no_grad()
def init_head_from_features(head, backbone, frames, size, crop_ratio, device, precision, max_frames: int = 256) -> None:
    """Fit a VLAD vocabulary / NetVLAD centroids on patch tokens of (up to) ``max_frames``
    evenly spaced training frames, as AnyLoc builds its map-specific vocabulary."""
    pick = np.unique(np.linspace(0, len(frames) - 1, min(max_frames, len(frames))).round().astype(int))
    cache = FeatureCache.build(backbone, [frames[i] for i in pick], size, crop_ratio=crop_ratio, device=device, precision=precision)
    patches = torch.as_tensor(cache.tokens[:, 1:]).float().reshape(-1, cache.tokens.shape[-1])
    head.init_from_features(patches)
