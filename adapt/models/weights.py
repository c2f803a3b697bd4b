"""Loading backbone weights the real ways: timm pretrained tags through the Hugging Face hub
cache, and local DINO / DoRA / DINOv2 / timm checkpoints (.pth, .pt, .safetensors); and the
DINO projection head of a training checkpoint, so distillation starts from it.

Nothing here unpickles arbitrary objects: ``torch.load(weights_only=True)`` with only
``argparse.Namespace`` admitted (DINO and DoRA store their ``args`` in the checkpoint).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from adapt.errors import DataError
from adapt.utils.io import first_line, load_torch_file

log = logging.getLogger(__name__)

# training-checkpoint entries that hold a model, in order of preference: DINO/DoRA evaluate
# the EMA teacher, which is also what they release
_MODEL_ENTRIES = ("teacher", "student", "model", "state_dict", "module")
_PREFIXES = ("module.", "backbone.", "encoder.")
# projection heads beside the backbone: DINO/DoRA "head.", DINOv2 "dino_head."
_HEAD_PREFIXES = ("head.", "dino_head.")


def loud_warning(message: str) -> None:
    """A banner on stderr that a reader of the log cannot miss."""
    bar = "!" * 78
    print(f"\n{bar}\n!! WARNING: {message}\n{bar}\n", file=sys.stderr, flush=True)


def _read_object(path: str | os.PathLike) -> dict:
    """The top-level dict of a local checkpoint (a state dict or a training checkpoint)."""
    path = Path(path)
    if path.suffix != ".safetensors":
        obj = load_torch_file(path, "model.weights", [argparse.Namespace])
    else:
        if not path.is_file():
            raise DataError(f"model.weights: checkpoint file not found: {path}")
        try:
            from safetensors.torch import load_file

            obj = load_file(str(path), device="cpu")
        except Exception as e:  # noqa: BLE001 - any failure to parse is a bad file for the user
            raise DataError(f"model.weights: cannot read checkpoint {path}: {first_line(e)}") from None
    if not isinstance(obj, dict):
        raise DataError(f"model.weights: {path} holds a {type(obj).__name__}, not a state dict")
    return obj


def _model_entry(obj: dict) -> dict:
    for entry in _MODEL_ENTRIES:
        if entry in obj and isinstance(obj[entry], dict):
            return obj[entry]
    return obj


def read_checkpoint(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """Tensors of a local checkpoint, unwrapped from DINO/DoRA training layouts."""
    return backbone_state(_model_entry(_read_object(path)))


def backbone_state(state: dict) -> dict[str, torch.Tensor]:
    """Strip DDP/wrapper prefixes and drop projection-head keys, keeping the backbone."""
    state = {k: v for k, v in state.items() if isinstance(v, torch.Tensor)}
    for prefix in _PREFIXES:
        if any(k.startswith(prefix) for k in state):
            # keys outside the prefix (e.g. DINO's "head.*" beside "backbone.*") are not backbone
            state = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    return {k: v for k, v in state.items() if not k.startswith(_HEAD_PREFIXES + ("ibot_head.",))}


@dataclass(frozen=True)
class HeadCheckpoint:
    """What a checkpoint says about the DINO projection head it was trained with."""

    # adapt.models.dino_head.DINOHead state dict; None when the file holds no head
    state: dict[str, torch.Tensor] | None
    # in_dim, hidden, bottleneck, out_dim and layers of that head (empty without one)
    dims: dict[str, int]
    # the training args' norm_last_layer, else whether every last-layer magnitude is exactly
    # 1 (a frozen magnitude never leaves its init), else None
    norm_last_layer: bool | None
    # where norm_last_layer came from: "args", "magnitudes" or ""
    norm_source: str
    # (1, out_dim) DINO loss centre saved beside the head (DINO's and DoRA's ``dino_loss``
    # entry); None without one, or without a head for it to centre
    center: torch.Tensor | None = None


def read_head_checkpoint(path: str | os.PathLike) -> HeadCheckpoint:
    """The DINO head of a DINO/DoRA training checkpoint (``{'student', 'teacher', 'args',
    'dino_loss', ...}``, the teacher preferred as for the backbone), in DINOHead's parameter
    names, with the ``norm_last_layer`` and the loss centre it was trained with."""
    obj = _read_object(path)
    state, dims = head_state(_model_entry(obj), str(path))
    center = loss_center(obj, dims["out_dim"], str(path)) if state is not None else None
    norm = getattr(obj.get("args"), "norm_last_layer", None)
    if isinstance(norm, bool):
        return HeadCheckpoint(state, dims, norm, "args", center)
    if state is not None:
        return HeadCheckpoint(state, dims, bool((state[_G] == 1).all()), "magnitudes", center)
    return HeadCheckpoint(None, {}, None, "")


def loss_center(obj: dict, out_dim: int, source: str) -> torch.Tensor | None:
    """DINO's ``dino_loss['center']`` of a training checkpoint as (1, out_dim) float32, None
    when it has none; a centre of another width or with a non-finite entry is a DataError (it
    would centre every teacher output wrongly, or turn the first loss into NaN)."""
    loss = obj.get("dino_loss")
    center = loss.get("center") if isinstance(loss, dict) else None
    if not isinstance(center, torch.Tensor):
        return None
    if center.numel() != out_dim or center.dim() > 2:
        raise DataError(f"model.weights: {source}: its dino_loss centre has shape {tuple(center.shape)}, but its DINO head has {out_dim} outputs")
    if not torch.isfinite(center).all():
        raise DataError(f"model.weights: {source}: its dino_loss centre holds non-finite values (the checkpoint of a diverged run?)")
    return center.detach().float().reshape(1, out_dim)


_G = "last_layer.parametrizations.weight.original0"
_V = "last_layer.parametrizations.weight.original1"
# old torch.nn.utils.weight_norm names (DINO, DoRA) -> the parametrisation API's (DINOHead)
_RENAMES = {"last_layer.weight_g": _G, "last_layer.weight_v": _V}


def head_state(state: dict, source: str) -> tuple[dict[str, torch.Tensor] | None, dict[str, int]]:
    """The ``head.*`` (DINO, DoRA) or ``dino_head.*`` (DINOv2) tensors of a model entry renamed
    to DINOHead's keys, and the head's widths; (None, {}) when there is no DINO head."""
    state = {k: v for k, v in state.items() if isinstance(v, torch.Tensor)}
    if state and all(k.startswith("module.") for k in state):
        state = {k[len("module.") :]: v for k, v in state.items()}
    prefix = next((p for p in _HEAD_PREFIXES if any(k.startswith(p) for k in state)), None)
    if prefix is None:
        return None, {}
    head = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
    if not any(k.startswith(("mlp.", "last_layer.")) for k in head):
        return None, {}  # e.g. a timm classifier's head.weight / head.bias
    head = {_RENAMES.get(k, k): v for k, v in head.items()}
    if any("running_mean" in k for k in head):
        raise DataError(f"model.weights: {source}: the DINO head has batch norm (use_bn_in_head), which DINOHead does not implement; set dino.head_init=fresh")
    if "mlp.weight" in head:  # DINO's nlayers=1 head is a bare Linear, not a Sequential
        head = {k.replace("mlp.", "mlp.0.", 1) if k.startswith("mlp.") else k: v for k, v in head.items()}
    linears = sorted(int(k.split(".")[1]) for k in head if k.startswith("mlp.") and k.endswith(".weight"))
    if not linears or linears != list(range(0, 2 * len(linears), 2)) or _G not in head or _V not in head:
        raise DataError(
            f"model.weights: {source}: the '{prefix}*' keys are not a DINO head (Linear/GELU MLP and a weight-normalised last layer): {', '.join(sorted(head)[:6])}"
        )
    first, last, v = head[f"mlp.{linears[0]}.weight"], head[f"mlp.{linears[-1]}.weight"], head[_V]
    dims = dict(in_dim=first.shape[1], hidden=first.shape[0] if len(linears) > 1 else 0, bottleneck=last.shape[0], out_dim=v.shape[0], layers=len(linears))
    return head, dims


def load_state_into(vit: nn.Module, state: dict[str, torch.Tensor], source: str) -> None:
    """Load ``state`` into a timm ViT (pos-embed resampling and DINOv2 key conversion by timm),
    reporting missing and unexpected keys; a checkpoint that matches almost nothing is an error."""
    from timm.models.vision_transformer import checkpoint_filter_fn

    own = vit.state_dict()
    try:
        state = checkpoint_filter_fn(state, vit)
    except Exception as e:  # noqa: BLE001 - timm resamples and converts before any shape check
        bad = next((k for k, v in state.items() if k in own and own[k].shape != v.shape), None)
        if bad is None:
            raise DataError(f"model.weights: {source} does not convert to the backbone's layout: {first_line(e)}") from None
        raise DataError(
            f"model.weights: {source}: shape of '{bad}' is {tuple(state[bad].shape)}, the model "
            f"expects {tuple(own[bad].shape)} (wrong architecture for model.backbone?)"
        ) from None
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
        raise DataError(f"model.weights: {source} does not fit the backbone: {len(missing)} of {len(own)} parameters missing (e.g. {', '.join(missing[:3])})")
    if missing:
        log.warning("%s: %d missing keys left at init: %s", source, len(missing), ", ".join(missing[:10]))
    if unexpected:
        log.warning("%s: %d unexpected keys ignored: %s", source, len(unexpected), ", ".join(unexpected[:10]))
    log.info("loaded backbone weights from %s", source)


def save_backbone(vit: nn.Module, path: str | os.PathLike, metadata: dict[str, str] | None = None) -> str:
    """Write a timm ViT's weights as fp16 safetensors in the layout of a DINO release
    checkpoint (timm's own key names, no wrapper prefixes, no projection head), which
    ``model.weights=<path>`` loads as it loads those; atomically. Returns the file's sha256."""
    import hashlib

    from safetensors.torch import save

    from adapt.utils.io import atomic_path

    state = {k: v.detach().cpu().to(torch.float16 if v.is_floating_point() else v.dtype).contiguous() for k, v in vit.state_dict().items()}
    data = save(state, metadata={"format": "pt", **(metadata or {})})
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return hashlib.sha256(data).hexdigest()


def hub_offline() -> bool:
    """``HF_HUB_OFFLINE`` as huggingface_hub reads it, at call time."""
    return os.environ.get("HF_HUB_OFFLINE", "0").strip().lower() in ("1", "true", "yes", "on")


def hub_endpoint() -> str:
    """The hub ``HF_ENDPOINT`` names (a mirror), else huggingface.co."""
    return os.environ.get("HF_ENDPOINT", "").strip().rstrip("/") or "https://huggingface.co"


def hub_reachable(timeout: float = 3.0) -> bool:
    """Whether the hub answers: never tried offline; an HTTP request to ``HF_ENDPOINT``
    through urllib's opener, so ``HTTPS_PROXY`` / ``HTTP_PROXY`` / ``NO_PROXY`` apply as they
    do to the download itself (a raw socket to huggingface.co:443 ignored all three)."""
    if hub_offline():
        return False
    request = urllib.request.Request(hub_endpoint(), method="HEAD")
    try:
        with urllib.request.build_opener().open(request, timeout=timeout):
            return True
    except urllib.error.HTTPError:
        return True  # it answered, if only with an error status
    except (OSError, ValueError):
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
        return hf_hub_download(repo, "model.safetensors", endpoint=hub_endpoint())
    except Exception as e:  # noqa: BLE001 - network/hub failures all mean "not available"
        log.warning("download of %s failed: %s", repo, e)
        return None
