"""The one place that maps configuration to constructor arguments.

Modules (heads, backbones, datasets, losses) take plain arguments and never see a config
object; everything that reads ``cfg`` fields to build something lives here.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from torch import nn

from adapt.config import Config, DataConfig, HeadConfig, ModelConfig, TrainConfig, unknown_name
from adapt.data.formats import FORMATS
from adapt.data.splits import split_blocks
from adapt.data.traversal import Route, Traversal
from adapt.errors import ConfigError, DataError
from adapt.data.images import IMAGENET_MEAN, IMAGENET_STD
from adapt.models.aliases import BACKBONE_ALIASES, release_for, resolve_backbone, where_to_get
from adapt.models.backbone import ViTBackbone, create_vit
from adapt.models.heads import HEADS
from adapt.models.vpr import VPRModel
from adapt.models.weights import (
    cached_timm_file,
    download_timm_file,
    hub_endpoint,
    hub_offline,
    hub_reachable,
    load_state_into,
    loud_warning,
    read_checkpoint,
)

log = logging.getLogger(__name__)


def lookup(registry: Mapping, name: str, key: str):
    """``registry[name]``, or a ConfigError naming the key and listing the valid names."""
    if name not in registry:
        raise unknown_name(key, name, registry)
    return registry[name]


def head_args(h: HeadConfig) -> tuple[str, dict]:
    """The head's registry name and its constructor arguments after the backbone width: what
    ``build_head`` passes and an adapted ``model.pt`` records to rebuild the head."""
    lookup(HEADS, h.name, "head.name")
    if h.name == "gem":
        return h.name, dict(p=h.gem_p, learn_p=h.gem_learn_p)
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
            few_patches=h.dustbin_when_few_patches,
            dustbin_min_share=h.dustbin_min_share,
        )
        if h.name == "crisalad":
            return h.name, dict(cross_layers=h.cross_layers, cross_heads=h.cross_heads, **salad)
        return h.name, salad
    if h.name == "netvlad":
        return h.name, dict(clusters=h.netvlad_clusters, alpha=h.netvlad_alpha, normalize_input=h.normalize_patches)
    if h.name == "vlad":
        return h.name, dict(clusters=h.vlad_clusters, normalize_input=h.normalize_patches)
    return h.name, {}


def build_head(h: HeadConfig, dim: int, patches: int | None = None) -> nn.Module:
    """Aggregation head for a backbone of width ``dim`` giving ``patches`` tokens per image
    (when known, SALAD warns where they are too few for its dustbin)."""
    name, kwargs = head_args(h)
    if name in ("salad", "crisalad") and patches is not None and patches <= h.clusters:
        warn_few_patches(h, patches)
    return HEADS[name](dim, **kwargs)


def warn_few_patches(h: HeadConfig, n: int) -> None:
    """Say out loud that SALAD departs from the reference here, and how."""
    m = h.clusters
    if h.dustbin_when_few_patches == "floor":
        how = "the dustbin gets only a 0.001-patch floor, so in effect there is no dustbin"
    else:
        share = h.dustbin_min_share
        how = f"the dustbin keeps {share:.0%} of the mass ({share * n:.1f} patches), each cluster {(1 - share) * n / m:.2f} patch"
    log.warning(
        "SALAD with n = %d patches per image <= m = %d clusters: the reference SALAD's dustbin mass n - m = %d "
        "is no mass; head.dustbin_when_few_patches=%s: %s",
        n, m, n - m, h.dustbin_when_few_patches, how,
    )


def build_route(d: DataConfig) -> Route:
    """Read the dataset at ``data.root`` with the reader ``data.format``."""
    reader = lookup(FORMATS, d.format, "data.format")
    return reader(Path(d.root), match=d.match, window=d.window, radius_m=d.radius_m)


def split_of(t: Traversal, d: DataConfig) -> dict[str, np.ndarray]:
    """Frame indices of ``t``'s train/val/test blocks (and ``all``) under ``data.splits``, with
    the -1 defaults of ``data.guard`` (data.window) and ``data.guard_m`` (data.radius_m where
    ``t`` has positions) resolved."""
    guard = d.window if d.guard < 0 else d.guard
    guard_m = (d.radius_m if t.positions is not None else 0.0) if d.guard_m < 0 else d.guard_m
    return split_blocks(len(t), d.splits, guard, t.positions, guard_m)


def cut_block(t: Traversal, d: DataConfig, split: str) -> Traversal:
    """``t`` cut to its block ``split`` (train | val | test | all): the one place that cuts."""
    return t.subset(split_of(t, d)[split])


def data_summary(d: DataConfig):
    """``adapt data show``: the route of ``data.*``, its traversals' blocks and ground-truth
    coverage (``adapt.data.summary``)."""
    from adapt.data.summary import summarize

    route = build_route(d)
    blocks = {name: split_of(t, d) for name, t in route.traversals.items()}
    return route, *summarize(route, blocks, d.database, d.queries)


def select_traversals(route: Route, d: DataConfig, split: str) -> tuple[Traversal, list[Traversal]]:
    """The database and query traversals of ``data.*``, cut to the temporal block ``split``."""
    names = [d.database, *d.queries]
    if not d.queries:
        raise ConfigError("data.queries: at least one query traversal is needed")
    if d.database in d.queries:
        raise ConfigError(f"data.queries: '{d.database}' is also data.database")
    cut = [cut_block(route.traversal(name), d, split) for name in names]
    for t in cut:
        if len(t) == 0:
            raise ConfigError(
                f"eval.split: the '{split}' block of traversal '{t.name}' is empty (data.splits={list(d.splits)}; "
                f"data.guard={d.guard} and data.guard_m={d.guard_m} drop frames near earlier blocks)"
            )
    return cut[0], cut[1:]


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
            raise DataError(f"model.weights={m.weights}: no pretrained weights for '{m.backbone}' in the hub cache and {why}{where_to_get(m.backbone)}")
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
        "precision": "bf16" if cfg.eval.precision == "auto" else cfg.eval.precision,
        "started_from": weights,
    }


def build_model(cfg: Config) -> tuple[VPRModel, str]:
    """Backbone (with the student's drop path, inactive in eval mode) and retrieval head for
    inputs of ``data.image_size``."""
    backbone, source = build_backbone(cfg.model, cfg.train.drop_path)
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
    from adapt.training.model import Student

    if distill:
        check_patch_multiple("train.global_size", cfg.train.global_size, model.backbone, cfg.model)
        check_patch_multiple("train.local_size", cfg.train.local_size, model.backbone, cfg.model)
    dino = build_dino_head(cfg.train, cfg.model, model.backbone.embed_dim) if distill else None
    return Student(model.backbone, model.head, dino)


def build_dino_head(t: TrainConfig, m: ModelConfig, dim: int) -> nn.Module:
    """The DINO head, started from the head of the ``model.weights`` checkpoint where it has
    one (``train.dino_head``); widths left at 0 and ``norm_last_layer=auto`` follow it."""
    from adapt.models.dino_head import DINOHead
    from adapt.models.weights import HeadCheckpoint, read_head_checkpoint

    ckpt = read_head_checkpoint(m.weights) if _local_checkpoint(m) else HeadCheckpoint(None, {}, None, "")
    if t.dino_head == "checkpoint" and ckpt.state is None:
        raise ConfigError(f"train.dino_head=checkpoint: model.weights={m.weights} holds no DINO head")
    use = ckpt.state is not None and t.dino_head != "fresh"
    widths = {"out_dim": t.dino_out_dim, "hidden": t.dino_hidden, "bottleneck": t.dino_bottleneck}
    defaults = {"out_dim": 65536, "hidden": 2048, "bottleneck": 256}
    layers = 3
    if use:
        if ckpt.dims["in_dim"] != dim:
            raise DataError(f"model.weights: {m.weights}: its DINO head takes {ckpt.dims['in_dim']}-d input, the backbone gives {dim}")
        for key, value in widths.items():
            theirs = ckpt.dims[key]
            if value and value != theirs and not (key == "hidden" and ckpt.dims["layers"] == 1):
                raise ConfigError(
                    f"train.dino_{key}={value}, but the DINO head in {m.weights} has {key} {theirs} "
                    f"(out_dim {ckpt.dims['out_dim']}, hidden {ckpt.dims['hidden']}, bottleneck {ckpt.dims['bottleneck']}); "
                    f"leave train.dino_{key} at 0 to follow it, or set train.dino_head=fresh"
                )
        widths = {k: ckpt.dims[k] or defaults[k] for k in widths}
        layers = ckpt.dims["layers"]
    else:
        widths = {k: v or defaults[k] for k, v in widths.items()}
    if t.norm_last_layer == "auto":
        norm = True if ckpt.norm_last_layer is None else ckpt.norm_last_layer
        why = f"from the checkpoint's {ckpt.norm_source}" if ckpt.norm_last_layer is not None else "the default without a checkpoint"
    else:
        norm, why = t.norm_last_layer, "train.norm_last_layer"
    head = DINOHead(dim, widths["out_dim"], widths["hidden"], widths["bottleneck"], layers=layers, norm_last_layer=norm)
    if use:
        head.load_state_dict(ckpt.state)
    log.info(
        "DINO head %s: out_dim %d, hidden %d, bottleneck %d, norm_last_layer %s (%s)",
        f"from {m.weights}" if use else "newly initialised", widths["out_dim"], widths["hidden"], widths["bottleneck"], norm, why,
    )
    return head


def build_multicrop(t: TrainConfig):
    """The crops of ``train.distill``: DINO multi-crop of single frames (dino), of a clip's
    frames (temporal_dino), or DoRA's clip crops with one global box per clip (dora)."""
    from adapt.data.clips import ClipMultiCrop
    from adapt.data.dora_crops import DoRAClipCrops
    from adapt.data.multicrop import MultiCrop

    if t.distill == "dora":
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
        clips=t.distill in ("temporal_dino", "dora"),
        clip_len=t.clip_len,
        clip_stride=t.clip_stride,
        clip_spacing=t.clip_spacing,
        steps_per_epoch=t.steps_per_epoch,
        seed=cfg.seed,
        world_size=world.size,
        rank=world.rank,
        # the backbone regime never pairs frames: its routes need not fit a retrieval batch
        retrieval=t.regime != "backbone",
    )


