"""The network of ``model.*`` and ``head.*``: backbone (with its weights), head, the VPR model and
what ``model.pt`` records of them, the training student and its DINO head."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

from torch import nn

from adapt.commands.build.data import lookup
from adapt.commands.start import generic_hint
from adapt.config import Config, DinoConfig, HeadConfig, ModelConfig
from adapt.data.images import IMAGENET_MEAN, IMAGENET_STD
from adapt.errors import ConfigError, DataError
from adapt.models.aliases import BACKBONE_ALIASES, release_for, resolve_backbone, where_to_get
from adapt.models.backbone import ViTBackbone, create_vit
from adapt.models.dino_head import DINOHead
from adapt.models.heads import HEADS
from adapt.models.vpr import VPRModel
from adapt.models.weights import (
    HeadCheckpoint,
    cached_timm_file,
    download_timm_file,
    hub_endpoint,
    hub_offline,
    hub_reachable,
    load_state_into,
    loud_warning,
    read_checkpoint,
    read_head_checkpoint,
)
from adapt.training.student import Student
from adapt.utils.device import resolve_device, resolve_precision

log = logging.getLogger(__name__)


def head_args(h: HeadConfig) -> tuple[str, dict]:
    """The head's registry name and its constructor arguments after the backbone width (its
    ``head.<name>`` section): what ``build_head`` passes and an adapted ``model.pt`` records
    to rebuild the head."""
    lookup(HEADS, h.name, "head.name")
    settings = getattr(h, h.name, None)
    return h.name, dataclasses.asdict(settings) if settings is not None else {}


def build_head(h: HeadConfig, dim: int, patches: int | None = None) -> nn.Module:
    """Aggregation head for a backbone of width ``dim`` giving ``patches`` tokens per image;
    when they are known, it is said out loud where the head departs from its reference there."""
    name, kwargs = head_args(h)
    head = HEADS[name]
    if patches is not None and (note := head.few_patches(getattr(h, name, None), patches)):
        log.warning("head.name=%s: %s", name, note)
    return head(dim, **kwargs)


def backbone_args(m: ModelConfig) -> tuple[str, dict]:
    """The timm architecture of ``model.backbone`` (aliases resolved) and the arguments that
    shape it: what ``build_backbone`` creates and an adapted ``model.pt`` records."""
    kwargs: dict = dict(num_classes=0, dynamic_img_size=True)
    if m.depth:
        kwargs["depth"] = m.depth
    return resolve_backbone(m.backbone), kwargs


def build_backbone(m: ModelConfig, drop_path: float = 0.0) -> tuple[ViTBackbone, str]:
    """The ViT and a label saying where its weights came from (for tables and run metadata).
    ``drop_path`` is timm's stochastic-depth rate; it acts in train mode only. Random init
    only where ``model.weights=none`` says so: missing weights are an error saying where the
    release is."""
    name, kwargs = backbone_args(m)
    try:
        vit = create_vit(name, drop_path_rate=drop_path, **kwargs)
    except (RuntimeError, ValueError) as e:
        raise ConfigError(f"model.backbone: {e}; valid: {', '.join(BACKBONE_ALIASES)} or a timm ViT name (e.g. vit_small_patch16_224.dino)") from None
    if m.weights == "none":
        loud_warning(f"model.weights=none: {m.backbone} is RANDOMLY INITIALISED")
        return ViTBackbone(vit), "random init"
    if m.weights in ("auto", "timm"):
        release = release_for(m.backbone)
        if release is not None and "." not in release.timm_name:
            raise DataError(f"model.weights={m.weights}: {release.title} is not on the timm hub{where_to_get(m.backbone)}")
        path = cached_timm_file(vit.pretrained_cfg)
        if path is None and hub_reachable():
            path = download_timm_file(vit.pretrained_cfg)
        if path is None:
            why = "HF_HUB_OFFLINE is set" if hub_offline() else f"{hub_endpoint()} is unreachable"
            raise DataError(
                f"model.weights={m.weights}: no pretrained weights for '{m.backbone}' in the hub cache and {why}"
                f"{where_to_get(m.backbone)}{generic_hint(m.backbone)}"
            )
        load_state_into(vit, read_checkpoint(path), f"timm:{m.backbone}")
        return ViTBackbone(vit), f"timm:{vit.pretrained_cfg.get('tag') or m.backbone}"
    if not Path(m.weights).exists():
        raise DataError(f"model.weights: checkpoint file not found: {m.weights}{where_to_get(m.backbone, m.weights)}")
    load_state_into(vit, read_checkpoint(m.weights), m.weights)
    return ViTBackbone(vit), Path(m.weights).name


def model_spec(cfg: Config, weights: str = "") -> dict:
    """What an adapted ``model.pt`` holds besides its weights to rebuild and feed the network
    with nothing else at hand (``adapt.models.portable``): the timm architecture and its
    arguments, the head and its arguments, the evaluation preprocessing and precision, and
    ``weights``, the label of what the backbone started from."""
    backbone, backbone_kwargs = backbone_args(cfg.model)
    head, head_kwargs = head_args(cfg.head)
    return {
        "backbone": {"name": backbone, "kwargs": backbone_kwargs},
        "head": {"name": head, "kwargs": head_kwargs},
        "preprocess": {"size": list(cfg.data.image_size), "crop_ratio": cfg.data.crop_ratio, "mean": list(IMAGENET_MEAN), "std": list(IMAGENET_STD)},
        # as configured: auto is resolved where the model runs, not where it was trained
        "precision": cfg.eval.precision,
        "started_from": weights,
    }


def eval_precision(cfg: Config, device=None) -> str:
    """``eval.precision`` resolved for ``device`` (default ``runtime.device``): auto is bf16
    where the hardware multiplies bf16 natively, else fp32 (``adapt.utils.device.native_bf16``)."""
    return resolve_precision(cfg.eval.precision, resolve_device(cfg.runtime.device) if device is None else device)


def train_precision(cfg: Config, device=None) -> str:
    """``runtime.precision`` resolved for ``device`` (default ``runtime.device``), as ``eval_precision``."""
    return resolve_precision(cfg.runtime.precision, resolve_device(cfg.runtime.device) if device is None else device)


def build_model(cfg: Config) -> tuple[VPRModel, str]:
    """Backbone (with the student's drop path, inactive in eval mode) and retrieval head for
    inputs of ``data.image_size``."""
    backbone, source = build_backbone(cfg.model, cfg.model.drop_path)
    check_patch_multiple("data.image_size", cfg.data.image_size, backbone, cfg.model)
    grid = backbone.grid(*cfg.data.image_size)
    head = build_head(cfg.head, backbone.embed_dim, patches=grid[0] * grid[1])
    return VPRModel(backbone, head), source


def check_patch_multiple(key: str, sizes: int | tuple[int, ...], backbone: ViTBackbone, m: ModelConfig) -> None:
    """Sizes fed to the ViT must be whole patch grids: timm asserts so deep inside a forward pass."""
    p = backbone.patch_size
    if any(s % p for s in (sizes if isinstance(sizes, tuple) else (sizes,))):
        shown = list(sizes) if isinstance(sizes, tuple) else sizes
        raise ConfigError(f"{key}={shown}: must be a multiple of the patch size {p} of model.backbone={m.backbone}")


def _local_checkpoint(m: ModelConfig) -> bool:
    return m.weights not in ("auto", "timm", "none")


def build_student(cfg: Config, model: VPRModel, distill: bool):
    """The training student around ``model``: its backbone and head, plus the DINO head when
    a stage distils."""
    if distill:
        check_patch_multiple("crops.global_size", cfg.crops.global_size, model.backbone, cfg.model)
        check_patch_multiple("crops.local_size", cfg.crops.local_size, model.backbone, cfg.model)
    dino = build_dino_head(cfg.dino, cfg.model, model.backbone.embed_dim) if distill else None
    return Student(model.backbone, model.head, dino)


def build_dino_head(t: DinoConfig, m: ModelConfig, dim: int) -> nn.Module:
    """The DINO head, started from the head of the ``model.weights`` checkpoint where it has
    one (``dino.head_init``); widths left at 0 and ``norm_last_layer=auto`` follow it."""
    ckpt = read_head_checkpoint(m.weights) if _local_checkpoint(m) else HeadCheckpoint(None, {}, None, "")
    if t.head_init == "checkpoint" and ckpt.state is None:
        raise ConfigError(f"dino.head_init=checkpoint: model.weights={m.weights} holds no DINO head")
    use = ckpt.state is not None and t.head_init != "fresh"
    widths = {"out_dim": t.out_dim, "hidden": t.hidden, "bottleneck": t.bottleneck}
    defaults = {"out_dim": 65536, "hidden": 2048, "bottleneck": 256}
    layers = 3
    if use:
        if ckpt.dims["in_dim"] != dim:
            raise DataError(f"model.weights: {m.weights}: its DINO head takes {ckpt.dims['in_dim']}-d input, the backbone gives {dim}")
        for key, value in widths.items():
            theirs = ckpt.dims[key]
            if value and value != theirs and not (key == "hidden" and ckpt.dims["layers"] == 1):
                raise ConfigError(
                    f"dino.{key}={value}, but the DINO head in {m.weights} has {key} {theirs} "
                    f"(out_dim {ckpt.dims['out_dim']}, hidden {ckpt.dims['hidden']}, bottleneck {ckpt.dims['bottleneck']}); "
                    f"leave dino.{key} at 0 to follow it, or set dino.head_init=fresh"
                )
        widths = {k: ckpt.dims[k] or defaults[k] for k in widths}
        layers = ckpt.dims["layers"]
    else:
        widths = {k: v or defaults[k] for k, v in widths.items()}
    if t.norm_last_layer == "auto":
        norm = True if ckpt.norm_last_layer is None else ckpt.norm_last_layer
        why = f"from the checkpoint's {ckpt.norm_source}" if ckpt.norm_last_layer is not None else "the default without a checkpoint"
    else:
        norm, why = t.norm_last_layer, "dino.norm_last_layer"
    head = DINOHead(dim, widths["out_dim"], widths["hidden"], widths["bottleneck"], layers=layers, norm_last_layer=norm)
    if use:
        head.load_state_dict(ckpt.state)
        if ckpt.center is not None:
            head.start_center.copy_(ckpt.center)
    log.info(
        "DINO head %s: out_dim %d, hidden %d, bottleneck %d, norm_last_layer %s (%s), loss centre %s",
        f"from {m.weights}" if use else "newly initialised",
        widths["out_dim"],
        widths["hidden"],
        widths["bottleneck"],
        norm,
        why,
        "from the checkpoint" if use and ckpt.center is not None else "zero",
    )
    return head
