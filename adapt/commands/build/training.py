"""What a training run of ``train.*`` runs: its stages, the loop's settings, the step plans,
the distillation method, and the whole run in one call (``training_run``)."""

from __future__ import annotations

from pathlib import Path

from torch import nn

from adapt.augment.lowlight import LowLight
from adapt.commands.build.data import build_route, lookup, pretrain_frames, select_traversals, train_traversals
from adapt.commands.build.evaluation import build_fit_monitor, build_monitor
from adapt.commands.build.model import build_model, build_student, model_spec, train_precision
from adapt.config import Config, distill_settings, to_yaml
from adapt.data.traversal import Route
from adapt.errors import ConfigError
from adapt.evaluation.target import EvalTarget
from adapt.training import plan
from adapt.training.checkpoint import load_continuation, start_from
from adapt.training.distill import METHODS, DistillMethod
from adapt.training.plan import PlanMaker, TrainFrames
from adapt.training.run import Stage, TrainingRun
from adapt.training.settings import DistillSettings, LoopSettings, OptimSettings
from adapt.training.step import LossParams
from adapt.training.student import Teacher, evaluated_network
from adapt.utils.paths import cache_dir


def distill_method(cfg: Config) -> DistillMethod:
    """The method ``train.distill`` names, with its crops, on the config's plain values."""
    return lookup(METHODS, cfg.train.distill, "train.distill")(distill_settings(cfg))


def training_run(cfg: Config, device, world, route: Route | None = None, *, pretraining: bool = False) -> TrainingRun:
    """Everything a training run of ``cfg`` runs, with its student (and teacher) on ``device``
    and its step plans and monitor for this rank of ``world``: every config field that
    ``fit``, ``pretrain`` and ``check_run`` train with is read here. ``route`` is
    ``data.*``'s, read here unless given. A run trains on the train blocks of
    ``train.traversals`` and is evaluated on ``eval.split``; ``pretraining`` trains on every
    frame of the corpus and monitors the validation world ``pretrain.*`` names instead."""
    route = build_route(cfg.data) if route is None else route
    evaluation = None if pretraining else EvalTarget(route, *select_traversals(route, cfg.data, cfg.eval.split))
    data = pretrain_frames(route, cfg.data) if pretraining else TrainFrames(train_traversals(route, cfg))
    stages = stages_for(cfg)
    network = eval_network(cfg, stages)
    model, weights = build_model(cfg)
    check_training(cfg, stages, model.head)
    distill = any(s.distill for s in stages)
    student = build_student(cfg, model, distill).to(device)
    teacher = start_networks(cfg, student, distill, device)
    planner = build_plan_maker(cfg, data, world) if stages else None
    monitor = None
    if pretraining:
        # built on every rank: a validation world that cannot be read fails them all alike
        monitor = build_monitor(cfg, teacher.backbone, device)
    elif stages and cfg.eval.monitor_every and world.main:
        monitor = build_fit_monitor(cfg, lambda: evaluated_network(network, student, teacher), student, evaluation, device)
    return TrainingRun(
        stages=tuple(stages),
        model=model,
        weights=weights,
        spec=model_spec(cfg, weights),
        network=network,
        student=student,
        teacher=teacher,
        data=data,
        planner=planner,
        settings=loop_settings(cfg),
        precision=train_precision(cfg),
        device=device,
        world=world,
        monitor=monitor if world.main else None,
        monitor_every=cfg.pretrain.monitor_every if pretraining else cfg.eval.monitor_every,
        evaluation=evaluation,
    )


def start_networks(cfg: Config, student, distill: bool, device):
    """The EMA teacher of ``student`` (None without distillation), both started from
    ``train.init_state`` where it names a continuation state."""

    def teacher_of(s):
        return Teacher(s).to(device) if distill else None

    if not cfg.train.init_state:
        return teacher_of(student)
    path = Path(cfg.train.init_state)
    return start_from(load_continuation(path), path, student, teacher_of)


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
    if any(s.retrieval for s in stages) and not head.trainable:
        raise ConfigError(f"train.regime={t.regime}: head '{cfg.head.name}' has nothing to train (use salad, crisalad, netvlad or gem with head.gem.learn_p)")


def clip_settings(cfg: Config, data) -> dict:
    """The clip arguments of the step plans: whether the distillation pool holds clips, and
    their length, spacing and per-traversal frame stride (``video.clip_stride``, or
    ``clip_stride_s`` / ``clip_stride_m`` resolved on ``data``'s traversals where a stage
    distils on clips; elsewhere no clip is drawn, and a traversal without a clock need not fail)."""
    v = cfg.video
    clips = lookup(METHODS, cfg.train.distill, "train.distill").clips
    stride = v.clip_stride
    if clips and any(s.distill for s in stages_for(cfg)):
        stride = plan.clip_strides(data.traversals, v.clip_stride, v.clip_stride_s, v.clip_stride_m)
    return dict(clips=clips, clip_len=v.clip_len, clip_stride=stride, clip_spacing=v.clip_spacing)


def build_plan_maker(cfg: Config, data, world):
    t = cfg.train
    return PlanMaker(
        data,
        batch_ret=t.batch_ret,
        batch_dist=t.batch_dist,
        pos_window=cfg.infonce.pos_window,
        **clip_settings(cfg, data),
        steps_per_epoch=t.steps_per_epoch,
        seed=cfg.seed,
        world_size=world.size,
        rank=world.rank,
        # the backbone regime never pairs frames: its routes need not fit a retrieval batch
        retrieval=t.regime != "backbone",
        mask_radius_m=mask_radius_m(cfg),
    )


def mask_radius_m(cfg: Config) -> float:
    """InfoNCE's masking radius in metres: -1 takes the ground truth's ``data.radius_m``."""
    return cfg.infonce.mask_radius_m if cfg.infonce.mask_radius_m >= 0 else cfg.data.radius_m


def loop_settings(cfg: Config) -> LoopSettings:
    """The stage loop's settings (``adapt.training.loop``) from ``cfg``: schedules, losses, the
    distillation method, augmentation, caches and loader workers, as plain values."""
    t, o, d, n, low = cfg.train, cfg.optim, cfg.dino, cfg.infonce, cfg.lowlight
    losses = LossParams(
        infonce_temp=n.temp,
        symmetric=n.symmetric,
        mask_window=n.pos_window,
        mask_radius_m=mask_radius_m(cfg),
    )
    return LoopSettings(
        optim=OptimSettings(o.lr, o.lr_batch, o.min_lr, o.weight_decay, o.weight_decay_end, o.clip_grad),
        distill=DistillSettings(
            d.ema_momentum,
            d.ema_momentum_end,
            d.teacher_temp,
            d.warmup_teacher_temp,
            d.warmup_teacher_temp_epochs,
            d.center_momentum,
            d.freeze_last_layer_epochs,
        ),
        losses=losses,
        method=distill_method(cfg),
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
    return plan.largest_batches(data, cfg.infonce.pos_window, world_size=world_size, **clip_settings(cfg, data))
