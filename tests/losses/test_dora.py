"""DoRA's tracking and loss against naive loops over clips, frames, heads, objects and patches."""

import math

import pytest
import torch

from adapt.losses import dora_loss, mask_images, sinkhorn_knopp, track_objects


def naive_sinkhorn(logits, iters, eps):
    """DoRA's iterations written out: Q (objects x patches) = exp(scores / eps) / total, then
    per round every object row to 1/k, every patch column to 1/n; finally columns scaled to 1."""
    n, k = logits.shape
    q = [[math.exp(logits[i, j].item() / eps) for i in range(n)] for j in range(k)]
    total = sum(map(sum, q))
    q = [[v / total for v in row] for row in q]
    for _ in range(iters):
        for j in range(k):
            s = sum(q[j])
            q[j] = [v / s / k for v in q[j]]
        for i in range(n):
            s = sum(q[j][i] for j in range(k))
            for j in range(k):
                q[j][i] = q[j][i] / s / n
    return torch.tensor([[q[j][i] * n for j in range(k)] for i in range(n)])


def test_sinkhorn_matches_the_naive_iterations():
    torch.manual_seed(0)
    logits = torch.randn(2, 7, 3) * 0.1
    got = sinkhorn_knopp(logits, iters=5, eps=0.05)
    for b in range(2):
        torch.testing.assert_close(got[b], naive_sinkhorn(logits[b], 5, 0.05).float(), rtol=1e-4, atol=1e-5)
    converged = sinkhorn_knopp(logits, iters=30, eps=0.05)
    torch.testing.assert_close(converged.sum(-1), torch.ones(2, 7))
    torch.testing.assert_close(converged.sum(-2), torch.full((2, 3), 7 / 3), rtol=1e-3, atol=1e-3)  # equipartition


def test_sinkhorn_survives_scores_whose_exponentials_underflow():
    logits = torch.tensor([[[0.0, 1.0], [-50.0, -49.0], [0.5, -0.5]]])
    with pytest.raises(ZeroDivisionError):
        naive_sinkhorn(logits[0], 3, 0.05)  # exp(-1000) is 0.0: the second patch's column is empty
    got = sinkhorn_knopp(logits, iters=3, eps=0.05)
    assert torch.isfinite(got).all()
    torch.testing.assert_close(got.sum(-1), torch.ones(1, 3))


def naive_track(attention, queries, features, keys, heads, iters, eps):
    """Loops over clips, objects, frames and patches."""
    b_, t_, n, c = keys.shape
    masks = torch.zeros(b_, t_, len(heads), n, dtype=torch.bool)
    for b in range(b_):
        protos = torch.stack([sum(attention[b, h, i] * queries[b, i] for i in range(n)) for h in heads.tolist()])
        feats = torch.stack([features[b, i] / features[b, i].norm() for i in range(n)])
        scores = torch.tensor([[float(feats[i] @ protos[j]) for j in range(len(heads))] for i in range(n)])
        assign = naive_sinkhorn(scores, iters, eps).float()
        for j in range(len(heads)):
            refined = sum(assign[i, j] * feats[i] for i in range(n))
            for t in range(t_):
                logits = torch.tensor([float(refined @ keys[b, t, i]) / math.sqrt(c) for i in range(n)])
                p = torch.exp(logits - logits.max())
                p = p / p.sum()
                for i in range(n):
                    masks[b, t, j, i] = bool(p[i] > p.mean())
    return masks


def test_track_objects_matches_the_naive_tracker():
    torch.manual_seed(1)
    b, t, h, n, c = 2, 3, 4, 6, 8
    attention = torch.rand(b, h, n).softmax(-1) * 0.9
    queries, features, keys = torch.randn(b, n, c) * 0.3, torch.randn(b, n, c), torch.randn(b, t, n, c)
    heads = torch.tensor([3, 0, 2])
    got = track_objects(attention, queries, features, keys, heads, iters=4, eps=0.5)
    assert got.shape == (b, t, 3, n) and got.dtype == torch.bool
    assert torch.equal(got, naive_track(attention, queries, features, keys, heads, 4, 0.5))
    assert got.any(-1).all() and not got.all(-1).any()  # a softmax is above its mean somewhere, not everywhere


def test_mask_images_blanks_every_pixel_of_a_masked_patch():
    torch.manual_seed(2)
    images = torch.randn(2, 1, 3, 4, 6)  # 2 x 3 patches of 2 px
    masks = torch.rand(2, 3, 6) > 0.5  # 3 objects
    got = mask_images(images, masks, (2, 3))
    assert got.shape == (2, 3, 3, 4, 6)
    for b in range(2):
        for o in range(3):
            for y in range(4):
                for x in range(6):
                    keep = masks[b, o, (y // 2) * 3 + x // 2]
                    torch.testing.assert_close(got[b, o, :, y, x], images[b, 0, :, y, x] * keep)


def naive_dora(masked, local, teacher, center, objects, st, tt):
    """DoRA's DINOLoss.forward structure: per object j and frame (row) r, half the mean
    cross-entropy of teacher views against object j's masked views, half against the local
    crops; averaged over frames, then objects."""
    g = len(teacher)
    per_object = [masked[j * g : (j + 1) * g] for j in range(objects)]
    total = 0.0
    for views in per_object:
        frames = 0.0
        for r in range(teacher[0].shape[0]):
            qs = [torch.softmax((tv[r] - center[0]) / tt, -1) for tv in teacher]

            def ce(q, s, r=r):
                return float(-(q * torch.log_softmax(s[r] / st, -1)).sum())

            mask_term = sum(ce(q, v) for q in qs for v in views) / (len(qs) * len(views))
            local_term = sum(ce(q, v) for q in qs for v in local) / (len(qs) * len(local))
            frames += 0.5 * (mask_term + local_term)
        total += frames / teacher[0].shape[0]
    return total / objects


@pytest.mark.parametrize("g, objects, n_local", [(1, 3, 4), (2, 2, 3)])
def test_dora_loss_matches_the_per_frame_per_object_loop(g, objects, n_local):
    torch.manual_seed(3)
    rows, k = 5, 7  # rows: (clip, frame) pairs
    teacher = [torch.randn(rows, k) for _ in range(g)]
    masked = [torch.randn(rows, k) for _ in range(objects * g)]
    local = [torch.randn(rows, k) for _ in range(n_local)]
    center = torch.randn(1, k) * 0.1
    got = dora_loss(masked, local, teacher, center, student_temp=0.1, teacher_temp=0.05)
    assert got.item() == pytest.approx(naive_dora(masked, local, teacher, center, objects, 0.1, 0.05), rel=1e-5)


def test_dora_loss_without_local_crops_is_the_masked_term():
    torch.manual_seed(4)
    teacher, masked, center = [torch.randn(3, 5)], [torch.randn(3, 5) for _ in range(2)], torch.zeros(1, 5)
    q = torch.softmax(teacher[0] / 0.04, -1)
    want = sum(-(q * torch.log_softmax(m / 0.1, -1)).sum(-1).mean() for m in masked) / 2
    torch.testing.assert_close(dora_loss(masked, [], teacher, center), want)
