import numpy as np
import pytest
import torch

from adapt.models.heads.sinkhorn import sinkhorn


def naive_sinkhorn(scores, rows, cols, iters, reg):
    """The lesson's exp-space algorithm, written with loops in float64."""
    r, c = scores.shape
    g = np.exp(np.asarray(scores, np.float64) / reg)
    a, b = np.ones(r), np.ones(c)
    for _ in range(iters):
        for i in range(r):
            a[i] = rows[i] / sum(g[i, k] * b[k] for k in range(c))
        for k in range(c):
            b[k] = cols[k] / sum(a[i] * g[i, k] for i in range(r))
    return np.array([[a[i] * g[i, k] * b[k] for k in range(c)] for i in range(r)])


def test_lesson_worked_example_two_iterations():
    kernel = torch.tensor([[4.0, 1.0], [1.0, 2.0]])
    plan = sinkhorn(kernel.log(), torch.zeros(2), torch.zeros(2), iters=2, reg=1.0).exp()
    # the lesson rounds every intermediate to three decimals, hence the tolerance
    torch.testing.assert_close(plan, torch.tensor([[0.731, 0.255], [0.269, 0.745]]), atol=2e-3, rtol=0)
    torch.testing.assert_close(plan.sum(0), torch.ones(2))  # the column step comes last: exact


def test_marginals_met_with_enough_iterations():
    torch.manual_seed(0)
    scores = torch.randn(3, 5, 7) * 2
    rows = torch.rand(3, 5) + 0.1
    cols = torch.rand(3, 7) + 0.1
    cols = cols / cols.sum(-1, keepdim=True) * rows.sum(-1, keepdim=True)
    plan = sinkhorn(scores, rows.log(), cols.log(), iters=300, reg=0.7).exp()
    torch.testing.assert_close(plan.sum(-1), rows, atol=1e-5, rtol=0)
    torch.testing.assert_close(plan.sum(-2), cols, atol=1e-5, rtol=0)


@pytest.mark.parametrize("iters, reg", [(1, 1.0), (3, 1.0), (5, 0.3)])
def test_matches_naive_exp_space_loops(iters, reg):
    rng = np.random.default_rng(1)
    scores = rng.normal(size=(4, 6))
    rows, cols = rng.uniform(0.5, 2, 4), rng.uniform(0.5, 2, 6)
    cols = cols / cols.sum() * rows.sum()
    plan = sinkhorn(torch.tensor(scores), torch.tensor(np.log(rows)), torch.tensor(np.log(cols)), iters, reg).exp()
    np.testing.assert_allclose(plan.numpy(), naive_sinkhorn(scores, rows, cols, iters, reg), rtol=1e-10)


def test_sharp_kernels_stay_finite_in_log_space():
    scores = torch.tensor([[500.0, -500.0], [-500.0, 500.0]])
    plan = sinkhorn(scores, torch.zeros(2), torch.zeros(2), iters=3, reg=0.01).exp()
    assert torch.isfinite(plan).all()
    torch.testing.assert_close(plan, torch.eye(2))


def test_rejects_bad_arguments():
    with pytest.raises(ValueError):
        sinkhorn(torch.zeros(2, 2), torch.zeros(2), torch.zeros(2), iters=0)
    with pytest.raises(ValueError):
        sinkhorn(torch.zeros(2, 2), torch.zeros(2), torch.zeros(2), reg=0.0)
