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
from collections.abc import Sequence
from pathlib import Path

import torch

from adapt.commands import build
from adapt.commands.eval import evaluate_and_save
from adapt.commands.runs import claim_run_dir, holds_other_config, prepare_run_dir, require_output_dirs, run_dir_of, seed_everything
from adapt.config import Config, to_yaml
from adapt.data.traversal import Route
from adapt.errors import ConfigError, DataError
from adapt.models.portable import save_model
from adapt.training import distributed
from adapt.training.checkpoint import RESUME_KEYS, load_checkpoint
from adapt.training.feature_cache import init_head_from_features
from adapt.training.loop import StageRunner
from adapt.training.run import Stage
from adapt.training.student import evaluated_network
from adapt.utils.console import notice
from adapt.utils.device import resolve_device
from adapt.utils.io import read_json_object
from adapt.utils.lock import exclusive

log = logging.getLogger(__name__)


def start_process(cfg: Config):
    """The device and the distributed world of a training command (one GPU per rank under
    torchrun), with every generator seeded."""
    device = resolve_device(cfg.runtime.device)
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


def fit(cfg: Config, argv: list[str] | None = None, overwrite: bool = False, route: Route | None = None) -> Path:
    """Train and evaluate ``cfg`` in ``<out_dir>/<name>/`` under the run dir's lock; a run of
    another config there is refused, or with ``overwrite`` moved to ``superseded/``. ``route``
    is ``cfg.data``'s when a caller has read it already."""
    device, world = start_process(cfg)
    with locked_run_dir(cfg, world, overwrite) as run_dir:
        _fit(cfg, argv, device, world, run_dir, overwrite, route)
    return run_dir


def _fit(cfg: Config, argv: list[str] | None, device, world, run_dir: Path, overwrite: bool, route: Route | None) -> None:
    run = build.training_run(cfg, device, world, route)
    ckpt_path = run_dir / "checkpoints" / "last.pt"
    # before the first write: a refused rerun leaves the run as it was, still resumable
    state = resume_state(ckpt_path, cfg, overwrite=overwrite and holds_other_config(run_dir, cfg))
    if world.main:
        prepare_run_dir(cfg, argv, overwrite)
    distributed.barrier(world)
    fits_vocabulary = hasattr(run.model.head, "init_from_features")
    if not run.stages:
        notice(
            f"train.regime=none: nothing is trained; evaluating {cfg.model.backbone} with head {cfg.head.name} as built"
            + (" (its vocabulary fitted to the train blocks)" if fits_vocabulary else "")
        )
    # a continuation's head comes from its state: fitting the vocabulary again would discard it
    if state is None and fits_vocabulary and not cfg.train.init_state:
        init_head_from_features(run.model.head, run.model.backbone, run.data.frames, run.settings.image_size, run.settings.crop_ratio, device, run.precision)

    steps = {"distill_steps": 0, "retrieval_steps": 0}
    if run.stages:
        steps = step_counts(run.stages, run.planner)
        StageRunner(run, run_dir, ckpt_path).run(state)

    evaluated = evaluated_network(run.network, run.student, run.teacher)
    # with an EMA teacher both networks are evaluated: regimes that evaluate different ones by
    # default (backbone: teacher, joint: student) can then be compared network for network
    others = {}
    if run.teacher is not None:
        other = "student" if run.network == "teacher" else "teacher"
        others[other] = evaluated_network(other, run.student, run.teacher)
    fingerprints = distributed.all_gather_strings(evaluated.fingerprint(), world)
    if len(set(fingerprints)) > 1:
        raise DataError(f"ranks diverged after training: weight fingerprints {fingerprints}")
    if world.main:
        save_model(run_dir / "model.pt", evaluated, run.spec)
        evaluate_and_save(
            cfg,
            run.evaluation,
            evaluated,
            run_dir,
            run.weights,
            network=run.network,
            others=others,
            **steps,
            regime=cfg.train.regime,
            train_frames=len(run.data),
            rank_fingerprints=fingerprints,
        )
    distributed.barrier(world)
    distributed.shutdown(world)


def step_counts(stages: Sequence[Stage], planner) -> dict[str, int]:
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
            f"{path} belongs to a different config; resume with `adapt {command} --resume {path.parent.parent}`, choose another name= or add --overwrite"
        )
    log.info("resuming %s from stage %d epoch %d step %d", cfg.name, state["stage"], state["epoch"], state["step"])
    return state


def resume_config(run_dir: Path) -> Path:
    """The saved config of a run dir, for ``adapt train|pretrain --resume RUN_DIR``."""
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise DataError(f"--resume: {run_dir} has no config.yaml (not a run directory)")
    if (Path(run_dir) / "metrics.json").is_file():
        log.info("%s already finished (metrics.json: %s)", run_dir, read_json_object(Path(run_dir) / "metrics.json").get("queries"))
    return path
