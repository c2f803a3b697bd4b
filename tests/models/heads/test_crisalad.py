import pytest
import torch
import torch.nn.functional as F

from adapt.models.heads.crisalad import CriSALAD, CriSALADArgs


def tiny(**kw):
    kw = dict(clusters=6, cluster_dim=8, token_dim=12, hidden=24, dropout=0.0, cross_dropout=0.0, cross_heads=2) | kw
    return CriSALAD(16, **kw)


def naive_attention(attn, x):
    """Multi-head self-attention of one sequence x (s, l), from the module's weights."""
    s, l = x.shape
    h = attn.num_heads
    q, k, v = (x @ attn.in_proj_weight.T + attn.in_proj_bias).chunk(3, dim=-1)
    q, k, v = (t.reshape(s, h, l // h).transpose(0, 1) for t in (q, k, v))
    w = torch.softmax(q @ k.transpose(1, 2) / (l // h) ** 0.5, dim=-1)
    return (w @ v).transpose(0, 1).reshape(s, l) @ attn.out_proj.weight.T + attn.out_proj.bias


def naive_descriptors(head, patches, cls, cross_image):
    """Token slot k of image i attends to slot k of every image of the batch (cross_image) or
    of image i alone, through pre-norm layers written out one sequence at a time."""
    token, clusters = head.token(cls), head.aggregate(patches, head.transport_plan(patches))
    b, m, _ = clusters.shape
    tokens = torch.cat([head.token_in(token).unsqueeze(1), clusters], dim=1)
    out = torch.empty_like(tokens)
    groups = [list(range(b))] if cross_image else [[i] for i in range(b)]
    for slot in range(m + 1):
        for group in groups:
            x = tokens[group, slot]
            for layer in head.cross.layers:
                x = x + naive_attention(layer.self_attn, layer.norm1(x))
                x = x + layer.linear2(F.gelu(layer.linear1(layer.norm2(x))))
            out[group, slot] = x
    token = token + head.token_out(out[:, 0])
    desc = torch.cat([F.normalize(token, dim=-1), F.normalize(out[:, 1:], dim=-1).flatten(1)], dim=-1)
    return F.normalize(desc, dim=-1)


@pytest.mark.parametrize("cross_image", [True, False])
def test_eval_matches_naive_encoding(cross_image):
    torch.manual_seed(0)
    head = tiny(eval_cross_image=cross_image).eval()
    patches, cls = torch.randn(5, 9, 16), torch.randn(5, 16)
    with torch.no_grad():
        torch.testing.assert_close(head(patches, cls, (3, 3)), naive_descriptors(head, patches, cls, cross_image), atol=1e-5, rtol=0)


def test_cross_image_eval_encodes_as_training_does():
    # CricaVPR's test-time rule: the same function as in train mode, dropout aside
    torch.manual_seed(0)
    head = tiny()
    patches, cls = torch.randn(4, 9, 16), torch.randn(4, 16)
    with torch.no_grad():
        torch.testing.assert_close(head.eval()(patches, cls, (3, 3)), head.train()(patches, cls, (3, 3)), atol=1e-5, rtol=0)


def test_batch_wise_differs_from_image_by_image_only_with_cross_image_eval():
    torch.manual_seed(0)
    patches, cls = torch.randn(4, 9, 16), torch.randn(4, 16)
    cross = tiny(eval_cross_image=True).eval()
    alone = tiny(eval_cross_image=False).eval()
    alone.load_state_dict(cross.state_dict())
    with torch.no_grad():
        one_by_one = torch.cat([cross(patches[i : i + 1], cls[i : i + 1], (3, 3)) for i in range(4)])
        # a batch of one has no other image to attend to: both rules agree on it
        torch.testing.assert_close(one_by_one, alone(patches, cls, (3, 3)), atol=1e-6, rtol=0)
        assert (cross(patches, cls, (3, 3)) - one_by_one).abs().max() > 1e-3


def test_cross_image_eval_depends_on_batch_membership_not_order():
    # no positional encoding along the batch: permuting a batch permutes its descriptors
    torch.manual_seed(0)
    head = tiny().eval()
    patches, cls = torch.randn(5, 9, 16), torch.randn(5, 16)
    with torch.no_grad():
        full = head(patches, cls, (3, 3))
        order = [3, 0, 4, 2, 1]
        torch.testing.assert_close(head(patches[order], cls[order], (3, 3)), full[order], atol=1e-6, rtol=0)
        assert (head(patches[:3], cls[:3], (3, 3)) - full[:3]).abs().max() > 1e-3


def test_per_image_eval_ignores_the_rest_of_the_batch():
    torch.manual_seed(0)
    head = tiny(eval_cross_image=False).eval()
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
