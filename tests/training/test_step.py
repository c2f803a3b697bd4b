"""retrieval_loss masks in-batch near-duplicates on the cached-token and the image path of
student_inputs."""

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from adapt.training.feature_cache import FeatureCache
from adapt.training.step import LossParams, retrieval_loss, student_inputs


def pool_loss(batch, params, cache=None):
    """retrieval_loss of a stand-in for Student's descriptors: the normalised mean of the
    tokens plus CLS (or the pixels)."""
    inputs = student_inputs(batch, True, cache, None, torch.device("cpu"))
    assert inputs.views is None and (inputs.images is None) == (cache is not None)
    if cache is not None:
        patches, cls, grid = inputs.tokens
        assert grid == cache.grid
        desc = F.normalize(patches.mean(1) + cls, dim=-1)
    else:
        desc = F.normalize(inputs.images.flatten(1), dim=-1)
    return retrieval_loss(desc, batch, params)


def naive_loss(anchor, positive, keys_a, keys_p, window, temp, place=None, radius_m=0.0):
    """``place``: frame id -> x in metres."""
    n, total = len(anchor), 0.0

    def near(a, p):
        return abs(a - p) <= window or (place is not None and abs(place[a] - place[p]) <= radius_m)

    for i in range(n):
        cols = [j for j in range(n) if j == i or keys_a[i][0] != keys_p[j][0] or not near(keys_a[i][1], keys_p[j][1])]
        logits = {j: float(anchor[i] @ positive[j]) / temp for j in cols}
        total += -logits[i] + math.log(sum(math.exp(v) for v in logits.values()))
    return total / n


def pair_batch(anchor_frames, positive_frames, **extra):
    keys = {}
    for side, frames in (("anchor", anchor_frames), ("positive", positive_frames)):
        keys[f"{side}_traversal"] = torch.tensor([t for t, _ in frames])
        keys[f"{side}_id"] = torch.tensor([i for _, i in frames])
    return {**keys, **extra}


ANCHORS = [(0, 10), (0, 11), (0, 30), (0, 31), (0, 50), (0, 12)]
POSITIVES = [(0, 11), (0, 10), (0, 32), (0, 29), (0, 52), (0, 11)]


def test_cache_path_masks_near_duplicates():
    tokens = np.random.default_rng(0).standard_normal((60, 5, 8)).astype(np.float16)
    cache = FeatureCache(tokens, (2, 2))
    index_a, index_p = [i for _, i in ANCHORS], [i for _, i in POSITIVES]
    batch = pair_batch(ANCHORS, POSITIVES, anchor_idx=torch.tensor(index_a), positive_idx=torch.tensor(index_p))
    loss = pool_loss(batch, LossParams(infonce_temp=0.1, mask_window=2), cache)
    x = torch.from_numpy(tokens.astype(np.float32))
    desc = F.normalize(x[:, 1:].mean(1) + x[:, 0], dim=-1)
    assert loss.item() == pytest.approx(naive_loss(desc[index_a], desc[index_p], ANCHORS, POSITIVES, 2, 0.1), rel=1e-4)


def test_image_path_masks_near_duplicates_and_uses_metres():
    g = torch.Generator().manual_seed(0)
    images = torch.randn(60, 3, 4, 4, generator=g)
    index_a, index_p = [i for _, i in ANCHORS], [i for _, i in POSITIVES]
    batch = pair_batch(ANCHORS, POSITIVES, anchor=images[index_a], positive=images[index_p])
    params = LossParams(infonce_temp=0.1, mask_window=2)
    loss = pool_loss(batch, params)
    desc = F.normalize(images.flatten(1), dim=-1)
    assert loss.item() == pytest.approx(naive_loss(desc[index_a], desc[index_p], ANCHORS, POSITIVES, 2, 0.1), rel=1e-4)
    # frame 50 parked beside frames 30-32: metres mask what the window does not
    pos = {10: 0.0, 11: 1.0, 12: 2.0, 29: 40.0, 30: 41.0, 31: 42.0, 32: 43.0, 50: 42.5, 52: 90.0}
    for side, frames in (("anchor", ANCHORS), ("positive", POSITIVES)):
        batch[f"{side}_pos"] = torch.tensor([[pos[i], 0.0] for _, i in frames], dtype=torch.float64)
    with_metres = pool_loss(batch, LossParams(infonce_temp=0.1, mask_window=2, mask_radius_m=2.0))
    naive = naive_loss(desc[index_a], desc[index_p], ANCHORS, POSITIVES, 2, 0.1, pos, 2.0)
    assert with_metres.item() == pytest.approx(naive, rel=1e-4) and naive < loss.item()
