"""One optimiser step's parts besides the distillation method's (``adapt.training.distill``): the
student's inputs and the retrieval branch's loss (InfoNCE on temporal pairs).

A step runs in three parts, so that the student is called once (one forward pass of
DistributedDataParallel per backward): the method's teacher targets (``DistillMethod.targets``),
then ``Student.forward`` on ``student_inputs``, then the losses of its outputs
(``retrieval_loss``, ``DistillMethod.loss``)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from adapt.losses import info_nce, near_duplicate_mask
from adapt.training.distill import DistillTargets
from adapt.training.feature_cache import FeatureCache
from adapt.training.student import StudentInputs


@dataclass(frozen=True)
class LossParams:
    """The retrieval loss's parameters."""

    infonce_temp: float = 0.07
    symmetric: bool = False
    mask_window: int = 3  # in-batch frames within this many ids of an anchor are not its negatives
    mask_radius_m: float = 0.0  # ... nor those within these metres of it (0: frame ids only)


def student_inputs(batch: dict, retrieval: bool, cache: FeatureCache | None, targets: DistillTargets | None, device) -> StudentInputs:
    """Anchors and positives go through the model as one batch, so a cross-image head
    (CriSALAD) attends over the same set of images that InfoNCE contrasts."""
    images = tokens = None
    if retrieval and cache is not None:
        cls, patches = cache.get(torch.cat([batch["anchor_idx"], batch["positive_idx"]]), device)
        tokens = (patches, cls, cache.grid)
    elif retrieval:
        images = torch.cat([batch["anchor"], batch["positive"]]).to(device, non_blocking=True)
    return StudentInputs(images, tokens, targets.views if targets is not None else None)


def retrieval_loss(descriptors: torch.Tensor, batch: dict, params: LossParams) -> torch.Tensor:
    """InfoNCE of the anchors' descriptors against the positives'; the batch's frame keys mask
    each anchor's near-duplicates (same traversal, within the window or radius)."""
    anchor, positive = descriptors.float().chunk(2)
    ignore = near_duplicate_mask(
        batch["anchor_traversal"],
        batch["anchor_id"],
        batch["positive_traversal"],
        batch["positive_id"],
        params.mask_window,
        batch.get("anchor_pos"),
        batch.get("positive_pos"),
        params.mask_radius_m,
    )
    return info_nce(anchor, positive, params.infonce_temp, params.symmetric, ignore.to(anchor.device))
