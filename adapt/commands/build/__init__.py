"""The one place that maps configuration to constructor arguments, by concern: ``data``,
``model``, ``evaluation`` and ``training``; every training command assembles its run in one
call (``training_run``).

Modules (heads, backbones, datasets, losses) take plain arguments and never see a config
object; everything that reads ``cfg`` fields to build something lives here. Part of
``adapt.commands``: it imports the config and every layer below it, never ``adapt.routes`` or
``adapt.cli``; the other commands import it.
"""

from adapt.commands.build.data import (
    build_route,
    build_val_world,
    cut_blocks,
    data_summary,
    lookup,
    pretrain_frames,
    select_traversals,
    split_route,
    train_traversals,
)
from adapt.commands.build.evaluation import (
    build_fit_monitor,
    build_monitor,
    extract_options,
    search_options,
    sequence_options,
)
from adapt.commands.build.model import (
    backbone_args,
    build_backbone,
    build_dino_head,
    build_head,
    build_model,
    build_student,
    check_patch_multiple,
    eval_precision,
    head_args,
    model_spec,
    train_precision,
)
from adapt.commands.build.training import (
    build_plan_maker,
    check_training,
    distill_method,
    eval_network,
    largest_batches,
    loop_settings,
    stages_for,
    training_run,
)

__all__ = [
    "backbone_args",
    "build_backbone",
    "build_dino_head",
    "build_fit_monitor",
    "build_head",
    "build_model",
    "build_monitor",
    "build_plan_maker",
    "build_route",
    "build_student",
    "build_val_world",
    "check_patch_multiple",
    "check_training",
    "cut_blocks",
    "data_summary",
    "distill_method",
    "eval_network",
    "eval_precision",
    "extract_options",
    "head_args",
    "largest_batches",
    "lookup",
    "loop_settings",
    "model_spec",
    "pretrain_frames",
    "search_options",
    "select_traversals",
    "sequence_options",
    "split_route",
    "stages_for",
    "train_precision",
    "train_traversals",
    "training_run",
]
