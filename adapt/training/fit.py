"""``fit(cfg)``: the one training loop behind every regime of the paper, then evaluation.

| regime     | stages                                       | losses                      |
| ---------- | -------------------------------------------- | --------------------------- |
| none       | -                                            | - (evaluation only)         |
| backbone   | backbone                                     | distillation (train.distill)|
| head       | head (frozen backbone, cached tokens)        | InfoNCE                     |
| two_stage  | backbone, then head                          | distillation, then InfoNCE  |
| joint      | joint                                        | l_ret InfoNCE + l_dist dist.|

Training reads only the train blocks of the route's traversals; evaluation reads the
``eval.split`` blocks, with the network ``eval.network`` names (the EMA teacher's backbone
for ``backbone``, else the student). A run directory that already holds a checkpoint of the
same config is resumed from it, so a killed run (or grid cell) continues where it stopped.
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

import numpy as np
import torch

from adapt import build
from adapt.config import Config, to_yaml
from adapt.errors import ConfigError, DataError
from adapt.evaluation.run import evaluate_and_save, require_output_dirs
from adapt.models.portable import save_model
from adapt.models.vpr import VPRModel
from adapt.runs import claim_run_dir, holds_other_config, prepare_run_dir, read_json, run_dir_of, seed_everything
from adapt.training import distributed
from adapt.training.checkpoint import RESUME_KEYS, load_checkpoint
from adapt.training.data import TrainFrames
from adapt.training.loop import Stage, StageRunner
from adapt.training.model import Teacher
from adapt.utils.console import notice
from adapt.utils.device import resolve_device
from adapt.utils.lock import exclusive

log = logging.getLogger(__name__)


def stages_for(cfg: Config) -> list[Stage]:
    t = cfg.train
    warm = min(t.warmup_epochs, t.epochs - 1)
    head_epochs = t.head_epochs if t.regime == "two_stage" else t.epochs
    backbone = Stage("backbone", t.epochs, warm, retrieval=False, distill=True, train_backbone=True)
    head = Stage("head", head_epochs, min(t.warmup_epochs, head_epochs - 1), retrieval=True, distill=False, train_backbone=False)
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


def check_training(cfg: Config, stages: list[Stage], head: torch.nn.Module) -> None:
    t = cfg.train
    if t.lr_batch < 1:
        raise ConfigError(f"train.lr_batch: must be >= 1, got {t.lr_batch}")
    if any(s.epochs < 1 for s in stages):
        raise ConfigError(f"train.epochs/train.head_epochs: every stage needs >= 1 epoch for regime '{t.regime}'")
    if any(s.retrieval for s in stages) and not getattr(head, "trainable", True):
        raise ConfigError(f"train.regime={t.regime}: head '{cfg.head.name}' has nothing to train (use salad, crisalad, netvlad or gem with gem_learn_p)")


def train_traversals(route, cfg: Config):
    names = cfg.train.traversals or tuple(route.traversals)
    return [build.cut_block(route.traversal(name), cfg.data, "train") for name in names]


@torch.no_grad()
def init_head_from_features(head, backbone, frames, size, crop_ratio, device, precision, max_frames: int = 256) -> None:
    """Fit a VLAD vocabulary / NetVLAD centroids on patch tokens of (up to) ``max_frames``
    evenly spaced training frames, as AnyLoc builds its map-specific vocabulary."""
    from adapt.training.feature_cache import FeatureCache

    pick = np.unique(np.linspace(0, len(frames) - 1, min(max_frames, len(frames))).round().astype(int))
    cache = FeatureCache.build(backbone, [frames[i] for i in pick], size, crop_ratio=crop_ratio, device=device, precision=precision)
    patches = torch.as_tensor(cache.tokens[:, 1:]).float().reshape(-1, cache.tokens.shape[-1])
    (head.fit if hasattr(head, "fit") else head.init_from_features)(patches)


def start_process(cfg: Config):
    """The device and the distributed world of a training command (one GPU per rank under
    torchrun), with every generator seeded."""
    device = resolve_device(cfg.train.device if cfg.train.device != "auto" else cfg.eval.device)
    world = distributed.init(device.type)
    if world.size > 1 and device.type == "cuda":
        device = torch.device("cuda", world.local_rank)
    seed_everything(cfg.seed)
    return device, world


@contextlib.contextmanager
def locked_run_dir(cfg: Config, world, overwrite: bool = False, command: str = "train"):
    """``<out_dir>/<name>``, checked writable, its lock held by the main rank for the block:
    one writer per run dir for every training command. A dir of another config's run is
    refused here, before anything is built, unless ``overwrite``."""
    require_output_dirs(cfg)
    run_dir = run_dir_of(cfg)
    with exclusive(run_dir) if world.main else contextlib.nullcontext():
        claim_run_dir(run_dir, cfg, overwrite, command)
        notice(f"run dir: {run_dir}")
        yield run_dir


def fit(cfg: Config, argv: list[str] | None = None, overwrite: bool = False) -> Path:
    """Train and evaluate ``cfg`` in ``<out_dir>/<name>/`` under the run dir's lock; a run of
    another config there is refused, or with ``overwrite`` moved to ``superseded/``."""
    device, world = start_process(cfg)
    with locked_run_dir(cfg, world, overwrite) as run_dir:
        _fit(cfg, argv, device, world, run_dir, overwrite)
    return run_dir


def _fit(cfg: Config, argv: list[str] | None, device, world, run_dir: Path, overwrite: bool) -> None:
    route = build.build_route(cfg.data)
    database, queries = build.select_traversals(route, cfg.data, cfg.eval.split)
    stages = stages_for(cfg)
    network = eval_network(cfg, stages)
    model, weights = build.build_model(cfg)
    check_training(cfg, stages, model.head)
    distill = any(s.distill for s in stages)
    student = build.build_student(cfg, model, distill).to(device)
    teacher = Teacher(student).to(device) if distill else None
    data = TrainFrames(train_traversals(route, cfg))
    ckpt_path = run_dir / "checkpoints" / "last.pt"
    # before the first write: a refused rerun leaves the run as it was, still resumable
    state = resume_state(ckpt_path, cfg, overwrite=overwrite and holds_other_config(run_dir, cfg))
    if world.main:
        prepare_run_dir(cfg, argv, overwrite)
    distributed.barrier(world)
    if not stages:
        notice(f"train.regime=none: nothing is trained; evaluating {cfg.model.backbone} with head {cfg.head.name} as built"
               + (" (its vocabulary fitted to the train blocks)" if hasattr(model.head, "fit") or hasattr(model.head, "init_from_features") else ""))
    precision = "bf16" if cfg.train.precision == "auto" else cfg.train.precision
    if state is None and (hasattr(model.head, "fit") or hasattr(model.head, "init_from_features")):
        init_head_from_features(model.head, model.backbone, data.frames, cfg.data.image_size, cfg.data.crop_ratio, device, precision)

    steps = {"distill_steps": 0, "retrieval_steps": 0}
    if stages:
        planner = build.build_plan_maker(cfg, data, world)
        steps = step_counts(stages, planner)
        monitor = None
        if cfg.eval.monitor_every and world.main:
            monitor = build.build_fit_monitor(cfg, lambda: evaluated_network(network, student, teacher), student, route, database, queries, device)
        runner = StageRunner(cfg, student, teacher, data, planner, device, precision, world, run_dir, ckpt_path,
                             monitor=monitor, monitor_every=cfg.eval.monitor_every)
        runner.run(stages, state)

    evaluated = evaluated_network(network, student, teacher)
    fingerprint = evaluated.fingerprint()
    fingerprints = distributed.all_gather_strings(fingerprint, world)
    if len(set(fingerprints)) > 1:
        raise DataError(f"ranks diverged after training: weight fingerprints {fingerprints}")
    if world.main:
        save_model(run_dir / "model.pt", evaluated, build.model_spec(cfg, weights))
        evaluate_and_save(
            cfg,
            evaluated,
            route,
            database,
            queries,
            run_dir,
            weights,
            network=network,
            **steps,
            regime=cfg.train.regime,
            train_frames=len(data),
            rank_fingerprints=fingerprints,
        )
    distributed.barrier(world)
    distributed.shutdown(world)


def evaluated_network(network: str, student, teacher) -> VPRModel:
    """What ``eval.network`` evaluates: the teacher's backbone with the student's head (the
    teacher has no retrieval head), or the student."""
    return VPRModel(teacher.backbone, student.head) if network == "teacher" else student.vpr()


def step_counts(stages: list[Stage], planner) -> dict[str, int]:
    """Optimiser steps that run each branch, summed over every stage and epoch."""
    out = {"distill_steps": 0, "retrieval_steps": 0}
    for s in stages:
        n = s.epochs * planner.steps(s.retrieval, s.distill)
        out["distill_steps"] += n if s.distill else 0
        out["retrieval_steps"] += n if s.retrieval else 0
    return out


def resume_state(path: Path, cfg: Config, command: str = "train", overwrite: bool = False) -> dict | None:
    """The checkpoint to continue from, if the run dir has one for this very config; none
    when ``overwrite`` moves the run dir's other run aside (its checkpoint with it)."""
    if not path.exists() or overwrite:
        return None
    state = load_checkpoint(path, RESUME_KEYS)
    if state.get("config") != to_yaml(cfg):
        raise ConfigError(
            f"{path} belongs to a different config; resume with `adapt {command} --resume {path.parent.parent}`, "
            "choose another name= or add --overwrite"
        )
    log.info("resuming %s from stage %d epoch %d step %d", cfg.name, state["stage"], state["epoch"], state["step"])
    return state


def resume_config(run_dir: Path) -> Path:
    """The saved config of a run dir, for ``adapt train|pretrain --resume RUN_DIR``."""
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise DataError(f"--resume: {run_dir} has no config.yaml (not a run directory)")
    if (Path(run_dir) / "metrics.json").is_file():
        log.info("%s already finished (metrics.json: %s)", run_dir, read_json(Path(run_dir) / "metrics.json").get("queries"))
    return path

