"""One training run as the stage loop and the training commands read it (``TrainingRun``): its
stages, networks, frames, step plans, settings and monitor, as plain objects.
``adapt.commands.build.training_run`` assembles it from a config; nothing here sees one."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from adapt.evaluation.target import EvalTarget
from adapt.models.vpr import VPRModel
from adapt.training.distributed import World
from adapt.training.plan import PlanMaker, TrainFrames
from adapt.training.settings import LoopSettings
from adapt.training.student import Student, Teacher


@dataclass(frozen=True)
class Stage:
    name: str
    epochs: int
    warmup_epochs: int
    retrieval: bool  # InfoNCE branch runs
    distill: bool  # DINO branch runs
    train_backbone: bool  # else the backbone is frozen (and its tokens may be cached)


@dataclass(frozen=True)
class TrainingRun:
    stages: tuple[Stage, ...]  # empty for train.regime=none
    model: VPRModel  # the student's backbone and head
    weights: str  # where the backbone's weights came from (for tables and model.pt)
    spec: dict  # what model.pt records to rebuild the network
    network: str  # what is evaluated after training: student | teacher
    student: Student
    teacher: Teacher | None  # the EMA teacher, when a stage distils
    data: TrainFrames  # the frames trained on
    planner: PlanMaker | None  # the step plans of this rank, when something trains
    settings: LoopSettings
    precision: str  # training autocast
    device: torch.device  # where student and teacher are
    world: World  # the ranks the planner splits the steps over
    monitor: Callable[[], dict] | None  # on the main rank only
    monitor_every: int  # steps between monitor rows; 0: at the start and the end only
    # the traversals the network is evaluated on; none for pretraining, whose validation
    # world is its monitor's
    evaluation: EvalTarget | None
