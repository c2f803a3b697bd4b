"""The one place that maps configuration to constructor arguments.

Modules (heads, backbones, datasets, losses) take plain arguments and never see a config
object; everything that reads ``cfg`` fields to build something lives here.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from torch import nn

from adapt.augment.clips import ClipMultiCrop
from adapt.augment.dora_crops import DoRAClipCrops
from adapt.augment.lowlight import LowLight
from adapt.augment.multicrop import MultiCrop
from adapt.config import Config, CropsConfig, DataConfig, DinoConfig, HeadConfig, ModelConfig, VideoConfig, to_yaml, unknown_name
from adapt.data.formats import FORMATS
from adapt.data.images import IMAGENET_MEAN, IMAGENET_STD
from adapt.data.splits import select_blocks
from adapt.data.summary import summarize
from adapt.data.traversal import Route, Traversal
from adapt.errors import ConfigError, DataError
from adapt.evaluation.evaluate import SearchOptions
from adapt.evaluation.extract import ExtractOptions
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
from adapt.training import plan
from adapt.training.loop import Stage
from adapt.training.settings import DistillSettings, LoopSettings, OptimSettings
from adapt.training.monitor import MONITOR_HEADS, NetworkMonitor, RecallMonitor
from adapt.training.plan import PlanMaker, TrainFrames
from adapt.training.step import LossParams
from adapt.training.student import Student, Teacher, evaluated_network
from adapt.utils.device import resolve_device
from adapt.utils.paths import cache_dir

log = logging.getLogger(__name__)


def lookup(registry: Mapping, name: str, key: str):
    """``registry[name]``, or a ConfigError naming the key and listing the valid names."""
    if name not in registry:
        raise unknown_name(key, name, registry)
    return registry[name]


def head_args(h: HeadConfig) -> tuple[str, dict]:
    """The head's registry name and its constructor arguments after the backbone width (its
    ``head.<name>`` section): what ``build_head`` passes and an adapted ``model.pt`` records
    to rebuild the head."""
    lookup(HEADS, h.name, "head.name")
    settings = getattr(h, h.name, None)
    return h.name, dataclasses.asdict(settings) if settings is not None else {}


def build_head(h: HeadConfig, dim: int, patches: int | None = None) -> nn.Module:
    """Aggregation head for a backbone of width ``dim`` giving ``patches`` tokens per image
    (when known, SALAD warns where they are too few for its dustbin)."""
    name, kwargs = head_args(h)
    if "few_patches" in kwargs and patches is not None and patches <= kwargs["clusters"]:
        warn_few_patches(name, getattr(h, name), patches)
    return HEADS[name](dim, **kwargs)


def warn_few_patches(name: str, s, n: int) -> None:
    """Say out loud that SALAD departs from the reference here, and how."""
    m = s.clusters
    if s.few_patches == "floor":
        how = "the dustbin gets only a 0.001-patch floor, so in effect there is no dustbin"
    else:
        share = s.dustbin_min_share
        how = f"the dustbin keeps {share:.0%} of the mass ({share * n:.1f} patches), each cluster {(1 - share) * n / m:.2f} patch"
    log.warning(
        "SALAD with n = %d patches per image <= m = %d clusters: the reference SALAD's dustbin mass n - m = %d "
        "is no mass; head.%s.few_patches=%s: %s",
        n, m, n - m, name, s.few_patches, how,
    )


def build_route(d: DataConfig) -> Route:
    """Read the dataset at ``data.root`` with the reader ``data.format``."""
    reader = lookup(FORMATS, d.format, "data.format")
    return reader(Path(d.root), match=d.match, window=d.window, radius_m=d.radius_m)


def split_of(t: Traversal, d: DataConfig) -> dict[str, np.ndarray]:
    """Frame indices of ``t``'s train/val/test blocks (and ``all``) under ``data.*``
    (``adapt.data.splits.select_blocks``)."""
    return select_blocks(len(t), d.splits, d.guard, t.positions, d.guard_m, d.window, d.radius_m)


def cut_block(t: Traversal, d: DataConfig, split: str) -> Traversal:
    """``t`` cut to its block ``split`` (train | val | test | all): the one place that cuts."""
    return t.subset(split_of(t, d)[split])


def data_summary(d: DataConfig):
    """``adapt data show``: the route of ``data.*``, its traversals' blocks and ground-truth
    coverage (``adapt.data.summary``)."""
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
        "precision": eval_precision(cfg),
        "started_from": weights,
    }


def eval_precision(cfg: Config) -> str:
    """``eval.precision`` resolved: auto is bf16 (autocast on CPU and CUDA)."""
    return "bf16" if cfg.eval.precision == "auto" else cfg.eval.precision


def extract_options(cfg: Config, device=None, size: tuple[int, int] | None = None, *, monitor: bool = False) -> ExtractOptions:
    """How ``eval.*`` extracts descriptors: at ``size`` (default ``data.image_size``) on
    ``device`` (default ``runtime.device``). A monitor's (``monitor``) has no descriptor cache
    and no torch.compile, since its weights change every time, and fails on a bad image."""
    e = cfg.eval
    common = dict(
        size=cfg.data.image_size if size is None else size,
        batch_size=e.batch_size,
        device=resolve_device(cfg.runtime.device) if device is None else device,
        precision=eval_precision(cfg),
        num_workers=e.num_workers,
        crop_ratio=cfg.data.crop_ratio,
    )
    if monitor:
        return ExtractOptions(**common)
    return ExtractOptions(
        **common,
        skip_bad=cfg.data.on_bad_image == "skip",
        cache_dir=cache_dir(cfg.cache.descriptors_dir, "descriptors"),
        compile=e.compile,
    )


def search_options(cfg: Config) -> SearchOptions:
    """How ``eval.*`` searches the map: the recall Ks, the saved top K and the index."""
    e = cfg.eval
    return SearchOptions(
        ks=e.recall_ks,
        save_top_k=e.save_top_k,
        index=e.index,
        index_kwargs={"ivf_lists": e.ivf_lists, "ivf_probe": e.ivf_probe, "pq_m": e.pq_m},
    )


def train_precision(cfg: Config) -> str:
    """``runtime.precision`` resolved: auto is bf16 (autocast on CPU and CUDA)."""
    return "bf16" if cfg.runtime.precision == "auto" else cfg.runtime.precision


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
    log.info(
        "DINO head %s: out_dim %d, hidden %d, bottleneck %d, norm_last_layer %s (%s)",
        f"from {m.weights}" if use else "newly initialised", widths["out_dim"], widths["hidden"], widths["bottleneck"], norm, why,
    )
    return head


def build_multicrop(distill: str, c: CropsConfig, v: VideoConfig):
    """The crops of ``train.distill``: DINO multi-crop of single frames (dino), of a clip's
    frames (temporal_dino), or DoRA's clip crops with one global box per clip (dora)."""
    if distill == "dora":
        return DoRAClipCrops(c.n_global, c.n_local, c.global_size, c.local_size, c.global_scale, c.local_scale, v.dora_precrop_scale)
    crops = MultiCrop(c.n_global, c.n_local, c.global_size, c.local_size, c.global_scale, c.local_scale)
    return ClipMultiCrop(crops) if distill == "temporal_dino" else crops


