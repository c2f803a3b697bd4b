"""One optimiser step's losses: the retrieval branch (InfoNCE on temporal pairs) and the
distillation branch (DINO or DoRA between EMA teacher and student crops).

A step runs in three parts, so that the student is called once (one forward pass of
DistributedDataParallel per backward): the teacher's targets (``distill_targets``), then
``Student.forward`` on ``student_inputs``, then the losses of its outputs (``retrieval_loss``,
``distill_loss``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from adapt.errors import ConfigError
from adapt.losses import dino_loss, dora_loss, info_nce, mask_images, near_duplicate_mask, track_objects
from adapt.training.feature_cache import FeatureCache
from adapt.training.student import StudentInputs, Teacher


@dataclass(frozen=True)
class LossParams:
    infonce_temp: float = 0.07
    symmetric: bool = False
    student_temp: float = 0.1
    skip_same_view: bool = True  # False for clips: no student crop is a teacher crop
    mask_window: int = 3  # in-batch frames within this many ids of an anchor are not its negatives
    mask_radius_m: float = 0.0  # ... nor those within these metres of it (0: frame ids only)
    distill: str = "dino"  # dino and temporal_dino share the DINO loss; dora tracks objects
    dora_objects: int = 3
    dora_sinkhorn_iters: int = 30
    dora_sinkhorn_eps: float = 0.05


@dataclass(frozen=True)
class DistillTargets:
    """The teacher's side of a distillation step."""

    teacher: list[torch.Tensor]  # its DINO-head outputs per global view
    views: Callable[[], list[torch.Tensor]]  # the student's views (dora: its masked ones first)
    masked: int  # how many of the student's views are DoRA's masked copies (0: DINO)
    mean: torch.Tensor  # the teacher's mean output over this rank's batch (for the centre)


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


def distill_targets(teacher: Teacher, batch: dict, params: LossParams, device) -> DistillTargets:
    """What ``params.distill`` distils from the teacher, and the student's views of the batch."""
    if params.distill == "dora":
        return _dora_targets(teacher, batch, params, device)
    t_out = teacher([c.to(device, non_blocking=True) for c in batch["teacher"]])
    s_crops = [c.to(device, non_blocking=True) for c in batch["student"]]
    return DistillTargets(t_out, lambda: s_crops, 0, torch.cat(t_out).float().mean(dim=0, keepdim=True))


def distill_loss(student_out: list[torch.Tensor], targets: DistillTargets, center: torch.Tensor, teacher_temp: float, params: LossParams) -> torch.Tensor:
    """The distillation loss of ``params.distill`` between the student's outputs per view and
    the teacher's."""
    if params.distill == "dora":
        m = targets.masked
        return dora_loss(student_out[:m], student_out[m:], targets.teacher, center, student_temp=params.student_temp, teacher_temp=teacher_temp)
    return dino_loss(
        student_out,
        targets.teacher,
        center,
        student_temp=params.student_temp,
        teacher_temp=teacher_temp,
        n_global=len(targets.teacher),
        skip_same_view=params.skip_same_view,
    )


def _dora_targets(teacher, batch, params, device) -> DistillTargets:
    """``batch["teacher"]``: G global crops (B, T, 3, S, S) of B clips of T frames;
    ``batch["student"]``: L local crops (B, T, 3, s, s). The teacher tracks objects through
    each (global crop, clip) pair; the student sees every object's masked copy of every
    global crop and the local crops, each paired with the teacher's view of the same frame."""
    crops = torch.stack([c.to(device, non_blocking=True) for c in batch["teacher"]])
    g, b, t = crops.shape[:3]
    clips = crops.flatten(0, 1)
    t_out, patches, attention, queries, keys = teacher.track(clips.flatten(0, 1))
    n_heads = attention.shape[1]
    if not 1 <= params.dora_objects <= n_heads:
        raise ConfigError(f"video.dora_objects: {params.dora_objects} objects need as many attention heads, the ViT has {n_heads}")

    def per_clip(x):
        return x.unflatten(0, (g * b, t))

    def views() -> list[torch.Tensor]:
        # one draw per step from the generator that checkpoints save: a resumed run tracks the same heads
        heads = torch.randperm(n_heads)[: params.dora_objects].to(device)
        with torch.no_grad():
            masks = track_objects(
                per_clip(attention)[:, 0],
                per_clip(queries)[:, 0],
                per_clip(patches)[:, 0],
                per_clip(keys),
                heads,
                params.dora_sinkhorn_iters,
                params.dora_sinkhorn_eps,
            )
            masked = mask_images(clips.unsqueeze(2), masks, teacher.backbone.grid(*crops.shape[-2:]))
        # (G*B, T, k, ...) -> k*G views of (B*T) frames, rows ordered as the teacher's (clip, frame)
        masked_views = list(masked.unflatten(0, (g, b)).permute(3, 0, 1, 2, 4, 5, 6).flatten(2, 3).flatten(0, 1))
        return masked_views + [c.to(device, non_blocking=True).flatten(0, 1) for c in batch["student"]]

    return DistillTargets(list(t_out.chunk(g)), views, params.dora_objects * g, t_out.float().mean(dim=0, keepdim=True))
