"""StepBatches items (reproducible per step, on resume and in workers; bad frames) and the LowLight augmentation."""

import dataclasses

import numpy as np
import pytest
import torch

from adapt.augment.clips import ClipMultiCrop
from adapt.augment.lowlight import LowLight
from adapt.augment.multicrop import MultiCrop
from adapt.data.formats.generic import read_traversal
from adapt.data.images import IMAGENET_MEAN, IMAGENET_STD, load_rgb, normalize, to_unit
from adapt.errors import BadImageError
from adapt.training.batches import StepBatches
from adapt.training.plan import PlanMaker, TrainFrames

SIZE = (16, 24)  # not square: height and width must not be swapped


@pytest.fixture
def data(generic_route):
    return TrainFrames([read_traversal(generic_route / name).subset(np.arange(10)) for name in ("day", "night")])


def make_plan(data, clips=False, seed=3):
    p = PlanMaker(data, batch_ret=3, batch_dist=2, pos_window=1, clips=clips, clip_len=3, clip_stride=1, clip_spacing=2, steps_per_epoch=4, seed=seed)
    return p.plan(1, 2, retrieval=True, distill=True)


def multicrop(clips):
    mc = MultiCrop(n_global=2, n_local=1, global_size=16, local_size=8)
    return ClipMultiCrop(mc) if clips else mc


def assert_same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, list):
            assert len(x) == len(y) and all(torch.equal(u, v) for u, v in zip(x, y)), k
        elif isinstance(x, torch.Tensor):
            assert torch.equal(x, y), k
        else:
            assert x == y, k


def unit(x):
    """Normalised images back to [0, 1] pixels."""
    return x * torch.tensor(IMAGENET_STD).view(3, 1, 1) + torch.tensor(IMAGENET_MEAN).view(3, 1, 1)


@pytest.mark.parametrize("clips", [False, True])
def test_an_item_depends_on_its_step_only(data, clips):
    plan = make_plan(data, clips)
    batches = StepBatches(plan, data.frames, SIZE, multicrop=multicrop(clips), lowlight=LowLight(prob=0.5))
    torch.manual_seed(0)
    first = [batches[s] for s in range(len(batches))]
    torch.manual_seed(123)  # the global generator must play no part, and be left as it was
    state = torch.get_rng_state()
    again = [batches[s] for s in reversed(range(len(batches)))][::-1]
    assert torch.equal(torch.get_rng_state(), state)
    for a, b in zip(first, again):
        assert_same(a, b)
    resumed = StepBatches(plan, data.frames, SIZE, multicrop=multicrop(clips), lowlight=LowLight(prob=0.5), start=2)
    assert len(resumed) == len(batches) - 2 == 2
    for i in range(len(resumed)):
        assert resumed[i]["step"] == i + 2
        assert_same(resumed[i], first[i + 2])
    # the same frames under another seed are cropped differently
    reseeded = StepBatches(dataclasses.replace(plan, seed=4), data.frames, SIZE, multicrop=multicrop(clips))[0]
    assert not torch.equal(reseeded["teacher"][0], first[0]["teacher"][0])


def test_a_worker_prepares_what_the_main_process_would(data):
    plan = make_plan(data)
    batches = StepBatches(plan, data.frames, SIZE, multicrop=multicrop(False), lowlight=LowLight(prob=0.5), start=1)
    loader = torch.utils.data.DataLoader(batches, batch_size=None, num_workers=1)
    items = list(loader)
    assert [b["step"] for b in items] == [1, 2, 3]
    for i, item in enumerate(items):
        assert_same(item, batches[i])


def test_retrieval_tensors_are_the_pairs_frames_at_the_image_size(data):
    plan = make_plan(data)
    item = StepBatches(plan, data.frames, SIZE, multicrop=multicrop(False))[1]
    pairs = np.asarray(plan.retrieval[1])
    assert item["anchor_idx"].tolist() == pairs[:, 0].tolist() and item["positive_idx"].tolist() == pairs[:, 1].tolist()
    for side, column in (("anchor", 0), ("positive", 1)):
        assert item[side].shape == (3, 3, *SIZE) and item[side].dtype == torch.float32
        for image, i in zip(item[side], pairs[:, column]):
            assert torch.equal(image, normalize(to_unit(load_rgb(data.frames[i], SIZE))))
    assert [t.shape for t in item["teacher"]] == [(2, 3, 16, 16)] * 2
    assert [t.shape for t in item["student"]] == [(2, 3, 16, 16)] * 2 + [(2, 3, 8, 8)]


