import pytest
import torch
import torch.nn.functional as F

from adapt.models.dino_head import DINOHead


def test_structure_and_output():
    torch.manual_seed(0)
    head = DINOHead(32, out_dim=100, hidden=64, bottleneck=16)
    linears = [m for m in head.mlp if isinstance(m, torch.nn.Linear)]
    assert [(l.in_features, l.out_features) for l in linears] == [(32, 64), (64, 64), (64, 16)]
    assert sum(isinstance(m, torch.nn.GELU) for m in head.mlp) == 2
    x = torch.randn(5, 32)
    out = head(x)
    assert out.shape == (5, 100)
    # weight-normalised last layer with unit magnitudes: logits are cosines to the prototypes
    v = head.last_layer.parametrizations.weight.original1
    expected = F.normalize(head.mlp(x), dim=-1) @ F.normalize(v, dim=1).T
    torch.testing.assert_close(out, expected)
    assert out.abs().max() <= 1 + 1e-5


@pytest.mark.parametrize("norm_last_layer", [True, False])
def test_norm_last_layer_freezes_the_magnitudes(norm_last_layer):
    head = DINOHead(8, out_dim=20, hidden=16, bottleneck=4, norm_last_layer=norm_last_layer)
    g = head.last_layer.parametrizations.weight.original0
    assert torch.equal(g.detach(), torch.ones(20, 1)) and g.requires_grad is not norm_last_layer
    head(torch.randn(3, 8)).sum().backward()
    assert (g.grad is None) is norm_last_layer
    assert not hasattr(head.last_layer, "weight_g")  # the parametrisation API, not the deprecated hook


def test_default_width():
    assert DINOHead(384).out_dim == 65536
