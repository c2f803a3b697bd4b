"""Typed, frozen configuration.

Defaults live in the dataclasses below (one comment per field). YAML files hold overrides only
and may inherit with ``_base_: other.yaml`` (a path or a list, relative to the file); the
command line adds ``a.b=c`` overrides on top. Unknown keys and wrong types fail with the key,
the expected type and the value; each field's ``rule(default, *checks)`` states the range it
must lie in (``adapt.config_rules``), checked once at load with the rules that tie fields
together. Limits that only the built backbone knows (its patch size) are checked in
``adapt.build``, the only place that turns this object into constructor arguments.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from adapt import presets
from adapt.config_rules import (
    at_least,
    between,
    each,
    either,
    folder_name,
    nonempty,
    ordered,
    positive,
    rule,
    sums_to_one,
    validate,
)
from adapt.errors import ConfigError

# sane ceilings: beyond them a typo (depth=1000, epochs=1e20) would only exhaust memory or time
MAX_DEPTH = 48
MAX_EPOCHS = 10**6
MAX_STEPS = 10**6
# every schedule is precomputed with one value per optimiser step
MAX_TOTAL_STEPS = 10**7


@dataclass(frozen=True)
class DataConfig:
    # which reader understands data.root: generic | gardens_point | vprbench | utm | robotcar
    format: str = "generic"
    # dataset folder; relative paths resolve from the working directory
    root: str = "data/synth"
    # traversal that serves as the map (database)
    database: str = rule("day", folder_name())
    # traversals localised against the database (comma-separated on the command line)
    queries: tuple[str, ...] = rule(("day_offset", "night"), nonempty(), each(folder_name()))
    # how traversals correspond: auto (radius when every traversal has positions, else index),
    # index (+-window frames), radius (within radius_m metres), gt (the dataset's ground truth)
    match: Literal["auto", "index", "radius", "gt"] = "auto"
    # +-k frames counted as the same place under index correspondence
    window: int = rule(3, at_least(0))
    # metres within which two frames show the same place under radius correspondence
    radius_m: float = rule(25.0, positive())
    # contiguous temporal blocks (train, val, test) per traversal, as fractions of its length
    # (of the distance travelled along it when it has positions; see adapt.data.splits)
    splits: tuple[float, float, float] = rule((0.6, 0.2, 0.2), each(at_least(0)), sums_to_one())
    # frames dropped before each block after the first so no positive pair straddles two
    # blocks; -1 means "data.window"
    guard: int = rule(-1, at_least(-1))
    # metres: a later block also drops every frame this close to a frame of an earlier block
    # (traversals with positions only); -1 means data.radius_m when the traversal has
    # positions, so no test place lies within the match radius of a training frame
    guard_m: float = rule(-1.0, either(-1, at_least(0)))
    # network input size (height, width); frames are resized with their aspect ratio kept and
    # centre-cropped to it, never squashed (an image_size of the frames' own aspect ratio keeps
    # the whole view); each a multiple of the backbone's patch size (checked when it is built)
    image_size: tuple[int, int] = rule((224, 224), each(positive()))
    # in (0, 1]: frames are resized to just cover image_size / crop_ratio, then centre-cropped
    # to image_size; 1.0 crops only what the aspect ratio forces, 0.875 is the paper's resize
    # 256 + centre crop 224
    crop_ratio: float = rule(1.0, between(0, 1, lo_open=True))
    # what to do with an undecodable image: error (stop, naming it) or skip (drop and count)
    on_bad_image: Literal["error", "skip"] = "error"


@dataclass(frozen=True)
class ModelConfig:
    # timm architecture name (with or without a pretrained tag, e.g. vit_small_patch16_224.dino),
    # or an alias of adapt.models.aliases: dino_vits16, dinov2_vits14, dora_vits16
    backbone: str = "vit_small_patch16_224.dino"
    # auto (= timm): the timm tag's pretrained weights from the hub cache, downloaded when the
    # hub answers, missing ones an error naming the release; none: an explicit random init;
    # otherwise a local .pth/.pt/.safetensors file (DINO, DoRA, DINOv2 or timm layout)
    weights: str = "auto"
    # number of transformer blocks; 0 keeps the architecture's own (tests use 2-4)
    depth: int = rule(0, between(0, MAX_DEPTH))


@dataclass(frozen=True)
class HeadConfig:
    # aggregation head, a name from adapt.models.heads.HEADS
    name: str = "gem"
    # initial GeM exponent
    gem_p: float = rule(3.0, positive())
    # whether the GeM exponent is a trainable parameter
    gem_learn_p: bool = True
    # SALAD/CriSALAD optimal-transport clusters m (SALAD 64; the paper's runs use 256)
    clusters: int = rule(64, at_least(1))
    # SALAD/CriSALAD local-feature width l per cluster; descriptor size is m * l + token_dim
    cluster_dim: int = rule(128, at_least(1))
    # SALAD/CriSALAD global-token width g (an MLP on the CLS token)
    token_dim: int = rule(256, at_least(1))
    # hidden width of the SALAD score, local-feature and token MLPs
    hidden: int = rule(512, at_least(1))
    # dropout inside the SALAD score and local-feature MLPs (SALAD uses 0.3)
    dropout: float = rule(0.3, between(0, 1, hi_open=True))
    # Sinkhorn iterations of the SALAD assignment (SALAD runs 3: balanced enough, cheap)
    sinkhorn_iters: int = rule(3, at_least(1))
    # Sinkhorn entropy regularisation epsilon: scores are divided by it (smaller = harder)
    sinkhorn_reg: float = rule(1.0, positive())
    # initial value of the learnable SALAD dustbin score
    dustbin_init: float = 1.0
    # SALAD's dustbin holds n - m of the n patch masses, which is no mass once the n patches
    # per image are <= the m clusters (196 patches at 224 px /16 vs the paper's 256): floor
    # gives it a 0.001-patch floor, so in effect there is no dustbin | proportional gives it
    # dustbin_min_share of the mass; for n > m both are the reference SALAD
    dustbin_when_few_patches: Literal["floor", "proportional"] = "floor"
    # the dustbin's share of the mass under proportional when n <= m: 0.36 is the share
    # (400 - 256) / 400 it has at 320 px /16 with 256 clusters, the paper's nearest setting
    # where SALAD is the reference's, so the same fraction of an image can be discarded
    dustbin_min_share: float = rule(0.36, between(0, 1, lo_open=True, hi_open=True))
    # CriSALAD cross-image transformer encoder layers (CricaVPR uses 2)
    cross_layers: int = rule(2, at_least(1))
    # CriSALAD attention heads; must divide cluster_dim
    cross_heads: int = rule(4, at_least(1))
    # NetVLAD clusters K; descriptor size is K * backbone width
    netvlad_clusters: int = rule(64, at_least(1))
    # NetVLAD assignment sharpness alpha for the k-means initialisation (large = near-hard)
    netvlad_alpha: float = rule(100.0, positive())
    # VLAD (AnyLoc) vocabulary size K; descriptor size is K * backbone width
    vlad_clusters: int = rule(32, at_least(1))
    # L2-normalise each patch feature before (Net)VLAD assignment and residuals, as AnyLoc does
    normalize_patches: bool = True


@dataclass(frozen=True)
class EvalConfig:
    # which temporal block of every traversal is evaluated: test | val | train | all
    split: Literal["test", "val", "train", "all"] = "test"
    # K values of Recall@K
    recall_ks: tuple[int, ...] = rule((1, 5, 10), nonempty(), each(at_least(1)))
    # images per forward pass during descriptor extraction
    batch_size: int = rule(32, at_least(1))
    # FAISS index: flat (exact inner product), ivf, hnsw or ivfpq for large maps
    index: Literal["flat", "ivf", "hnsw", "ivfpq"] = "flat"
    # inverted lists for ivf/ivfpq (capped by the database size)
    ivf_lists: int = rule(64, at_least(1))
    # cells probed per query for ivf/ivfpq
    ivf_probe: int = rule(8, at_least(1))
    # sub-quantisers of ivfpq (must divide the descriptor size)
    pq_m: int = rule(32, at_least(1))
    # descriptor cache folder; auto is <user cache>/descriptors (adapt.utils.paths.user_cache:
    # $ADAPT_CACHE, else $XDG_CACHE_HOME/adapt or ~/.cache/adapt), empty disables caching
    cache_dir: str = "auto"
    # auto | cpu | cuda
    device: str = "auto"
    # auto (bf16 on CPU and CUDA), bf16, fp16 (CUDA) or fp32
    precision: Literal["auto", "bf16", "fp16", "fp32"] = "auto"
    # image-decoding worker processes for the data loader
    num_workers: int = rule(0, at_least(0))
    # retrievals kept per query in the saved per-query results
    save_top_k: int = rule(10, at_least(0))
    # network evaluated after training: auto = teacher when only the backbone trains by
    # self-distillation (regime backbone, as DINO and DoRA evaluate their EMA teacher), student
    # otherwise (the student holds the trained head); teacher needs a regime with distillation
    network: Literal["auto", "student", "teacher"] = "auto"
    # torch.compile the backbone for extraction (inductor, weight freezing; 5-15 s of compiling
    # per model); no reliable gain on the 2-core CPU (reports/bench/compute.md), GPUs untested
    compile: bool = False
    # every N optimiser steps (and before the first, after the last), R@1 and R@5 of the network
    # eval.network names on the eval.split queries, into the run's monitor.jsonl: curves of
    # recall against training steps; 0 = off. Nothing is selected from it (choose schedules on a
    # validation world); each pass costs one evaluation without the descriptor cache
    monitor_every: int = rule(0, at_least(0))


@dataclass(frozen=True)
class TrainConfig:
    # what trains: none | backbone (self-distillation) | head (InfoNCE, frozen backbone) |
    # two_stage (backbone, then head) | joint (both, l_ret * InfoNCE + l_dist * distillation)
    regime: Literal["none", "backbone", "head", "two_stage", "joint"] = "none"
    # traversals trained on (their train blocks); empty means every traversal of the route
    traversals: tuple[str, ...] = rule((), each(folder_name()))
    # epochs of training (of the backbone stage in two_stage)
    epochs: int = rule(20, between(0, MAX_EPOCHS))
    # linear learning-rate warm-up epochs
    warmup_epochs: int = rule(10, between(0, MAX_EPOCHS))
    # epochs of the head stage in two_stage
    head_epochs: int = rule(20, between(0, MAX_EPOCHS))
    # optimiser steps per epoch; 0 means one pass: an epoch is one pass of the distillation
    # pool (frames or clips) whenever distillation runs, the retrieval branch cycling through
    # its pair sampler alongside, else one pass of the pair sampler; so the backbone and joint
    # regimes run the same number of distillation steps
    steps_per_epoch: int = rule(0, between(0, MAX_STEPS))
    # anchor/positive pairs per step in the retrieval branch, all from one traversal
    batch_ret: int = rule(64, at_least(1))
    # frames (dino) or clips (temporal_dino, dora) per step in the distillation branch
    batch_dist: int = rule(16, at_least(1))
    # learning rate per 256 samples: the peak is lr * lr_batch * world_size / 256
    lr: float = rule(5e-4, positive())
    # the batch that scales lr, one value for every stage and regime (the paper's
    # 5e-4 * bs / 256 with DINO's bs, the distillation batch), so the backbone-only and joint
    # regimes differ only in what they train, not in their step size
    lr_batch: int = rule(16, at_least(1))
    # final learning rate of the cosine decay
    min_lr: float = rule(1e-6, at_least(0))
    # weight decay at the start and the end of its cosine schedule (none on biases and norms)
    weight_decay: float = rule(0.04, at_least(0))
    weight_decay_end: float = rule(0.4, at_least(0))
    # EMA teacher momentum, cosine from the first to the second value over training
    ema_momentum: float = rule(0.996, between(0, 1))
    ema_momentum_end: float = rule(1.0, between(0, 1))
    # per-parameter gradient-norm clip (0 disables)
    clip_grad: float = rule(3.0, at_least(0))
    # epochs during which the DINO head's last layer gets no gradient
    freeze_last_layer_epochs: int = rule(1, at_least(0))
    # loss weights of L = l_ret * InfoNCE + l_dist * DINO
    l_ret: float = rule(1.0, at_least(0))
    l_dist: float = rule(1.0, at_least(0))
    # transformer blocks trained, counted from the last; -1 trains the whole backbone
    trainable_blocks: int = rule(-1, at_least(-1))
    # +-k frames of the same traversal that count as the anchor's positive
    pos_window: int = rule(3, at_least(1))
    # metres within which in-batch frames of an anchor's traversal are masked out of its
    # InfoNCE negatives where the traversal has positions (frames within +-pos_window ids
    # always are); -1 means data.radius_m, 0 masks by frame ids only
    mask_radius_m: float = rule(-1.0, either(-1, at_least(0)))
    # InfoNCE temperature and whether to average both directions
    infonce_temp: float = rule(0.07, positive())
    symmetric_infonce: bool = False
    # self-distillation recipe: dino (multi-crop of single frames, Caron et al. 2021) |
    # temporal_dino (multi-crop over a clip: the teacher sees one frame, the student the others) |
    # dora (Venkataramanan et al. 2024: objects found in the teacher's last-layer attention on the
    # clip's first frame are tracked through its frames; the student sees each frame's global crop
    # masked to each object, plus local crops of that frame; one global crop box per clip)
    distill: Literal["dino", "temporal_dino", "dora"] = "temporal_dino"
    # dora: objects tracked per clip, one per randomly chosen attention head (DoRA: 3 of ViT-S's 6)
    dora_objects: int = rule(3, at_least(1))
    # dora: Sinkhorn-Knopp iterations and entropy epsilon that make the object prototypes claim
    # distinct patches (DoRA: 30 and 0.05)
    dora_sinkhorn_iters: int = rule(30, at_least(1))
    dora_sinkhorn_eps: float = rule(0.05, positive())
    # dora: area range of the clip-wide crop taken before the global and local crops, resized
    # to 300/224 of global_size (DoRA: 300 px, (0.2, 1.0))
    dora_precrop_scale: tuple[float, float] = rule((0.2, 1.0), each(between(0, 1, lo_open=True)), ordered())
    # frames per clip and the frame stride inside a clip (DoRA's code: 8 frames 60 apart, 2 s of
    # its 30 fps walking video; a route's frames are usually already that far apart)
    clip_len: int = rule(8, at_least(1))
    clip_stride: int = rule(1, at_least(1))
    # frames between the starts of two clips in the clip pool (DoRA's code starts a clip at
    # every frame)
    clip_spacing: int = rule(1, at_least(1))
    # multi-crop: global crops (teacher and student) and local crops (student only); the sizes
    # are multiples of the backbone's patch size (checked when a distilling student is built)
    global_crops: int = rule(2, at_least(1))
    local_crops: int = rule(8, at_least(0))
    global_size: int = rule(224, at_least(1))
    local_size: int = rule(112, at_least(1))
    global_scale: tuple[float, float] = rule((0.4, 1.0), each(between(0, 1, lo_open=True)), ordered())
    local_scale: tuple[float, float] = rule((0.05, 0.4), each(between(0, 1, lo_open=True)), ordered())
    # stochastic depth of the student's ViT (DINO and DoRA train ViT-S with 0.1); the EMA
    # teacher and every evaluation run in eval mode, without it
    drop_path: float = rule(0.1, between(0, 1, hi_open=True))
    # DINO projection head to start distillation from: auto (the head of model.weights when
    # that checkpoint has one, as DINO/DoRA training checkpoints do, else a new one) |
    # checkpoint (the checkpoint's head; an error if it has none) | fresh (a new head)
    dino_head: Literal["auto", "checkpoint", "fresh"] = "auto"
    # DINO head output prototypes, hidden and bottleneck widths; 0 follows the checkpoint's
    # head, or DINO's 65536 / 2048 / 256 for a new one (4096 prototypes is the CPU option, see
    # reports/bench/heads.md); a set width that differs from the checkpoint's is an error
    dino_out_dim: int = rule(0, at_least(0))
    dino_hidden: int = rule(0, at_least(0))
    dino_bottleneck: int = rule(0, at_least(0))
    # weight-normalised last layer with magnitudes fixed at 1 (DINO ViT-S/16: true, DoRA
    # ViT-S: false); auto follows the checkpoint (its training args, else its head's
    # magnitudes) and is true without one
    norm_last_layer: Literal["auto", True, False] = "auto"
    # DINO temperatures: the teacher's warms up linearly over warmup_teacher_temp_epochs
    student_temp: float = rule(0.1, positive())
    teacher_temp: float = rule(0.04, positive())
    warmup_teacher_temp: float = rule(0.04, positive())
    warmup_teacher_temp_epochs: int = rule(0, between(0, MAX_EPOCHS))
    # teacher-centre EMA momentum
    center_momentum: float = rule(0.9, between(0, 1))
    # low-light augmentation of the retrieval branch: probability, gamma range (> 1 darkens),
    # brightness gain range and Gaussian noise std (on [0, 1] pixels)
    lowlight_aug: bool = False
    lowlight_prob: float = rule(0.5, between(0, 1))
    lowlight_gamma: tuple[float, float] = rule((1.5, 3.0), each(positive()), ordered())
    lowlight_gain: tuple[float, float] = rule((0.2, 0.6), each(positive()), ordered())
    lowlight_noise: float = rule(0.03, at_least(0))
    # frozen-backbone patch-token cache for head training: memory | disk | none
    feature_cache: Literal["memory", "disk", "none"] = "memory"
    # folder of the disk feature cache; auto is <user cache>/features (as eval.cache_dir)
    feature_cache_dir: str = "auto"
    # checkpoint every N optimiser steps (and always at the end of each epoch); 0: epochs only
    checkpoint_every: int = rule(0, at_least(0))
    # auto (bf16 autocast on CPU and CUDA), bf16, fp16 (CUDA, with a grad scaler) or fp32
    precision: Literal["auto", "bf16", "fp16", "fp32"] = "auto"
    # auto | cpu | cuda
    device: str = "auto"
    # data-loading worker processes (each prepares whole batches)
    num_workers: int = rule(0, at_least(0))


@dataclass(frozen=True)
class PretrainConfig:
    """``adapt pretrain`` only (train and eval ignore this section). Training itself reads
    train.* (regime backbone, the distillation recipe, crops, batch, lr, epochs, EMA, DINO head)
    on every frame of every traversal under data.root, the corpus (data.splits must be
    [1, 0, 0]: pretraining holds nothing out of its corpus)."""

    # held-out validation world in data.format (neither corpus nor target), read with the
    # data.match/window/radius_m correspondence; required
    val_root: str = ""
    # its map traversal and the traversals localised against it, all frames of each
    val_database: str = "day"
    val_queries: tuple[str, ...] = rule(("day_offset", "night"), nonempty(), each(folder_name()))
    # evaluate the current EMA teacher every N optimiser steps (also before the first step and
    # after the last); 0 monitors only before the first and after the last
    monitor_every: int = rule(250, at_least(0))
    # parameter-free heads the teacher's features are monitored with: gem (GeM p=3, fixed,
    # the pooling of the demo's backbone rows) and/or cls (the CLS token DINO trains)
    monitor_heads: tuple[str, ...] = rule(("gem", "cls"), nonempty())
    # network input size (height, width) of the monitor's validation frames, in whole patches
    monitor_size: tuple[int, int] = rule((112, 112), each(positive()))
    # the teacher backbone, exported at the end as fp16 safetensors in the timm / DINO release
    # layout that model.weights loads; the model card goes beside it as <stem>.md
    export: str = "experiments/pretrain/generic_vits16.safetensors"
    # folder of the monitor and loss plots and their README.md
    report_dir: str = "reports/pretrain"


@dataclass(frozen=True)
class Config:
    # run name: results go to <out_dir>/<name>/; empty: <config file stem, else data.root's
    # folder>-<head>[-<regime>]-<6 hex of the resolved config>, so another config or override
    # never lands in the same run dir and an identical rerun (or --resume) does
    name: str = rule("", either("", folder_name()))
    # folder that holds run directories
    out_dir: str = "runs"
    # global seed for python, numpy and torch
    seed: int = rule(0, between(0, 2**32 - 1))
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    head: HeadConfig = field(default_factory=HeadConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)


class _CliValue(str):
    """A raw command-line value: parsed as YAML unless the field is a string."""


# ----------------------------------------------------------------------------- loading


def read_yaml(path: Path, kind: str) -> Any:
    """``yaml.safe_load`` of a config or grid file, with one-line errors naming the file."""
    if not path.is_file():
        raise ConfigError(f"{kind} file not found: {path}")
    try:
        return yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: invalid YAML ({str(e).splitlines()[0]})") from None


def read_overrides(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """The nested override tree of a YAML file with its ``_base_`` chain merged in (not yet
    validated against the dataclasses: ``load_config`` does that). ``path`` may name a shipped
    preset (``corridor``, ``datasets/corridor``: ``adapt.presets``); bases are relative to it."""
    path = presets.resolve(path, "config").resolve()
    if path in seen:
        raise ConfigError(f"{path}: _base_ cycle through {' -> '.join(map(str, seen))}")
    raw = read_yaml(path, "config")
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(raw).__name__}")
    bases = raw.pop("_base_", [])
    bases = [bases] if isinstance(bases, str) else bases
    merged: dict = {}
    for b in bases:
        _deep_merge(merged, read_overrides(path.parent / b, seen + (path,)))
    _deep_merge(merged, raw)
    return merged


def _deep_merge(dst: dict, src: dict) -> None:
    for k, v in src.items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            _deep_merge(dst[k], v)
        else:
            dst[k] = v


def _apply_override(tree: dict, item: str) -> None:
    key, sep, value = item.partition("=")
    if not sep or not key:
        raise ConfigError(f"override '{item}' is not of the form a.b=value")
    *parents, leaf = key.split(".")
    node = tree
    for p in parents:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override '{item}': '{p}' is not a section")
    node[leaf] = _CliValue(value)


def load_config(path: str | Path | None = None, overrides: list[str] = ()) -> Config:
    """Defaults <- YAML file (with its ``_base_`` chain) <- ``a.b=c`` overrides."""
    tree = read_overrides(Path(path)) if path else {}
    for item in overrides:
        _apply_override(tree, item)
    cfg = _build(Config, tree, "")
    validate(cfg)
    _check_names(cfg)
    _check_consistent(cfg)
    if not cfg.name:
        cfg = dataclasses.replace(cfg, name=default_name(cfg, path))
    return cfg


def default_name(cfg: Config, path: str | Path | None = None) -> str:
    """``<readable>-<hash6>``: the config file's stem (else data.root's folder), the head and
    a regime that trains, then a hash of the resolved config without its name and out_dir
    (where a run goes is no part of what it is)."""
    stem = Path(path).stem if path else Path(cfg.data.root).resolve().name
    parts = [stem, cfg.head.name] + ([cfg.train.regime] if cfg.train.regime != "none" else [])
    readable = re.sub(r"[^A-Za-z0-9._-]+", "_", "-".join(parts)).lstrip("._-")[:80] or "run"
    digest = hashlib.sha1(to_yaml(dataclasses.replace(cfg, name="", out_dir="")).encode()).hexdigest()[:6]
    return f"{readable}-{digest}"


def unknown_name(key: str, value, valid) -> ConfigError:
    """The error of a name that is not one of ``valid``: the closest valid name first, then all."""
    valid = sorted(valid)
    near = difflib.get_close_matches(str(value), valid, n=1)
    hint = f" (did you mean '{near[0]}'?)" if near else ""
    return ConfigError(f"{key}: unknown name {value!r}{hint}; valid: {', '.join(valid)}")


def _check_names(cfg: Config) -> None:
    """Names that pick a class from a registry, checked before anything is built (a typo in
    head.name must not cost a backbone load first). The registries are imported here, late,
    as they import torch."""
    from adapt.build import MONITOR_HEADS
    from adapt.data.formats import FORMATS
    from adapt.models.heads import HEADS

    if cfg.head.name not in HEADS:
        raise unknown_name("head.name", cfg.head.name, HEADS)
    if cfg.data.format not in FORMATS:
        raise unknown_name("data.format", cfg.data.format, FORMATS)
    for name in cfg.pretrain.monitor_heads:
        if name not in MONITOR_HEADS:
            raise unknown_name("pretrain.monitor_heads", name, MONITOR_HEADS)


def _check_consistent(cfg: Config) -> None:
    """The rules that tie fields together (each field's own range is its ``rule``)."""
    h, t = cfg.head, cfg.train
    if h.name == "crisalad" and h.cluster_dim % h.cross_heads:
        raise ConfigError(f"head.cross_heads={h.cross_heads}: must divide head.cluster_dim ({h.cluster_dim})")
    if t.regime == "none":
        return
    distills = t.regime in ("backbone", "two_stage", "joint")
    if distills and t.distill == "temporal_dino" and t.clip_len < 2:
        raise ConfigError(
            f"train.clip_len={t.clip_len}: must be >= 2 for train.distill=temporal_dino (the teacher's frame is not the student's)"
        )
    if distills and t.distill == "dino" and t.global_crops + t.local_crops < 2:
        raise ConfigError(
            f"train.global_crops={t.global_crops}, train.local_crops={t.local_crops}: must total >= 2 for train.distill=dino "
            "(the student's copy of the teacher's own view is no pair)"
        )
    stages = {"train.epochs": t.epochs} | ({"train.head_epochs": t.head_epochs} if t.regime == "two_stage" else {})
    for key, epochs in stages.items():
        if t.warmup_teacher_temp_epochs > epochs:
            raise ConfigError(f"train.warmup_teacher_temp_epochs={t.warmup_teacher_temp_epochs}: must be <= {key} ({epochs})")
    if t.steps_per_epoch * sum(stages.values()) > MAX_TOTAL_STEPS:
        raise ConfigError(
            f"train.steps_per_epoch={t.steps_per_epoch}: {' + '.join(stages)} = {sum(stages.values())} epochs of it exceed "
            f"{MAX_TOTAL_STEPS} optimiser steps (every schedule holds one value per step)"
        )


# ----------------------------------------------------------------------------- typing


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " | ".join(map(str, typing.get_args(tp)))
    if origin is tuple:
        args = typing.get_args(tp)
        inner = f"{_type_name(args[0])}, ..." if args[-1] is Ellipsis else ", ".join(map(_type_name, args))
        return f"list[{inner}]"
    return getattr(tp, "__name__", str(tp))


def _coerce(tp, value, key: str):
    def fail():
        raise ConfigError(f"{key}: expected {_type_name(tp)}, got {value!r}")

    origin = typing.get_origin(tp)
    if isinstance(value, _CliValue) and origin is Literal and all(isinstance(a, str) for a in typing.get_args(tp)):
        value = str(value)
    elif isinstance(value, _CliValue) and tp is not str:
        if origin is tuple and "," in value and not value.lstrip().startswith("["):
            # each item is parsed as the element type says, as a YAML list's would be
            value = [_CliValue(v.strip()) for v in value.split(",") if v.strip()]
        else:
            try:
                value = yaml.safe_load(value)
            except yaml.YAMLError:
                fail()
    if origin is Literal:
        # by type as well as value: 1 == True, but norm_last_layer=1 is not a boolean
        if not any(value == a and type(value) is type(a) for a in typing.get_args(tp)):
            raise ConfigError(f"{key}: expected one of {_type_name(tp)}, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if isinstance(value, (str, int, float)) and args[-1] is Ellipsis:
            value = [value]
        if not isinstance(value, (list, tuple)):
            fail()
        if args[-1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            fail()
        return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        return _coerce(next(a for a in args if a is not type(None)), value, key)
    if tp is bool:
        if not isinstance(value, bool):
            fail()
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail()
        return value
    if tp is float:
        if isinstance(value, str):
            # YAML 1.1 reads 1e-4 (no dot, unsigned exponent) as a string: take what float() takes
            try:
                value = float(value)
            except ValueError:
                fail()
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail()
        if not math.isfinite(value):
            raise ConfigError(f"{key}={value!r}: must be a finite number")
        return float(value)
    if tp is str:
        if not isinstance(value, (str, int, float)) or isinstance(value, bool):
            fail()
        return str(value)
    fail()


def _build(cls, tree, prefix: str):
    where = prefix.rstrip(".") or "top level"
    if not isinstance(tree, dict):
        raise ConfigError(f"{where}: expected a section (mapping), got {tree!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for k in tree:
        if k not in hints:
            near = difflib.get_close_matches(str(k), names, n=1)
            hint = f" (did you mean '{prefix}{near[0]}'?)" if near else ""
            raise ConfigError(f"unknown key '{prefix}{k}'{hint}; valid keys of {where}: {', '.join(names)}")
    kwargs = {}
    for name in names:
        if name not in tree:
            continue
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = _build(tp, tree[name], f"{prefix}{name}.")
        else:
            kwargs[name] = _coerce(tp, tree[name], f"{prefix}{name}")
    return cls(**kwargs)


# ----------------------------------------------------------------------------- output


def to_dict(cfg) -> dict[str, Any]:
    """Plain nested dict (tuples as lists) for YAML/JSON output."""

    def plain(v):
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(dataclasses.asdict(cfg))


def to_yaml(cfg) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)
