"""Temporal DINO on clips: the teacher sees the global crops of one frame of a clip, the student
crops of its other frames, so distillation rewards what stays the same along the route."""

from __future__ import annotations

from adapt.augment.clips import ClipMultiCrop
from adapt.training.distill.dino import DINO, multicrop
from adapt.training.distill.registry import MethodSettings, register


@register("temporal_dino")
class TemporalDINO(DINO):
    """DINO's targets and loss on ``ClipMultiCrop``'s crops, none of which the teacher and the
    student share, so no pair is skipped."""

    clips = True

    @classmethod
    def check(cls, s: MethodSettings) -> str | None:
        if s.clip_len < 2:
            return f"video.clip_len={s.clip_len}: must be >= 2 for train.distill={cls.name} (the teacher's frame is not the student's)"
        return None

    def make_crops(self, s: MethodSettings):
        return ClipMultiCrop(multicrop(s))
