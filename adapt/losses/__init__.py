"""Training losses as pure functions of tensors; ``LOSSES`` names the per-term losses."""

from adapt.losses.combine import combine_losses
from adapt.losses.dino import dino_loss, update_center
from adapt.losses.dora import dora_loss, mask_images, sinkhorn_knopp, track_objects
from adapt.losses.infonce import info_nce, near_duplicate_mask

LOSSES = {
    "infonce": info_nce,
    "dino": dino_loss,
    "dora": dora_loss,
}

__all__ = [
    "LOSSES",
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
