"""Training losses as pure functions of tensors: InfoNCE on temporal pairs (``infonce``), DINO
self-distillation and its centre (``dino``), DoRA's object-level distillation (``dora``), and
their weighted sum (``combine``). EMA teachers, schedules and parameter groups live in
``adapt.training``. Layer 2, beside ``adapt.models`` and ``adapt.deploy``: may import those and the
layers below, though pure functions of tensors need only ``adapt.utils`` and ``adapt.errors``."""

from adapt.losses.combine import combine_losses
from adapt.losses.dino import dino_loss, update_center
from adapt.losses.dora import dora_loss, mask_images, sinkhorn_knopp, track_objects
from adapt.losses.infonce import info_nce, near_duplicate_mask

__all__ = [
    "combine_losses",
    "dino_loss",
    "dora_loss",
    "info_nce",
    "mask_images",
    "near_duplicate_mask",
    "sinkhorn_knopp",
    "track_objects",
    "update_center",
]
