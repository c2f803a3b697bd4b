"""The one place that maps configuration to constructor arguments, by concern: ``data``,
``model``, ``evaluation`` and ``training``; ``fit`` calls ``training_setup`` once.

Modules (heads, backbones, datasets, losses) take plain arguments and never see a config
object; everything that reads ``cfg`` fields to build something lives here. Part of the
recipes layer: it imports the config and every layer below it, never ``adapt.routes`` or
``adapt.cli``; the other recipes import it.
"""

from adapt.recipes.build.data import (
    lookup,
    build_route,
    split_route,
    cut_blocks,
    data_summary,
    select_traversals,
    train_traversals,
    pretrain_frames,
    build_val_world,
)
from adapt.recipes.build.model import (
    head_args,
    build_head,
    warn_few_patches,
    backbone_args,
    build_backbone,
    model_spec,
    eval_precision,
    train_precision,
    build_model,
    check_patch_multiple,
    build_student,
    build_dino_head,
)
from adapt.recipes.build.evaluation import (
    extract_options,
    search_options,
    sequence_options,
    build_monitor,
    build_fit_monitor,
)
from adapt.recipes.build.training import (
    build_multicrop,
    TrainingSetup,
    training_setup,
    stages_for,
    eval_network,
    check_training,
    build_plan_maker,
    loop_settings,
    largest_batches,
)

__all__ = [
    "TrainingSetup",
    "backbone_args",
    "build_backbone",
    "build_dino_head",
    "build_fit_monitor",
    "build_head",
    "build_model",
    "build_monitor",
    "build_multicrop",
    "build_plan_maker",
    "build_route",
    "build_student",
    "build_val_world",
    "check_patch_multiple",
    "check_training",
    "cut_blocks",
    "data_summary",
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
    "training_setup",
    "warn_few_patches",
]