@dataclass
class TrainingSetup:
    """Everything ``fit`` runs, built from a config in one call (``training_setup``)."""

    route: Route
    database: Traversal  # the evaluation map, cut to eval.split
    queries: list[Traversal]
    stages: list[Stage]  # empty for train.regime=none
    network: str  # what is evaluated after training: student | teacher
    model: VPRModel  # the student's backbone and head
    weights: str  # where the backbone's weights came from (for tables and model.pt)
    student: nn.Module
    teacher: nn.Module | None  # the EMA teacher, when a stage distils
    data: TrainFrames  # the train blocks of train.traversals
    precision: str  # training autocast
    settings: LoopSettings
    planner: object | None  # the step plans (PlanMaker), when something trains
    monitor: Callable[[], dict] | None  # the eval.monitor_every monitor, on the main rank
    spec: dict  # what model.pt records to rebuild the network


def training_setup(cfg: Config, device, world) -> TrainingSetup:
    """The route and its evaluation traversals, the stages, the student (and teacher) on
    ``device``, the train frames, the loop's settings, the step planner and the monitor of
    a training run of ``cfg``: every config field ``fit`` needs, read here."""
    route = build_route(cfg.data)
    database, queries = select_traversals(route, cfg.data, cfg.eval.split)
    stages = stages_for(cfg)
    network = eval_network(cfg, stages)
    model, weights = build_model(cfg)
    check_training(cfg, stages, model.head)
    distill = any(s.distill for s in stages)
    student = build_student(cfg, model, distill).to(device)
    teacher = Teacher(student).to(device) if distill else None
    data = TrainFrames(train_traversals(route, cfg))
    planner = build_plan_maker(cfg, data, world) if stages else None
    monitor = None
    if stages and cfg.eval.monitor_every and world.main:
        monitor = build_fit_monitor(cfg, lambda: evaluated_network(network, student, teacher), student, route, database, queries, device)
    return TrainingSetup(route, database, queries, stages, network, model, weights, student, teacher, data,
                         train_precision(cfg), loop_settings(cfg), planner, monitor, model_spec(cfg, weights))


