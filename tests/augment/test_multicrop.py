import numpy as np
import pytest
import torch
from PIL import Image

from adapt.augment.multicrop import MultiCrop


@pytest.fixture
def image():
    return Image.fromarray(np.random.default_rng(0).integers(0, 256, (120, 160, 3), dtype=np.uint8))


def test_counts_sizes_and_teacher_sees_only_globals(image):
    torch.manual_seed(0)
    mc = MultiCrop(n_global=2, n_local=3, global_size=64, local_size=32)
    teacher, student = mc(image)
    assert [t.shape for t in teacher] == [(3, 64, 64)] * 2
    assert [s.shape for s in student] == [(3, 64, 64)] * 2 + [(3, 32, 32)] * 3
    assert all(s is t for s, t in zip(student, teacher)) and mc.skip_same_view
    assert all(s.dtype == torch.float32 and torch.isfinite(s).all() for s in student)


def test_defaults_follow_dino(image):
    teacher, student = MultiCrop()(image)
    assert [t.shape for t in teacher] == [(3, 224, 224)] * 2
    assert [s.shape for s in student[2:]] == [(3, 112, 112)] * 8


def test_tensor_input_and_seeded_reproducibility(image):
    mc = MultiCrop(n_global=1, n_local=2, global_size=48, local_size=24)
    x = torch.rand(3, 90, 100)
    torch.manual_seed(1)
    a = mc(x)[1]
    torch.manual_seed(1)
    b = mc(x)[1]
    assert all(torch.equal(p, q) for p, q in zip(a, b))
    assert len(mc(image)[0]) == 1
