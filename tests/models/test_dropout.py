import pytest
import torch
import torch.nn.functional as F

from adapt.models.dropout import Dropout


def test_drops_p_of_the_elements_and_keeps_the_mean():
    torch.manual_seed(0)
    x = torch.ones(1000, 1001)  # odd size: the last 64-bit draw is only partly used
    out = Dropout(0.3).train()(x)
    dropped = (out == 0).float().mean().item()
    assert abs(dropped - 0.3) < 0.003
    kept = out[out != 0]
    torch.testing.assert_close(kept, torch.full_like(kept, 65536 / (65536 - round(0.3 * 65536))))
    assert abs(out.mean().item() - 1) < 0.005


def test_mask_elements_are_independent_across_the_lanes_of_one_draw():
    torch.manual_seed(1)
    keep = (Dropout(0.5).train()(torch.ones(400_000)) != 0).float().view(-1, 4)
    # the four elements cut from one 64-bit number: pairwise correlation ~ 0 (|r| < 5 / sqrt(n))
    r = torch.corrcoef(keep.T)
    assert (r - torch.eye(4)).abs().max() < 5 / keep.shape[0] ** 0.5
    assert (keep.mean(0) - 0.5).abs().max() < 0.005


def test_gradient_is_the_scaled_mask_and_eval_is_identity():
    torch.manual_seed(2)
    layer = Dropout(0.25).train()
    x = torch.randn(64, 33, requires_grad=True)
    out = layer(x)
    out.sum().backward()
    mask = out.detach() != 0
    torch.testing.assert_close(x.grad, mask.float() * layer.scale)
    torch.testing.assert_close(out.detach(), x.detach() * mask * layer.scale)
    assert layer.eval()(x) is x and Dropout(0.0).train()(x) is x


def test_same_seed_same_mask_and_bf16_keeps_dtype():
    x = torch.randn(128, 512).to(torch.bfloat16)
    torch.manual_seed(3)
    a = Dropout(0.3).train()(x)
    torch.manual_seed(3)
    b = Dropout(0.3).train()(x)
    assert a.dtype == torch.bfloat16 and torch.equal(a, b)


def test_matches_torch_dropout_in_distribution():
    torch.manual_seed(4)
    x = torch.randn(256, 512)
    ours, theirs = Dropout(0.3).train()(x), F.dropout(x, 0.3, training=True)
    assert abs((ours == 0).float().mean() - (theirs == 0).float().mean()) < 0.01
    assert abs(ours.pow(2).mean() - theirs.pow(2).mean()) < 0.05 * theirs.pow(2).mean()


@pytest.mark.parametrize("p", [-0.1, 1.0])
def test_bad_probability_is_refused(p):
    with pytest.raises(ValueError, match="dropout probability"):
        Dropout(p)
