import numpy as np
import torch

from adapt.models.heads.netvlad import NetVLAD
from adapt.models.heads.vlad import VLAD


def naive_netvlad(x, w, bias, c):
    """Loops: softmax over clusters of w_k . x_i + b_k, weighted residual sums, norms."""
    n, k_ = len(x), len(c)
    v = np.zeros_like(c)
    for i in range(n):
        logits = np.array([w[k] @ x[i] + bias[k] for k in range(k_)])
        a = np.exp(logits - logits.max())
        a /= a.sum()
        for k in range(k_):
            v[k] += a[k] * (x[i] - c[k])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v = v.reshape(-1)
    return v / np.linalg.norm(v)


def test_matches_naive_loops():
    torch.manual_seed(0)
    head = NetVLAD(5, clusters=3, normalize_input=False)
    x = torch.randn(2, 7, 5)
    out = head(x, x[:, 0], (1, 7))
    w, b, c = (t.detach().double().numpy() for t in (head.assign.weight, head.assign.bias, head.centroids))
    naive = np.stack([naive_netvlad(x[i].double().numpy(), w, b, c) for i in range(2)])
    np.testing.assert_allclose(out.detach().numpy(), naive, atol=1e-5)
    assert head.trainable and out.shape == (2, head.out_dim()) == (2, 15)


def test_kmeans_init_is_softmax_of_distances_and_tends_to_vlad():
    torch.manual_seed(0)
    feats = torch.randn(500, 8)
    net = NetVLAD(8, clusters=4, alpha=1e4).init_from_features(feats)
    vlad = VLAD(8, clusters=4).init_from_features(feats)
    torch.testing.assert_close(net.centroids.detach(), vlad.centroids)  # same faiss seed
    x = torch.nn.functional.normalize(torch.randn(3, 6, 8), dim=-1)
    logits = net.assign(x)
    dist = -net.alpha * torch.cdist(x, net.centroids.detach()).pow(2)
    torch.testing.assert_close(logits.softmax(-1), dist.softmax(-1), atol=1e-4, rtol=0)
    torch.testing.assert_close(net(x, x[:, 0], (2, 3)), vlad(x, x[:, 0], (2, 3)), atol=1e-4, rtol=0)


def test_gradients_reach_assignment_and_centroids():
    head = NetVLAD(6, clusters=3)
    out = head(torch.randn(2, 5, 6), torch.randn(2, 6), (1, 5))
    (out @ torch.randn(out.shape[1])).sum().backward()
    assert head.assign.weight.grad.abs().sum() > 0 and head.centroids.grad.abs().sum() > 0
