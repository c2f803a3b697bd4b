import pytest
import torch

from adapt.models.heads.crisalad import CriSALAD, CriSALADArgs


def tiny(**kw):
    kw = dict(clusters=6, cluster_dim=8, token_dim=12, hidden=24, dropout=0.0, cross_dropout=0.0, cross_heads=2) | kw
    return CriSALAD(16, **kw)


def test_eval_descriptor_ignores_the_rest_of_the_batch():
    torch.manual_seed(0)
    head = tiny().eval()
    patches, cls = torch.randn(5, 9, 16), torch.randn(5, 16)
    alone = head(patches[:1], cls[:1], (3, 3))
    for others in ([1, 2], [3], [4, 2, 1, 3]):
        idx = [0] + others
        mixed = head(patches[idx], cls[idx], (3, 3))
        torch.testing.assert_close(mixed[:1], alone, atol=1e-6, rtol=0)
    # position within the batch does not matter either
    torch.testing.assert_close(head(patches[[3, 0]], cls[[3, 0]], (3, 3))[1:], alone, atol=1e-6, rtol=0)


def test_train_mode_attends_across_images():
    torch.manual_seed(0)
    head = tiny().train()
    patches, cls = torch.randn(3, 9, 16), torch.randn(3, 16)
    a = head(patches, cls, (3, 3))
    patches2 = patches.clone()
    patches2[1:] = torch.randn(2, 9, 16)
    b = head(patches2, cls, (3, 3))
    assert (a[0] - b[0]).abs().max() > 1e-4  # image 0 is unchanged, its descriptor is not


def test_shapes_norm_plan_and_gradients():
    torch.manual_seed(0)
    head = tiny().train()
    out, plan = head(torch.randn(4, 9, 16), torch.randn(4, 16), (3, 3), return_plan=True)
    assert out.shape == (4, head.out_dim()) == (4, 6 * 8 + 12) and plan.shape == (4, 9, 7)
    torch.testing.assert_close(out.norm(dim=-1), torch.ones(4))
    (out @ torch.randn(out.shape[1])).sum().backward()
    assert all(p.grad is not None for p in head.cross.parameters())
    assert head.token_out.weight.grad.abs().sum() > 0


def test_heads_must_divide_cluster_dim():
    # one rule: the constructor refuses what the config check refuses, in the same words
    problem = CriSALADArgs(cluster_dim=8, cross_heads=3).cross_check()
    assert problem == "cross_heads=3: must divide cluster_dim (8)"
    with pytest.raises(ValueError) as e:
        tiny(cross_heads=3)
    assert str(e.value) == problem
    assert CriSALADArgs(cluster_dim=8, cross_heads=2).cross_check() is None