def test_without_retrieval_images_an_item_still_names_the_pairs(data):
    plan = make_plan(data)
    item = StepBatches(plan, data.frames, SIZE, multicrop=multicrop(False), load_retrieval_images=False)[0]
    assert "anchor" not in item and "positive" not in item
    assert list(zip(item["anchor_idx"].tolist(), item["positive_idx"].tolist())) == plan.retrieval[0]
    assert len(item["teacher"][0]) == 2


def test_a_bad_frame_raises_in_the_main_process_and_is_handed_over_by_a_worker(data):
    plan = make_plan(data)
    bad = plan.retrieval[1][0][0]
    data.frames[bad].write_bytes(b"not a jpeg")
    uses = [bad in np.asarray(r).ravel() or bad in d.ravel() for r, d in zip(plan.retrieval, plan.distill)]
    assert not all(uses)
    batches = StepBatches(plan, data.frames, SIZE, multicrop=multicrop(False))
    with pytest.raises(BadImageError, match=f"cannot read image {data.frames[bad]}"):
        batches[1]
    # the loop raises an item's "error": it must be the frame's own error, rebuilt in this process
    for step, item in enumerate(torch.utils.data.DataLoader(batches, batch_size=None, num_workers=1)):
        assert item["step"] == step and ("error" in item) == uses[step]
        if uses[step]:
            assert set(item) == {"step", "error"}
            assert isinstance(item["error"], BadImageError) and item["error"].path == data.frames[bad]


def test_low_light_makes_the_retrieval_images_darker(data):
    plan = make_plan(data)
    plain = StepBatches(plan, data.frames, SIZE, multicrop=multicrop(False))[0]
    dark = StepBatches(plan, data.frames, SIZE, multicrop=multicrop(False), lowlight=LowLight(prob=1.0))[0]
    for side in ("anchor", "positive"):
        assert (unit(dark[side]).mean((1, 2, 3)) < unit(plain[side]).mean((1, 2, 3)) - 0.1).all()
    assert_same({k: dark[k] for k in ("teacher", "student")}, {k: plain[k] for k in ("teacher", "student")})


def naive_low_light(x, seed, prob, gamma, gain, noise):
    """gain * x ** gamma + noise * randn, with the draws in LowLight's order: gate, gamma, gain, noise."""
    g = torch.Generator().manual_seed(seed)
    if torch.rand((), generator=g).item() >= prob:
        return x
    gm = gamma[0] + (gamma[1] - gamma[0]) * torch.rand((), generator=g).item()
    gn = gain[0] + (gain[1] - gain[0]) * torch.rand((), generator=g).item()
    return (gn * x**gm + noise * torch.randn(x.shape, generator=g)).clamp(0, 1)


def image(seed=0):
    return torch.rand(3, 8, 10, generator=torch.Generator().manual_seed(seed)) * 0.8 + 0.2


def test_low_light_follows_its_formula():
    x = image()
    aug = LowLight(prob=1.0, gamma=(1.5, 3.0), gain=(0.2, 0.6), noise=0.03)
    for seed in range(5):
        out = aug(x, torch.Generator().manual_seed(seed))
        torch.testing.assert_close(out, naive_low_light(x, seed, 1.0, (1.5, 3.0), (0.2, 0.6), 0.03))
        assert out.mean() < x.mean() - 0.2
    assert not torch.equal(aug(x, torch.Generator().manual_seed(0)), aug(x, torch.Generator().manual_seed(1)))


def test_low_light_probability_gates_on_the_first_draw():
    x = image(1)
    assert all(torch.equal(LowLight(prob=0.0)(x, torch.Generator().manual_seed(s)), x) for s in range(20))
    aug = LowLight(prob=0.5)
    applied = [not torch.equal(aug(x, torch.Generator().manual_seed(s)), x) for s in range(40)]
    assert applied == [torch.rand((), generator=torch.Generator().manual_seed(s)).item() < 0.5 for s in range(40)]
    assert 0 < sum(applied) < 40


def test_low_light_output_stays_in_the_unit_range():
    x = image(2)
    out = LowLight(prob=1.0, gamma=(1.0, 1.0), gain=(1.0, 1.0), noise=0.5)(x, torch.Generator().manual_seed(0))
    assert out.min() == 0 and out.max() == 1
    torch.testing.assert_close(out, naive_low_light(x, 0, 1.0, (1.0, 1.0), (1.0, 1.0), 0.5))
