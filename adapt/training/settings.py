"""What the stage loop reads, as plain values: the optimiser's schedules, the EMA teacher and
DINO's temperatures, the retrieval loss's parameters, the distillation method, the retrieval
branch's augmentation, caches and workers.
``adapt.commands.build.loop_settings`` makes them from a config; the loop never sees one."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from adapt.augment.lowlight import LowLight
from adapt.training.distill import DistillMethod
from adapt.training.step import LossParams


@dataclass(frozen=True)
class OptimSettings:
    """AdamW's schedules: the peak learning rate is ``lr * lr_batch * world size / 256``."""

    lr: float
    lr_batch: int
    min_lr: float
    weight_decay: float
    weight_decay_end: float
    clip_grad: float  # per-parameter gradient-norm clip; 0 disables


@dataclass(frozen=True)
class DistillSettings:
    """The EMA teacher, its temperature schedule and centring, and the DINO head's frozen last layer."""

    ema_momentum: float
    ema_momentum_end: float
    teacher_temp: float
    warmup_teacher_temp: float
    warmup_teacher_temp_epochs: int
    center_momentum: float
    freeze_last_layer_epochs: int


@dataclass(frozen=True)
class LoopSettings:
    """Everything the stage loop reads, as plain values (``adapt.commands.build.loop_settings``
    makes it from a config)."""

    optim: OptimSettings
    distill: DistillSettings
    losses: LossParams  # the retrieval loss's
    method: DistillMethod  # train.distill's crops, teacher targets and loss (for stages that distil)
    lowlight: LowLight | None  # the retrieval branch's augmentation, None when off
    l_ret: float  # loss weights of l_ret * InfoNCE + l_dist * distillation where both run
    l_dist: float
    trainable_blocks: int  # blocks trained, counted from the last; -1: the whole backbone
    checkpoint_every: int  # also checkpoint every N steps inside an epoch; 0: epochs only
    num_workers: int  # data-loader worker processes
    image_size: tuple[int, int]  # the retrieval branch's input size
    crop_ratio: float
    crop_source_side: int  # frames are decoded this large before multi-crop
    feature_cache: str  # memory | disk | none: frozen-backbone tokens of head stages
    feature_cache_dir: Path | None  # the disk cache's folder
    cache_batch_size: int  # images per forward pass while the token cache fills
    config_yaml: str  # the resolved config, kept in every checkpoint (resume checks it)
