"""One optimiser step's losses: the retrieval branch (InfoNCE on temporal pairs) and the
distillation branch (DINO between EMA teacher and student crops)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from adapt.losses import dino_loss, info_nce, near_duplicate_mask
from adapt.training.feature_cache import FeatureCache
from adapt.training.model import Student, Teacher


@dataclass(frozen=True)
class LossParams:
    infonce_temp: float = 0.07
    symmetric: bool = False
    student_temp: float = 0.1
    skip_same_view: bool = True  # False for video clips: no student crop is a teacher crop
    mask_window: int = 3  # in-batch frames within this many ids of an anchor are not its negatives
    mask_radius_m: float = 0.0  # ... nor those within these metres of it (0: frame ids only)


def retrieval_loss(student: Student, batch: dict, params: LossParams, cache: FeatureCache | None, device) -> torch.Tensor:
    """Anchors and positives go through the model as one batch, so a cross-image head
    (CriSALAD) attends over the same set of images that InfoNCE contrasts. The batch's frame
    keys mask each anchor's near-duplicates (same traversal, within the window or radius)."""
    if cache is not None:
        idx = torch.cat([batch["anchor_idx"], batch["positive_idx"]])
        cls, patches = cache.get(idx, device)
        desc = student.head(patches, cls, cache.grid)
    else:
        images = torch.cat([batch["anchor"], batch["positive"]]).to(device, non_blocking=True)
        desc = student.vpr()(images)
    anchor, positive = desc.float().chunk(2)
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


def distill_loss(
    student: Student, teacher: Teacher, batch: dict, center: torch.Tensor, teacher_temp: float, params: LossParams, device
) -> tuple[torch.Tensor, torch.Tensor]:
    """DINO loss and the teacher's mean output over this rank's batch (for the centre)."""
    t_crops = [c.to(device, non_blocking=True) for c in batch["teacher"]]
    s_crops = [c.to(device, non_blocking=True) for c in batch["student"]]
    t_out = teacher(t_crops)
    s_out = student.distill_outputs(s_crops)
    loss = dino_loss(
        s_out,
        t_out,
        center,
        student_temp=params.student_temp,
        teacher_temp=teacher_temp,
        n_global=len(t_out),
        skip_same_view=params.skip_same_view,
    )
    return loss, torch.cat(t_out).float().mean(dim=0, keepdim=True)
