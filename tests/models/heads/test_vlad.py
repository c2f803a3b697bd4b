import numpy as np
import pytest
import torch

from adapt.errors import AdaptError
from adapt.models.heads.vlad import VLAD


def naive_vlad(x, c):
    """The lesson's numpy reference: nearest centre, residual sums, intra-norm, L2."""
    v = np.zeros_like(c)
    for xi in x:
        k = int(np.argmin(((xi - c) ** 2).sum(-1)))
        v[k] += xi - c[k]
    v = v / (np.linalg.norm(v, axis=1, keepdims=True) + 1e-12)
    v = v.reshape(-1)
    return v / np.linalg.norm(v)


def test_lesson_worked_example():
    head = VLAD(2, clusters=2, normalize_input=False).set_vocabulary(torch.tensor([[0.0, 0.0], [4.0, 4.0]]))
    x = torch.tensor([[[0.2, 0.1], [-0.1, 0.3], [4.1, 3.9]]])
    out = head(x, x[:, 0], (1, 3))
    torch.testing.assert_close(out, torch.tensor([[0.172, 0.686, 0.500, -0.500]]), atol=1e-3, rtol=0)


@pytest.mark.parametrize("normalize", [False, True])
def test_fit_then_matches_naive_loops(normalize):
    rng = np.random.default_rng(0)
    feats = torch.tensor(rng.normal(size=(400, 6)), dtype=torch.float32)
    head = VLAD(6, clusters=4, normalize_input=normalize).init_from_features(feats)
    assert bool(head.fitted) and not head.trainable
    x = torch.tensor(rng.normal(size=(3, 20, 6)), dtype=torch.float32)
    out = head(x, x[:, 0], (4, 5))
    xn = torch.nn.functional.normalize(x, dim=-1) if normalize else x
    naive = np.stack([naive_vlad(xn[b].numpy(), head.centroids.numpy()) for b in range(3)])
    np.testing.assert_allclose(out.numpy(), naive, atol=1e-5)


def test_vocabulary_travels_with_state_dict():
    head = VLAD(6, clusters=4).init_from_features(torch.randn(300, 6))
    fresh = VLAD(6, clusters=4)
    fresh.load_state_dict(head.state_dict())
    x = torch.randn(2, 10, 6)
    torch.testing.assert_close(fresh(x, x[:, 0], (2, 5)), head(x, x[:, 0], (2, 5)))


def test_unfitted_use_is_a_clear_error():
    with pytest.raises(AdaptError, match="no vocabulary.*fit"):
        VLAD(6, clusters=4)(torch.randn(1, 5, 6), torch.randn(1, 6), (1, 5))
    with pytest.raises(ValueError, match="needs"):
        VLAD(6, clusters=4).init_from_features(torch.randn(3, 6))
