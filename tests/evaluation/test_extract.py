"""Extraction of a head whose descriptors depend on their batch (CriSALAD's cross-image eval):
the batches it attends across, the cache keys that keep the two test-time rules and the batch
sizes apart, and what padding and undecodable frames may not join."""

import numpy as np
import pytest
import timm
import torch

from adapt.data.images import FrameDataset
from adapt.evaluation.extract import ExtractOptions, batch_dependent, cache_key, extract_descriptors
from adapt.models.backbone import ViTBackbone
from adapt.models.heads.crisalad import CriSALAD
from adapt.models.vpr import VPRModel

SIZE = (32, 32)


def crisalad_models() -> tuple[VPRModel, VPRModel]:
    """The same weights under cross-image eval and under per-image eval."""
    torch.manual_seed(0)
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, depth=2, dynamic_img_size=True)
    kw = dict(clusters=4, cluster_dim=8, token_dim=16, hidden=32, cross_heads=2)
    cross = VPRModel(ViTBackbone(vit), CriSALAD(384, **kw))
    alone = VPRModel(cross.backbone, CriSALAD(384, eval_cross_image=False, **kw))
    alone.head.load_state_dict(cross.head.state_dict())
    return cross, alone


def extract(model, frames, batch_size, **kw):
    return extract_descriptors(model, frames, ExtractOptions(SIZE, batch_size=batch_size, precision="fp32", **kw))


@pytest.fixture
def frames(generic_route):
    return sorted((generic_route / "day" / "frames").iterdir())[:6]


def test_only_cross_image_eval_is_batch_dependent():
    cross, alone = crisalad_models()
    assert batch_dependent(cross) and not batch_dependent(alone) and not batch_dependent(torch.nn.Identity())


def test_cross_image_descriptors_are_those_of_consecutive_batches(frames):
    cross, alone = crisalad_models()
    images = torch.stack([FrameDataset(frames, SIZE)[i][0] for i in range(len(frames))])
    with torch.no_grad():
        want = torch.cat([cross.eval()(images[:4]), cross(images[4:])]).numpy()
    got, ok = extract(cross, frames, 4)
    assert ok.all()
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert np.abs(extract(cross, frames, 3)[0] - got).max() > 1e-3
    # per-image eval: the batch size changes nothing
    np.testing.assert_allclose(extract(alone, frames, 3)[0], extract(alone, frames, 4)[0], atol=1e-5)


def test_cache_keeps_test_time_rules_and_batch_sizes_apart(frames, tmp_path):
    cross, alone = crisalad_models()
    assert cross.fingerprint() != alone.fingerprint()
    keys = {cache_key("fp", frames, SIZE, "fp32", batch_size=b) for b in (None, 2, 4)}
    assert len(keys) == 3
    cache = str(tmp_path / "c")
    first, _ = extract(cross, frames, 4, cache_dir=cache)
    second, _ = extract(cross, frames, 2, cache_dir=cache)
    assert np.abs(first - second).max() > 1e-3
    np.testing.assert_array_equal(extract(cross, frames, 4, cache_dir=cache)[0], first)
    extract(alone, frames, 4, cache_dir=cache)
    extract(alone, frames, 2, cache_dir=cache)  # one entry serves every batch size
    assert len(list((tmp_path / "c").iterdir())) == 3


def test_compile_padding_stays_out_of_the_attention(frames, monkeypatch):
    # 6 frames at batch 4: the last batch of 2 is padded to the compiled shape of 4
    cross, _ = crisalad_models()
    monkeypatch.setattr(torch, "compile", lambda module, **kw: module)
    eager, _ = extract(cross, frames, 4)
    padded, _ = extract(cross, frames, 4, compile=True)
    np.testing.assert_allclose(padded, eager, atol=1e-5)


def test_undecodable_frame_stays_out_of_its_batch(frames, tmp_path):
    cross, _ = crisalad_models()
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"not a jpeg")
    good = frames[:4]
    got, ok = extract(cross, [good[0], bad, *good[1:]], 5, skip_bad=True)
    want, _ = extract(cross, good, 4)
    assert ok.tolist() == [True, False, True, True, True] and not got[1].any()
    np.testing.assert_allclose(got[ok], want, atol=1e-5)