def stages_for(cfg: Config) -> list[Stage]:
    t = cfg.train
    warm = min(cfg.optim.warmup_epochs, t.epochs - 1)
    head_epochs = t.head_epochs if t.regime == "two_stage" else t.epochs
    backbone = Stage("backbone", t.epochs, warm, retrieval=False, distill=True, train_backbone=True)
    head = Stage("head", head_epochs, min(cfg.optim.warmup_epochs, head_epochs - 1), retrieval=True, distill=False, train_backbone=False)
    return {
        "none": [],
        "backbone": [backbone],
        "head": [head],
        "two_stage": [backbone, head],
        "joint": [Stage("joint", t.epochs, warm, retrieval=True, distill=True, train_backbone=True)],
    }[t.regime]


def eval_network(cfg: Config, stages: list[Stage]) -> str:
    """``eval.network`` resolved: the EMA teacher when only the backbone trains by
    self-distillation (DINO and DoRA evaluate their teacher), else the student, which holds
    the trained head."""
    network = cfg.eval.network
    if network == "auto":
        network = "teacher" if cfg.train.regime == "backbone" else "student"
    if network == "teacher" and not any(s.distill for s in stages):
        raise ConfigError(f"eval.network=teacher: regime '{cfg.train.regime}' trains no EMA teacher (use student or auto)")
    return network


def check_training(cfg: Config, stages: list[Stage], head: nn.Module) -> None:
    t = cfg.train
    if any(s.epochs < 1 for s in stages):
        raise ConfigError(f"train.epochs/train.head_epochs: every stage needs >= 1 epoch for regime '{t.regime}'")
    if any(s.retrieval for s in stages) and not getattr(head, "trainable", True):
        raise ConfigError(f"train.regime={t.regime}: head '{cfg.head.name}' has nothing to train (use salad, crisalad, netvlad or gem with head.gem.learn_p)")


def train_traversals(route, cfg: Config):
    names = cfg.train.traversals or tuple(route.traversals)
    return [cut_block(route.traversal(name), cfg.data, "train") for name in names]


def build_plan_maker(cfg: Config, data, world):
    t, v = cfg.train, cfg.video
    return PlanMaker(
        data,
        batch_ret=t.batch_ret,
        batch_dist=t.batch_dist,
        pos_window=cfg.infonce.pos_window,
        clips=t.distill in ("temporal_dino", "dora"),
        clip_len=v.clip_len,
        clip_stride=v.clip_stride,
        clip_spacing=v.clip_spacing,
        steps_per_epoch=t.steps_per_epoch,
        seed=cfg.seed,
        world_size=world.size,
        rank=world.rank,
        # the backbone regime never pairs frames: its routes need not fit a retrieval batch
        retrieval=t.regime != "backbone",
    )


