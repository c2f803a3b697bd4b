"""Loading backbone weights the real ways: timm pretrained tags through the Hugging Face hub
cache, and local DINO / DoRA / DINOv2 / timm checkpoints (.pth, .pt, .safetensors).

Nothing here unpickles arbitrary objects: ``torch.load(weights_only=True)`` with only
``argparse.Namespace`` admitted (DINO and DoRA store their ``args`` in the checkpoint).
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import sys
from pathlib import Path

import torch
from torch import nn

from adapt.errors import DataError

log = logging.getLogger(__name__)

# training-checkpoint entries that hold a model, in order of preference: DINO/DoRA evaluate
# the EMA teacher, which is also what they release
_MODEL_ENTRIES = ("teacher", "student", "model", "state_dict", "module")
_PREFIXES = ("module.", "backbone.", "encoder.")


def loud_warning(message: str) -> None:
    """A banner on stderr that a reader of the log cannot miss."""
    bar = "!" * 78
    print(f"\n{bar}\n!! WARNING: {message}\n{bar}\n", file=sys.stderr, flush=True)


def read_checkpoint(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """Tensors of a local checkpoint, unwrapped from DINO/DoRA training layouts."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"model.weights: checkpoint file not found: {path}")
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            obj = load_file(str(path), device="cpu")
        else:
            with torch.serialization.safe_globals([argparse.Namespace]):
                obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any failure to parse is a bad file for the user
        raise DataError(f"model.weights: cannot read checkpoint {path}: {str(e).splitlines()[0]}") from None
    if not isinstance(obj, dict):
        raise DataError(f"model.weights: {path} holds a {type(obj).__name__}, not a state dict")
    for entry in _MODEL_ENTRIES:
        if entry in obj and isinstance(obj[entry], dict):
            obj = obj[entry]
            break
    return backbone_state(obj)


def backbone_state(state: dict) -> dict[str, torch.Tensor]:
    """Strip DDP/wrapper prefixes and drop projection-head keys, keeping the backbone."""
    state = {k: v for k, v in state.items() if isinstance(v, torch.Tensor)}
    for prefix in _PREFIXES:
        if any(k.startswith(prefix) for k in state):
            # keys outside the prefix (e.g. DINO's "head.*" beside "backbone.*") are not backbone
            state = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    return {k: v for k, v in state.items() if not k.startswith(("head.", "dino_head.", "ibot_head."))}


def load_state_into(vit: nn.Module, state: dict[str, torch.Tensor], source: str) -> None:
    """Load ``state`` into a timm ViT (pos-embed resampling and DINOv2 key conversion by timm),
    reporting missing and unexpected keys; a checkpoint that matches almost nothing is an error."""
    from timm.models.vision_transformer import checkpoint_filter_fn

    state = checkpoint_filter_fn(state, vit)
    own = vit.state_dict()
    shape_bad = [k for k, v in state.items() if k in own and own[k].shape != v.shape]
    if shape_bad:
        k = shape_bad[0]
        raise DataError(
            f"model.weights: {source}: shape of '{k}' is {tuple(state[k].shape)}, the model "
            f"expects {tuple(own[k].shape)} (wrong architecture for model.backbone?)"
        )
    result = vit.load_state_dict(state, strict=False)
    missing, unexpected = list(result.missing_keys), list(result.unexpected_keys)
    if len(missing) > len(own) // 2:
        raise DataError(
            f"model.weights: {source} does not fit the backbone: {len(missing)} of {len(own)} "
            f"parameters missing (e.g. {', '.join(missing[:3])})"
        )
    if missing:
        log.warning("%s: %d missing keys left at init: %s", source, len(missing), ", ".join(missing[:10]))
    if unexpected:
        log.warning("%s: %d unexpected keys ignored: %s", source, len(unexpected), ", ".join(unexpected[:10]))
    log.info("loaded backbone weights from %s", source)


def hub_reachable(host: str = "huggingface.co", timeout: float = 3.0) -> bool:
    if os.environ.get("HF_HUB_OFFLINE", "0").lower() in ("1", "true", "yes"):
        return False
    try:
        with socket.create_connection((host, 443), timeout=timeout):
            return True
    except OSError:
        return False


def cached_timm_file(pretrained_cfg: dict) -> str | None:
    """Path of a timm tag's weights in the local Hugging Face hub cache, if downloaded."""
    from huggingface_hub import try_to_load_from_cache

    repo = pretrained_cfg.get("hf_hub_id")
    if not repo:
        return None
    for filename in ("model.safetensors", "pytorch_model.bin", "open_clip_pytorch_model.bin"):
        found = try_to_load_from_cache(repo, filename)
        if isinstance(found, str):
            return found
    return None


def download_timm_file(pretrained_cfg: dict) -> str | None:
    """Fetch a timm tag's weights into the hub cache (only called when the hub answers)."""
    from huggingface_hub import hf_hub_download

    repo = pretrained_cfg.get("hf_hub_id")
    if not repo:
        return None
    try:
        return hf_hub_download(repo, "model.safetensors")
    except Exception as e:  # noqa: BLE001 - network/hub failures all mean "not available"
        log.warning("download of %s failed: %s", repo, e)
        return None