def largest_batches(cfg: Config, data, world_size: int = 1) -> tuple[int, int]:
    """The largest train.batch_ret and train.batch_dist that ``data``'s train blocks fill."""
    from adapt.training.data import largest_batches as largest

    t = cfg.train
    return largest(data, t.pos_window, t.distill in ("temporal_dino", "dora"), t.clip_len, t.clip_stride, t.clip_spacing, world_size)


# parameter-free heads the pretraining monitor may read features with (GeM with p fixed)
MONITOR_HEADS = ("cls", "gem", "mean")


def pretrain_frames(route: Route, d: DataConfig):
    """Every frame of every traversal of the corpus at ``data.root``: pretraining holds
    nothing out of its corpus (its validation world is another world), so ``data.splits``
    must say so."""
    from adapt.training.data import TrainFrames

    if tuple(d.splits) != (1.0, 0.0, 0.0):
        raise ConfigError(f"data.splits: pretraining trains on every frame of the corpus; set data.splits=[1,0,0], got {list(d.splits)}")
    return TrainFrames([cut_block(t, d, "train") for t in route.traversals.values()])


def build_val_world(cfg: Config) -> tuple[Route, Traversal, list[Traversal]]:
    """``pretrain.val_root``'s route (read as data.* reads the corpus) with its database and
    query traversals, all frames of each."""
    p = cfg.pretrain
    if not p.val_root:
        raise ConfigError("pretrain.val_root: required (a validation world in data.format, neither corpus nor target)")
    d = DataConfig(**{**vars(cfg.data), "root": p.val_root, "database": p.val_database, "queries": p.val_queries})
    route = build_route(d)
    database, queries = select_traversals(route, d, "all")
    return route, database, queries


