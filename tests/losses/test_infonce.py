import math

import pytest
import torch
import torch.nn.functional as F

from adapt.losses.infonce import info_nce, near_duplicate_mask


def naive_info_nce(a, p, temp, symmetric):
    n = len(a)
    sim = [[float(a[i] @ p[j]) / temp for j in range(n)] for i in range(n)]

    def ce(rows):
        return sum(-row[i] + math.log(sum(math.exp(x) for x in row)) for i, row in enumerate(rows)) / n

    forward = ce(sim)
    if not symmetric:
        return forward
    return (forward + ce([[sim[i][j] for i in range(n)] for j in range(n)])) / 2


@pytest.mark.parametrize("symmetric", [False, True])
@pytest.mark.parametrize("temp", [0.07, 0.5])
def test_matches_explicit_cross_entropy(symmetric, temp):
    torch.manual_seed(0)
    a = F.normalize(torch.randn(6, 8), dim=-1)
    p = F.normalize(torch.randn(6, 8), dim=-1)
    assert info_nce(a, p, temp, symmetric).item() == pytest.approx(naive_info_nce(a, p, temp, symmetric), rel=1e-5)


def test_perfect_pairs_give_low_loss_and_gradients_flow():
    a = torch.eye(4, requires_grad=True)
    assert info_nce(a, torch.eye(4)).item() < 1e-5
    loss = info_nce(a, torch.roll(torch.eye(4), 1, 0), symmetric=True)
    loss.backward()
    assert loss.item() > 10 and a.grad.abs().sum() > 0


def test_shape_mismatch():
    with pytest.raises(ValueError):
        info_nce(torch.randn(3, 4), torch.randn(2, 4))


def naive_masked_info_nce(a, p, temp, ignore, symmetric):
    """Per row: log-softmax over the columns that are not ignored, target on the diagonal."""
    n = len(a)

    def direction(query, keys, skip):
        total = 0.0
        for i in range(n):
            cols = [j for j in range(n) if j == i or not skip(i, j)]
            row = {j: float(query[i] @ keys[j]) / temp for j in cols}
            total += -row[i] + math.log(sum(math.exp(x) for x in row.values()))
        return total / n

    forward = direction(a, p, lambda i, j: bool(ignore[i][j]))
    if not symmetric:
        return forward
    # positive j picks among the anchors; anchor i drops out where pair (i, j) is ignored
    return (forward + direction(p, a, lambda j, i: bool(ignore[i][j]))) / 2


def naive_mask(frames_a, frames_p, window, radius_m):
    """(traversal, id, (x, y) or None) per image; ignore (i, j), j != i, if near and same traversal."""
    n = len(frames_a)
    out = [[False] * n for _ in range(n)]
    for i, (ta, ia, xa) in enumerate(frames_a):
        for j, (tp, ip, xp) in enumerate(frames_p):
            if i == j or ta != tp:
                continue
            near = abs(ia - ip) <= window
            if radius_m > 0 and xa is not None and xp is not None:
                near = near or math.hypot(xa[0] - xp[0], xa[1] - xp[1]) <= radius_m
            out[i][j] = near
    return out


def random_frames(g, n, with_positions):
    """Frames of 2 traversals: crowded ids (duplicates included), positions in UTM-sized metres."""
    out = []
    for _ in range(n):
        t, i = int(torch.randint(2, (1,), generator=g)), int(torch.randint(12, (1,), generator=g))
        xy = None
        if with_positions and t == 0:  # traversal 1 has no positions
            xy = (500_000.0 + 1.5 * i + float(torch.rand((), generator=g)), 6_900_000.0 + float(torch.rand((), generator=g)))
        out.append((t, i, xy))
    return out


def as_tensors(frames):
    t = torch.tensor([f[0] for f in frames])
    ids = torch.tensor([f[1] for f in frames])
    pos = torch.tensor([f[2] if f[2] is not None else (math.nan, math.nan) for f in frames], dtype=torch.float64)
    return t, ids, pos


@pytest.mark.parametrize("radius_m", [0.0, 5.0])
@pytest.mark.parametrize("with_positions", [False, True])
def test_near_duplicate_mask_equals_a_double_loop(radius_m, with_positions):
    g = torch.Generator().manual_seed(int(radius_m) + 10 * with_positions)
    for _ in range(5):
        fa, fp = random_frames(g, 16, with_positions), random_frames(g, 16, with_positions)
        (ta, ia, pa), (tp, ip, pp) = as_tensors(fa), as_tensors(fp)
        got = near_duplicate_mask(ta, ia, tp, ip, 2, pa if with_positions else None, pp if with_positions else None, radius_m)
        assert got.dtype == torch.bool
        assert got.tolist() == naive_mask(fa, fp, 2, radius_m if with_positions else 0.0)
    # metres reach beyond the window: ids 0 and 9 of traversal 0, 1 m apart
    same_place = [(0, 0, (0.0, 0.0)), (0, 9, (1.0, 0.0))]
    (t, i, x) = as_tensors(same_place)
    assert near_duplicate_mask(t, i, t, i, 2, x, x, 5.0).tolist() == [[False, True], [True, False]]
    assert not near_duplicate_mask(t, i, t, i, 2, x, x, 0.0).any()


@pytest.mark.parametrize("symmetric", [False, True])
def test_masked_loss_equals_a_per_row_log_softmax_loop(symmetric):
    torch.manual_seed(1)
    a = F.normalize(torch.randn(10, 8), dim=-1)
    p = F.normalize(torch.randn(10, 8), dim=-1)
    ignore = torch.rand(10, 10) < 0.4
    ignore[3] = True  # a row with only its target left (its diagonal set too: disregarded)
    got = info_nce(a, p, 0.1, symmetric, ignore).item()
    assert got == pytest.approx(naive_masked_info_nce(a, p, 0.1, ignore.tolist(), symmetric), rel=1e-5)
    assert got != pytest.approx(info_nce(a, p, 0.1, symmetric).item(), rel=1e-3)
    none = torch.zeros(10, 10, dtype=torch.bool)
    assert info_nce(a, p, 0.1, symmetric, none).item() == pytest.approx(info_nce(a, p, 0.1, symmetric).item())


def test_a_frame_drawn_twice_is_never_its_own_negative():
    # anchor 0 is frame 5, anchor 1 draws frame 5 as its positive: identical images, which the
    # unmasked loss would push apart
    x = F.normalize(torch.randn(3, 8), dim=-1)
    anchor, positive = x[[0, 1, 2]], x[[1, 0, 0]]
    ids_a, ids_p = torch.tensor([5, 6, 20]), torch.tensor([6, 5, 5])
    trav = torch.zeros(3, dtype=torch.long)
    ignore = near_duplicate_mask(trav, ids_a, trav, ids_p, 1)
    assert ignore.tolist() == [[False, True, True], [True, False, True], [False, False, False]]
    loss = info_nce(anchor, positive, 0.07, False, ignore)
    # rows 0 and 1 keep only their target; row 2 contrasts against the other two columns
    row2 = torch.log_softmax(anchor[2] @ positive.T / 0.07, 0)[2]
    assert loss.item() == pytest.approx(-row2.item() / 3, rel=1e-5)


def test_masked_gradients_are_finite():
    a = F.normalize(torch.randn(4, 8), dim=-1).requires_grad_()
    loss = info_nce(a, torch.eye(4, 8), 0.07, True, torch.ones(4, 4, dtype=torch.bool))
    loss.backward()
    assert loss.item() == 0 and torch.isfinite(a.grad).all()
