"""The one place that maps configuration to constructor arguments.

Modules (heads, backbones, datasets, losses) take plain arguments and never see a config
object; everything that reads ``cfg`` fields to build something lives here.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path

from torch import nn

from adapt.config import Config, DataConfig, HeadConfig, ModelConfig, TrainConfig
from adapt.data.formats import FORMATS
from adapt.data.splits import split_blocks
from adapt.data.traversal import Route, Traversal
from adapt.errors import ConfigError, DataError
from adapt.models.backbone import ViTBackbone
from adapt.models.heads import HEADS
from adapt.models.vpr import VPRModel
from adapt.models.weights import cached_timm_file, download_timm_file, hub_reachable, load_state_into, loud_warning, read_checkpoint

log = logging.getLogger(__name__)


def lookup(registry: Mapping, name: str, key: str):
    """``registry[name]``, or a ConfigError naming the key and listing the valid names."""
    if name not in registry:
        raise ConfigError(f"{key}: unknown name '{name}'; valid: {', '.join(sorted(registry))}")
    return registry[name]


def build_head(h: HeadConfig, dim: int) -> nn.Module:
    """Aggregation head for a backbone of width ``dim``."""
    cls = lookup(HEADS, h.name, "head.name")
    if h.name == "gem":
        return cls(dim, p=h.gem_p, learn_p=h.gem_learn_p)
    if h.name in ("salad", "crisalad"):
        salad = dict(
            clusters=h.clusters,
            cluster_dim=h.cluster_dim,
            token_dim=h.token_dim,
            hidden=h.hidden,
            dropout=h.dropout,
            sinkhorn_iters=h.sinkhorn_iters,
            sinkhorn_reg=h.sinkhorn_reg,
            dustbin_init=h.dustbin_init,
        )
        if h.name == "crisalad":
            if h.cluster_dim % h.cross_heads:
                raise ConfigError(f"head.cross_heads ({h.cross_heads}) must divide head.cluster_dim ({h.cluster_dim})")
            return cls(dim, cross_layers=h.cross_layers, cross_heads=h.cross_heads, **salad)
        return cls(dim, **salad)
    if h.name == "netvlad":
        return cls(dim, clusters=h.netvlad_clusters, alpha=h.netvlad_alpha, normalize_input=h.normalize_patches)
    if h.name == "vlad":
        return cls(dim, clusters=h.vlad_clusters, normalize_input=h.normalize_patches)
    return cls(dim)


def build_route(d: DataConfig) -> Route:
    """Read the dataset at ``data.root`` with the reader ``data.format``."""
    reader = lookup(FORMATS, d.format, "data.format")
    if d.window < 0:
        raise ConfigError(f"data.window: must be >= 0, got {d.window}")
    return reader(Path(d.root), match=d.match, window=d.window, radius_m=d.radius_m)


def select_traversals(route: Route, d: DataConfig, split: str) -> tuple[Traversal, list[Traversal]]:
    """The database and query traversals of ``data.*``, cut to the temporal block ``split``."""
    names = [d.database, *d.queries]
    if not d.queries:
        raise ConfigError("data.queries: at least one query traversal is needed")
    if d.database in d.queries:
        raise ConfigError(f"data.queries: '{d.database}' is also data.database")
    guard = d.window if d.guard < 0 else d.guard
    cut = []
    for name in names:
        t = route.traversal(name)
        cut.append(t.subset(split_blocks(len(t), d.splits, guard)[split]))
    for t in cut:
        if len(t) == 0:
            raise ConfigError(f"eval.split: the '{split}' block of traversal '{t.name}' is empty (data.splits={list(d.splits)})")
    return cut[0], cut[1:]


def build_backbone(m: ModelConfig) -> tuple[ViTBackbone, str]:
    """The ViT and a label saying where its weights came from (for tables and run metadata)."""
    import timm

    kwargs = dict(pretrained=False, num_classes=0, dynamic_img_size=True)
    if m.depth:
        kwargs["depth"] = m.depth
    try:
        vit = timm.create_model(m.backbone, **kwargs)
    except RuntimeError as e:
        raise ConfigError(f"model.backbone: {e}") from None
    if not hasattr(vit, "patch_embed") or not hasattr(vit, "blocks"):
        raise ConfigError(f"model.backbone: '{m.backbone}' is not a ViT with patch tokens")
    if m.weights == "none":
        loud_warning(f"model.weights=none: {m.backbone} is RANDOMLY INITIALISED")
        return ViTBackbone(vit), "random init"
    if m.weights in ("auto", "timm"):
        path = cached_timm_file(vit.pretrained_cfg)
        if path is None and hub_reachable():
            path = download_timm_file(vit.pretrained_cfg)
        if path is None:
            why = f"no pretrained weights for '{m.backbone}' in the hub cache and the hub is unreachable"
            if m.weights == "timm":
                raise DataError(f"model.weights=timm: {why}")
            loud_warning(f"{why}; the backbone is RANDOMLY INITIALISED (results are not those of a pretrained model)")
            return ViTBackbone(vit), "random init"
        load_state_into(vit, read_checkpoint(path), f"timm:{m.backbone}")
        return ViTBackbone(vit), f"timm:{vit.pretrained_cfg.get('tag') or m.backbone}"
    load_state_into(vit, read_checkpoint(m.weights), m.weights)
    return ViTBackbone(vit), Path(m.weights).name


def build_model(cfg: Config) -> tuple[VPRModel, str]:
    backbone, source = build_backbone(cfg.model)
    head = build_head(cfg.head, backbone.embed_dim)
    return VPRModel(backbone, head), source


def build_dino_head(t: TrainConfig, dim: int) -> nn.Module:
    from adapt.models.dino_head import DINOHead

    return DINOHead(dim, t.dino_out_dim, t.dino_hidden, t.dino_bottleneck, norm_last_layer=t.norm_last_layer)


def build_multicrop(t: TrainConfig):
    """The crops of ``train.distill``: DINO multi-crop of single frames (dino), of a clip's
    frames (temporal_dino), or DoRA's clip crops with one global box per clip (dora)."""
    from adapt.data.clips import ClipMultiCrop
    from adapt.data.dora_crops import DoRAClipCrops
    from adapt.data.multicrop import MultiCrop

    if t.distill == "dora":
        if t.dora_objects < 1 or t.dora_sinkhorn_iters < 1 or t.dora_sinkhorn_eps <= 0:
            raise ConfigError(
                f"train.dora_objects/dora_sinkhorn_iters/dora_sinkhorn_eps: need >= 1, >= 1 and > 0, got "
                f"{t.dora_objects}, {t.dora_sinkhorn_iters} and {t.dora_sinkhorn_eps}"
            )
        return DoRAClipCrops(
            t.global_crops, t.local_crops, t.global_size, t.local_size, t.global_scale, t.local_scale, t.dora_precrop_scale
        )
    crops = MultiCrop(t.global_crops, t.local_crops, t.global_size, t.local_size, t.global_scale, t.local_scale)
    return ClipMultiCrop(crops) if t.distill == "temporal_dino" else crops


def build_plan_maker(cfg: Config, data, world):
    from adapt.training.data import PlanMaker

    t = cfg.train
    return PlanMaker(
        data,
        batch_ret=t.batch_ret,
        batch_dist=t.batch_dist,
        pos_window=t.pos_window,
        exclusion=t.exclusion,
        clips=t.distill in ("temporal_dino", "dora"),
        clip_len=t.clip_len,
        clip_stride=t.clip_stride,
        clip_spacing=t.clip_spacing,
        steps_per_epoch=t.steps_per_epoch,
        seed=cfg.seed,
        world_size=world.size,
        rank=world.rank,
    )
