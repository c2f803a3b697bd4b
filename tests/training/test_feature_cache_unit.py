"""FeatureCache: its tokens are the backbone's, and a disk entry is reused only under the same key."""

import numpy as np
import pytest
import torch

from adapt.data.images import load_rgb, to_tensor
from adapt.models.backbone import ViTBackbone, create_vit
from adapt.training.feature_cache import FeatureCache
from tests.conftest import place_image, write_image

SIZE = (32, 48)  # a 2 x 3 patch grid: rows and columns must not be swapped
CROP = 0.875


@pytest.fixture
def frames(tmp_path):
    return [write_image(tmp_path / "frames" / f"{i:03d}.png", place_image(i, size=(40, 60))) for i in range(5)]


def vit(seed=0):
    torch.manual_seed(seed)
    return ViTBackbone(create_vit("vit_small_patch16_224", depth=2, num_classes=0, dynamic_img_size=True))


def direct_tokens(backbone, frames):
    """CLS then patch tokens of each frame, from one fp32 forward pass, as fp16."""
    images = torch.stack([to_tensor(load_rgb(f, SIZE, CROP)) for f in frames])
    with torch.no_grad():
        cls, patches, _ = backbone.eval()(images)
    return torch.cat([cls[:, None], patches], 1).half()


def build(backbone, frames, **kw):
    return FeatureCache.build(backbone, frames, SIZE, crop_ratio=CROP, precision="fp32", batch_size=2, **kw)


def counting(backbone):
    calls = []
    backbone.register_forward_hook(lambda module, inputs, output: calls.append(len(inputs[0])))
    return calls


def test_memory_cache_holds_the_backbones_tokens_in_frame_order(frames):
    backbone = vit()
    cache = build(backbone, frames)
    want = direct_tokens(backbone, frames)
    assert cache.grid == (2, 3) and isinstance(cache.tokens, torch.Tensor)
    assert cache.tokens.shape == (5, 1 + 6, backbone.embed_dim) and cache.tokens.dtype == torch.float16
    # batches of 2 and one batch of 5 round to fp16 alike but for the last bit
    torch.testing.assert_close(cache.tokens.float(), want.float(), rtol=2e-3, atol=2e-3)
    cls, patches = cache.get(torch.tensor([4, 0, 4]), torch.device("cpu"))
    assert cls.dtype == patches.dtype == torch.float32
    assert torch.equal(cls, cache.tokens[[4, 0, 4], 0].float()) and torch.equal(patches, cache.tokens[[4, 0, 4], 1:].float())


def test_disk_cache_round_trip_and_reuse(frames, tmp_path):
    backbone = vit()
    calls = counting(backbone)
    disk = tmp_path / "tokens"
    memory = build(backbone, frames)
    first = build(backbone, frames, disk_dir=disk, fingerprint="a")
    assert calls == [2, 2, 1, 2, 2, 1]
    (entry,) = disk.glob("*.f16")
    assert sorted(p.name for p in disk.iterdir()) == sorted([entry.name, entry.with_suffix(".json").name])
    assert isinstance(first.tokens, np.memmap) and first.grid == (2, 3)
    np.testing.assert_array_equal(np.asarray(first.tokens), memory.tokens.numpy())
    again = build(backbone, frames, disk_dir=disk, fingerprint="a")
    assert len(calls) == 6  # read back, not recomputed
    np.testing.assert_array_equal(np.asarray(again.tokens), memory.tokens.numpy())
    cls, patches = again.get(torch.tensor([1, 3]), torch.device("cpu"))
    assert torch.equal(cls, memory.tokens[[1, 3], 0].float()) and torch.equal(patches, memory.tokens[[1, 3], 1:].float())


def test_another_fingerprint_does_not_reuse_the_old_entry(frames, tmp_path):
    disk = tmp_path / "tokens"
    old = np.array(build(vit(0), frames, disk_dir=disk, fingerprint="a").tokens)
    (entry,) = disk.glob("*.f16")
    before = entry.read_bytes()
    retrained = vit(1)  # what a new fingerprint stands for: other weights
    calls = counting(retrained)
    new = build(retrained, frames, disk_dir=disk, fingerprint="b")
    assert len(calls) == 3 and len(list(disk.glob("*.f16"))) == 2 and entry.read_bytes() == before
    torch.testing.assert_close(torch.from_numpy(np.array(new.tokens)).float(), direct_tokens(retrained, frames).float(), rtol=2e-3, atol=2e-3)
    assert not np.array_equal(np.asarray(new.tokens), old)


@pytest.mark.parametrize("change", [dict(crop_ratio=1.0), dict(precision="bf16"), dict(size=(48, 32))])
def test_the_transform_and_precision_are_in_the_key(frames, tmp_path, change):
    disk = tmp_path / "tokens"
    backbone = vit()
    build(backbone, frames, disk_dir=disk, fingerprint="a")
    args = dict(crop_ratio=CROP, precision="fp32", size=SIZE) | change
    calls = counting(backbone)
    FeatureCache.build(backbone, frames, args.pop("size"), batch_size=5, disk_dir=disk, fingerprint="a", **args)
    assert calls == [5] and len(list(disk.glob("*.f16"))) == 2
