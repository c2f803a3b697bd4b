"""Frozen-backbone token cache: with the backbone frozen and the retrieval transform
deterministic, every frame's CLS and patch tokens are computed once, stored in fp16 (in memory
or in a memory-mapped file on disk), and head epochs never run the ViT again."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from adapt.data.images import FrameDataset
from adapt.evaluation.extract import FORWARD_VERSION
from adapt.utils.device import autocast
from adapt.utils.io import atomic_path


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
        precision: str = "bf16",
        batch_size: int = 32,
        disk_dir: str | Path | None = None,
        fingerprint: str = "",
    ) -> FeatureCache:
        h, w = backbone.grid(*size)
        shape = (len(frames), 1 + h * w, backbone.embed_dim)
        path = None
        if disk_dir:
            key = hashlib.sha1(json.dumps([fingerprint, list(size), crop_ratio, precision, FORWARD_VERSION, [str(f) for f in frames]]).encode())
            path = Path(disk_dir) / f"{key.hexdigest()}.f16"
            if path.is_file() and path.stat().st_size == np.prod(shape) * 2:
                return cls(np.memmap(path, dtype=np.float16, mode="r", shape=shape), (h, w))
        backbone.eval().to(device)
        loader = torch.utils.data.DataLoader(FrameDataset(frames, size, crop_ratio=crop_ratio), batch_size=batch_size)
        chunks = []
        for images, _, _ in tqdm(loader, desc="feature cache", unit="batch", leave=False):
            with autocast(device, precision):
                c, p, _ = backbone(images.to(device))
            chunks.append(torch.cat([c[:, None], p], 1).to(torch.float16).cpu())
        tokens = torch.cat(chunks)
        if path is None:
            return cls(tokens, (h, w))
        with atomic_path(path) as tmp:
            tokens.numpy().tofile(tmp)
        return cls(np.memmap(path, dtype=np.float16, mode="r", shape=shape), (h, w))
