"""Training losses as pure functions of tensors; ``LOSSES`` names the per-term losses."""

from adapt.losses.combine import combine_losses
from adapt.losses.dino import dino_loss, update_center
from adapt.losses.infonce import info_nce, near_duplicate_mask

LOSSES = {
    "infonce": info_nce,
    "dino": dino_loss,
}

__all__ = ["LOSSES", "combine_losses", "dino_loss", "info_nce", "near_duplicate_mask", "update_center"]
