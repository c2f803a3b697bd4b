import numpy as np
import pytest
import torch
from PIL import Image

from adapt.augment.dora_crops import DoRAClipCrops


def shifted_clip(t=4, size=(50, 70)):
    """Frames that differ only by a constant (10 per frame): any crop box and flip shared by
    the clip leaves the same constant between the crops, a per-frame box does not."""
    base = np.random.default_rng(0).integers(0, 150, (*size, 3), dtype=np.uint8)
    return [Image.fromarray(base + np.uint8(10 * i)) for i in range(t)]


def test_one_pre_crop_and_global_box_and_flip_per_clip():
    crops = DoRAClipCrops(n_global=2, n_local=2, global_size=24, local_size=12, precrop_size=40)
    frames = shifted_clip()
    for seed in range(8):
        torch.manual_seed(seed)
        pre, globals_ = crops.crop_clip(frames)
        assert pre.shape == (4, 3, 40, 40) and [g.shape for g in globals_] == [(4, 3, 24, 24)] * 2
        for clip in [pre, *globals_]:
            offsets = clip.int() - clip[:1].int()
            # uint8 resampling runs in fixed point: a shared box shifts by 10 per frame to +-1
            assert all((offsets[i] - 10 * i).abs().max() <= 1 for i in range(4))
        a, b = globals_
        assert not torch.equal(a, b)  # two global crops draw two boxes
    torch.manual_seed(0)
    teacher, student = crops(frames)
    assert [t.shape for t in teacher] == [(4, 3, 24, 24)] * 2 and [s.shape for s in student] == [(4, 3, 12, 12)] * 2
    assert all(x.dtype == torch.float32 and torch.isfinite(x).all() for x in teacher + student)


def test_local_crops_draw_a_box_per_frame():
    crops = DoRAClipCrops(n_global=1, n_local=1, global_size=24, local_size=12, precrop_size=40)
    identical = [Image.fromarray(np.random.default_rng(1).integers(0, 256, (50, 70, 3), dtype=np.uint8))] * 3
    torch.manual_seed(0)
    _, student = crops(identical)
    assert not torch.allclose(student[0][0], student[0][1])


def test_seeded_reproducibility_and_bad_clips():
    crops = DoRAClipCrops(n_global=1, n_local=3, global_size=24, local_size=12)
    assert crops.precrop_size == round(24 * 300 / 224) and crops.skip_same_view is False
    frames = shifted_clip(3)
    torch.manual_seed(5)
    a = crops(frames)
    torch.manual_seed(5)
    b = crops(frames)
    assert all(torch.equal(x, y) for x, y in zip(a[0] + a[1], b[0] + b[1]))
    with pytest.raises(ValueError, match="one size"):
        crops([Image.new("RGB", (40, 40)), Image.new("RGB", (50, 40))])
