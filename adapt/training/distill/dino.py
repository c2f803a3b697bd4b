"""DINO (Caron et al., ICCV 2021) on single frames: the teacher sees the global crops of a frame,
the student those same crops and the local ones; every (teacher crop, other student crop) pair
is a term of the loss."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from adapt.augment.multicrop import MultiCrop
from adapt.losses import dino_loss
from adapt.training.distill.registry import DistillMethod, DistillTargets, MethodSettings, register


def multicrop(s: MethodSettings) -> MultiCrop:
    return MultiCrop(s.n_global, s.n_local, s.global_size, s.local_size, s.global_scale, s.local_scale)


@register("dino")
class DINO(DistillMethod):
    @classmethod
    def check(cls, s: MethodSettings) -> str | None:
        if s.n_global + s.n_local < 2:
            return (
                f"crops.n_global={s.n_global}, crops.n_local={s.n_local}: must total >= 2 for train.distill={cls.name} "
                "(the student's copy of the teacher's own view is no pair)"
            )
        return None

    def make_crops(self, s: MethodSettings):
        return multicrop(s)

    def targets(self, teacher, batch: dict, device) -> DistillTargets:
        t_out = teacher([c.to(device, non_blocking=True) for c in batch["teacher"]])
        s_crops = [c.to(device, non_blocking=True) for c in batch["student"]]
        return DistillTargets(t_out, lambda: s_crops, torch.cat(t_out).float().mean(dim=0, keepdim=True))

    def loss(self, student_out: Sequence[torch.Tensor], targets: DistillTargets, center: torch.Tensor, teacher_temp: float) -> torch.Tensor:
        return dino_loss(
            student_out,
            targets.teacher,
            center,
            student_temp=self.settings.student_temp,
            teacher_temp=teacher_temp,
            n_global=len(targets.teacher),
            # image DINO's student sees the teacher's own crops: those pairs are no pairs
            skip_same_view=self.crops.skip_same_view,
        )
