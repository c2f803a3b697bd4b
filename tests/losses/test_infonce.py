import math

import pytest
import torch
import torch.nn.functional as F

from adapt.losses.infonce import info_nce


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
