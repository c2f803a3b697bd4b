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

from adapt.config import Config
from adapt.data.images import load_rgb, normalize, to_unit
from adapt.recipes import build
from adapt.recipes.fit import step_counts
from adapt.training.distributed import World
from adapt.training.feature_cache import init_head_from_features
from adapt.training.loop import StageRunner
from adapt.training.plan import TrainFrames
from adapt.training.student import Teacher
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
    plan_check(cfg)
    cfg = smallest_batches(cfg)
    device = resolve_device(cfg.runtime.device)
    route = build.build_route(cfg.data)
    database, _ = build.select_traversals(route, cfg.data, cfg.eval.split)
    build.extract_options(cfg), build.search_options(cfg)
    stages = build.stages_for(cfg)
    build.eval_network(cfg, stages)
    model, _ = build.build_model(cfg)
    build.check_training(cfg, stages, model.head)
    precision = build.train_precision(cfg)
    data = TrainFrames(build.train_traversals(route, cfg))
    if hasattr(model.head, "init_from_features"):
        init_head_from_features(model.head, model.backbone, data.frames, cfg.data.image_size, cfg.data.crop_ratio, device, precision, max_frames=8)
    if not stages:
        model.to(device).eval()
        x = normalize(to_unit(load_rgb(database.frames[0], cfg.data.image_size, cfg.data.crop_ratio)))
        with torch.no_grad():
            model(x[None].to(device))
        return
    distill = any(s.distill for s in stages)
    student = build.build_student(cfg, model, distill).to(device)
    teacher = Teacher(student).to(device) if distill else None
    planner = build.build_plan_maker(cfg, data, World())
    with tempfile.TemporaryDirectory() as tmp:
        runner = StageRunner(build.loop_settings(cfg), student, teacher, data, planner, device, precision, World(), Path(tmp), Path(tmp) / "last.pt")
        runner.init_center()
        for i, stage in enumerate(stages):
            planner.steps(stage.retrieval, stage.distill)
            batch = runner.batches(stage, planner.plan(i, 0, stage.retrieval, stage.distill), None, None)[0]
            student.train()
            with torch.no_grad():
                runner.losses(stage, batch, cfg.dino.warmup_teacher_temp, None)