def loop_settings(cfg: Config) -> LoopSettings:
    """The stage loop's settings (``adapt.training.loop``) from ``cfg``: schedules, losses,
    crops, augmentation, caches and loader workers, as plain values."""
    t, o, d, n, low = cfg.train, cfg.optim, cfg.dino, cfg.infonce, cfg.lowlight
    multicrop = build_multicrop(t.distill, cfg.crops, cfg.video)
    losses = LossParams(
        infonce_temp=n.temp,
        symmetric=n.symmetric,
        student_temp=d.student_temp,
        skip_same_view=multicrop.skip_same_view,
        mask_window=n.pos_window,
        mask_radius_m=n.mask_radius_m if n.mask_radius_m >= 0 else cfg.data.radius_m,
        distill=t.distill,
        dora_objects=cfg.video.dora_objects,
        dora_sinkhorn_iters=cfg.video.dora_sinkhorn_iters,
        dora_sinkhorn_eps=cfg.video.dora_sinkhorn_eps,
    )
    return LoopSettings(
        optim=OptimSettings(o.lr, o.lr_batch, o.min_lr, o.weight_decay, o.weight_decay_end, o.clip_grad),
        distill=DistillSettings(d.ema_momentum, d.ema_momentum_end, d.teacher_temp, d.warmup_teacher_temp,
                                d.warmup_teacher_temp_epochs, d.center_momentum, d.freeze_last_layer_epochs),
        losses=losses,
        multicrop=multicrop,
        lowlight=LowLight(low.prob, low.gamma, low.gain, low.noise) if low.enabled else None,
        l_ret=t.l_ret,
        l_dist=t.l_dist,
        trainable_blocks=t.trainable_blocks,
        checkpoint_every=t.checkpoint_every,
        num_workers=cfg.runtime.num_workers,
        image_size=cfg.data.image_size,
        crop_ratio=cfg.data.crop_ratio,
        crop_source_side=2 * cfg.crops.global_size,
        feature_cache=cfg.cache.features,
        feature_cache_dir=cache_dir(cfg.cache.features_dir, "features") if cfg.cache.features == "disk" else None,
        cache_batch_size=cfg.eval.batch_size,
        config_yaml=to_yaml(cfg),
    )


def largest_batches(cfg: Config, data, world_size: int = 1) -> tuple[int, int]:
    """The largest train.batch_ret and train.batch_dist that ``data``'s train blocks fill."""
    v = cfg.video
    return plan.largest_batches(data, cfg.infonce.pos_window, cfg.train.distill in ("temporal_dino", "dora"), v.clip_len, v.clip_stride, v.clip_spacing, world_size)


def pretrain_frames(route: Route, d: DataConfig):
    """Every frame of every traversal of the corpus at ``data.root``: pretraining holds
    nothing out of its corpus (its validation world is another world), so ``data.splits``
    must say so."""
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
    p = cfg.pretrain
    check_patch_multiple("pretrain.monitor_size", p.monitor_size, backbone, cfg.model)
    heads = {}
    for name in p.monitor_heads:
        if name not in MONITOR_HEADS:
            raise ConfigError(f"pretrain.monitor_heads: '{name}' is not a parameter-free head; valid: {', '.join(MONITOR_HEADS)}")
        heads[name] = HEADS[name](backbone.embed_dim, p=3.0, learn_p=False) if name == "gem" else HEADS[name](backbone.embed_dim)
    route, database, queries = build_val_world(cfg)
    extract = extract_options(cfg, device, p.monitor_size, monitor=True)
    return RecallMonitor(backbone, heads, route, database, queries, extract, ks=(1, 5))


def build_fit_monitor(cfg: Config, network, modules, route: Route, database: Traversal, queries, device):
    """The ``eval.monitor_every`` monitor of a training run: R@1 and R@5 of ``network()`` on
    the evaluation queries, extracted as ``eval.*`` says, without a descriptor cache."""
    extract = extract_options(cfg, device, monitor=True)
    return NetworkMonitor(network, modules, cfg.head.name, route, database, queries, extract, ks=(1, 5))
