"""Will this config train? Build what ``fit`` builds and run one forward pass, training nothing.

``plan_check`` is the cheap part (read the route, build the step plans: what fails at config
time, e.g. a retrieval batch that the train blocks cannot fill); ``check_run`` adds the model,
the first batch of every stage and one forward pass of the losses on it (or, without training,
one evaluation image), so missing weights, datasets and shape errors surface before hours of
training. Both raise the error ``fit`` would raise.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import torch

from adapt.commands import build
from adapt.commands.fit import step_counts
from adapt.config import Config
from adapt.data.images import load_rgb, normalize, to_unit
from adapt.training.distributed import World
from adapt.training.feature_cache import init_head_from_features
from adapt.training.loop import StageRunner
from adapt.training.plan import TrainFrames
from adapt.utils.device import resolve_device


def plan_check(cfg: Config, routes: dict | None = None) -> dict[str, int]:
    """The step counts of ``cfg``'s training (``fit.step_counts``); raises where the data
    cannot make the plan. ``routes`` caches the routes read, by ``cfg.data``, across calls."""
    routes = {} if routes is None else routes
    if cfg.data not in routes:
        routes[cfg.data] = build.build_route(cfg.data)
    route = routes[cfg.data]
    build.select_traversals(route, cfg.data, cfg.eval.split)
    stages = build.stages_for(cfg)
    build.eval_network(cfg, stages)
    if not stages:
        return {"distill_steps": 0, "retrieval_steps": 0}
    planner = build.build_plan_maker(cfg, TrainFrames(build.train_traversals(route, cfg)), World())
    return step_counts(stages, planner)


def smallest_batches(cfg: Config) -> Config:
    """``cfg`` with the smallest batches that still run every branch: 2 retrieval pairs (an
    anchor needs a negative) and 1 distillation sample. A full-size first batch proves no more
    than its plan, which ``plan_check`` checks at the configured sizes, and costs a minute on
    a CPU."""
    return dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, batch_ret=min(cfg.train.batch_ret, 2), batch_dist=min(cfg.train.batch_dist, 1)))


def check_run(cfg: Config) -> None:
    """Everything ``fit(cfg)`` builds before its first optimiser step (its step plans at the
    configured batch sizes), then one forward pass per stage (without gradients) on the first
    batch of the smallest batches (``smallest_batches``). Retrieval images are always decoded
    here, where a frozen-backbone stage would read cached tokens."""
    routes = {}
    plan_check(cfg, routes)
    # bad evaluation settings fail here, where fit would fail only after training
    build.extract_options(cfg), build.search_options(cfg)
    cfg = smallest_batches(cfg)
    run = build.training_run(cfg, resolve_device(cfg.runtime.device), World(), routes[cfg.data])
    model, device = run.model, run.device
    if hasattr(model.head, "init_from_features"):
        init_head_from_features(model.head, model.backbone, run.data.frames, cfg.data.image_size, cfg.data.crop_ratio, device, run.precision, max_frames=8)
    if not run.stages:
        model.to(device).eval()
        x = normalize(to_unit(load_rgb(run.evaluation.database.frames[0], cfg.data.image_size, cfg.data.crop_ratio)))
        with torch.no_grad():
            model(x[None].to(device))
        return
    with tempfile.TemporaryDirectory() as tmp:
        runner = StageRunner(run, Path(tmp), Path(tmp) / "last.pt")
        runner.init_center()
        for i, stage in enumerate(run.stages):
            run.planner.steps(stage.retrieval, stage.distill)
            batch = runner.batches(stage, run.planner.plan(i, 0, stage.retrieval, stage.distill), None, None)[0]
            run.student.train()
            with torch.no_grad():
                runner.losses(stage, batch, cfg.dino.warmup_teacher_temp, None)