def build_monitor(cfg: Config, backbone: ViTBackbone, device):
    """The teacher monitor of ``adapt pretrain``: R@1 and R@5 of ``backbone`` with each of
    ``pretrain.monitor_heads`` on the validation world, extracted as ``eval.*`` says at
    ``pretrain.monitor_size``, without a descriptor cache (the weights change every time)."""
    from adapt.evaluation.extract import ExtractOptions
    from adapt.training.monitor import RecallMonitor

    p = cfg.pretrain
    check_patch_multiple("pretrain.monitor_size", p.monitor_size, backbone, cfg.model)
    heads = {}
    for name in p.monitor_heads:
        if name not in MONITOR_HEADS:
            raise ConfigError(f"pretrain.monitor_heads: '{name}' is not a parameter-free head; valid: {', '.join(MONITOR_HEADS)}")
        heads[name] = HEADS[name](backbone.embed_dim, p=3.0, learn_p=False) if name == "gem" else HEADS[name](backbone.embed_dim)
    route, database, queries = build_val_world(cfg)
    extract = ExtractOptions(
        size=p.monitor_size,
        batch_size=cfg.eval.batch_size,
        device=device,
        precision="bf16" if cfg.eval.precision == "auto" else cfg.eval.precision,
        num_workers=cfg.eval.num_workers,
        crop_ratio=cfg.data.crop_ratio,
    )
    return RecallMonitor(backbone, heads, route, database, queries, extract, ks=(1, 5))


def build_fit_monitor(cfg: Config, network, modules, route: Route, database: Traversal, queries, device):
    """The ``eval.monitor_every`` monitor of a training run: R@1 and R@5 of ``network()`` on
    the evaluation queries, extracted as ``eval.*`` says, without a descriptor cache."""
    from adapt.evaluation.extract import ExtractOptions
    from adapt.training.monitor import NetworkMonitor

    extract = ExtractOptions(
        size=cfg.data.image_size,
        batch_size=cfg.eval.batch_size,
        device=device,
        precision="bf16" if cfg.eval.precision == "auto" else cfg.eval.precision,
        num_workers=cfg.eval.num_workers,
        crop_ratio=cfg.data.crop_ratio,
    )
    return NetworkMonitor(network, modules, cfg.head.name, route, database, queries, extract, ks=(1, 5))
