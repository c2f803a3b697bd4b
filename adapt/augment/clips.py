"""Temporal variant of multi-crop (``train.distill=temporal_dino``): the teacher sees one frame of a short clip, the
student sees crops of the clip's other frames, so distillation rewards temporal consistency."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from adapt.augment.multicrop import MultiCrop


def clip_frames(length: int, clip_len: int = 8, frame_stride: int = 1, clip_spacing: int = 60) -> np.ndarray:
    """(n_clips, clip_len) frame positions of the clips of a ``length``-frame traversal.

    A clip is ``clip_len`` frames ``frame_stride`` apart (1: consecutive); clips start every
    ``clip_spacing`` frames (the paper samples 8-frame clips every 60 frames), and a clip
    that would run past the end is not formed.
    """
    if min(clip_len, frame_stride, clip_spacing) < 1:
        raise ValueError(f"clip_len, frame_stride and clip_spacing must be >= 1, got {clip_len}, {frame_stride}, {clip_spacing}")
    span = (clip_len - 1) * frame_stride
    starts = np.arange(0, max(length - span, 0), clip_spacing)
    return starts[:, None] + frame_stride * np.arange(clip_len)[None, :]


class ClipMultiCrop:
    """``__call__(frames) -> (teacher_crops, student_crops)`` for a clip of >= 2 frames.

    One frame, drawn at random, gives the teacher its ``n_global`` global crops. The student
    gets ``n_global`` global and ``n_local`` local crops (the same recipes as ``MultiCrop``)
    of the other frames, spread over them in a random order so as many distinct frames as
    possible are used. No student crop is a teacher crop, so a DINO loss must not skip any
    pair (``skip_same_view`` is False). Randomness comes from torch's generator, like the
    crops themselves, so data-loader worker seeding makes it reproducible.
    """

    skip_same_view = False

    def __init__(self, multicrop: MultiCrop):
        self.multicrop = multicrop

    def __call__(self, frames: Sequence) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        if len(frames) < 2:
            raise ValueError(f"a clip needs at least 2 frames (teacher and student frames differ), got {len(frames)}")
        mc = self.multicrop
        order = torch.randperm(len(frames)).tolist()
        teacher_frame, others = frames[order[0]], [frames[i] for i in order[1:]]
        teacher = [mc.global_crop(teacher_frame, i) for i in range(mc.n_global)]
        student = [mc.global_crop(others[i % len(others)], i) for i in range(mc.n_global)]
        student += [mc.local_crop(others[(mc.n_global + j) % len(others)]) for j in range(mc.n_local)]
        return teacher, student
