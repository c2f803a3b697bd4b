import numpy as np
import pytest
import torch

from adapt.augment.clips import ClipMultiCrop, clip_frames
from adapt.augment.multicrop import MultiCrop


def test_clip_frames():
    np.testing.assert_array_equal(clip_frames(20, clip_len=3, frame_stride=2, clip_spacing=7), [[0, 2, 4], [7, 9, 11], [14, 16, 18]])
    assert clip_frames(130, clip_len=8).tolist() == [list(range(s, s + 8)) for s in (0, 60, 120)]
    assert clip_frames(5, clip_len=8).shape == (0, 8)


class Recorder:
    """Stands in for MultiCrop and returns which frame each crop came from."""

    n_global, n_local = 1, 8

    def global_crop(self, frame, i):
        return ("global", frame)

    def local_crop(self, frame):
        return ("local", frame)


def test_teacher_and_student_see_different_frames_of_the_clip():
    torch.manual_seed(0)
    clip = ClipMultiCrop(Recorder())
    assert clip.skip_same_view is False
    seen_teacher = set()
    for _ in range(20):
        teacher, student = clip(list(range(8)))
        assert len(teacher) == 1 and teacher[0][0] == "global"
        assert [kind for kind, _ in student] == ["global"] + ["local"] * 8
        frames = [f for _, f in student]
        assert teacher[0][1] not in frames
        assert len(set(frames)) == 7  # nine crops spread over all seven other frames
        seen_teacher.add(teacher[0][1])
    assert len(seen_teacher) > 3


def test_with_real_crops_and_too_short_clip():
    mc = MultiCrop(n_global=1, n_local=2, global_size=32, local_size=16)
    teacher, student = ClipMultiCrop(mc)([torch.rand(3, 40, 40) for _ in range(3)])
    assert [t.shape[-1] for t in teacher] == [32] and [s.shape[-1] for s in student] == [32, 16, 16]
    with pytest.raises(ValueError, match="at least 2"):
        ClipMultiCrop(mc)([torch.rand(3, 40, 40)])
