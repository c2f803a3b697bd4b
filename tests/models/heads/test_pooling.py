import pytest
import torch

from adapt.commands.build import build_head
from adapt.config import load_config
from adapt.errors import ConfigError
from adapt.models.heads.pooling import CLSHead, GeMHead, MeanHead


def test_gem_matches_formula_and_is_unit_norm():
    torch.manual_seed(0)
    x = torch.randn(3, 10, 6)
    head = GeMHead(6, p=3.0)
    out = head(x, x[:, 0], (2, 5))
    naive = torch.stack([torch.stack([(x[b, :, c].clamp(min=1e-6) ** 3).mean() ** (1 / 3) for c in range(6)]) for b in range(3)])
    torch.testing.assert_close(out, naive / naive.norm(dim=1, keepdim=True))
    assert head.p.requires_grad


def test_gem_p_fixed_is_not_a_parameter():
    head = GeMHead(4, p=2.0, learn_p=False)
    assert not list(head.parameters()) and "p" in head.state_dict()


def test_cls_and_mean():
    x = torch.randn(2, 4, 3)
    cls = torch.randn(2, 3)
    torch.testing.assert_close(CLSHead(3)(x, cls, (2, 2)), cls / cls.norm(dim=1, keepdim=True))
    m = x.mean(1)
    torch.testing.assert_close(MeanHead(3)(x, cls, (2, 2)), m / m.norm(dim=1, keepdim=True))


def test_unknown_head_lists_valid_names():
    with pytest.raises(ConfigError, match="head.name: unknown name 'gme' \\(did you mean 'gem'\\?\\); valid: .*cls.*gem.*mean"):
        build_head(load_config(None, ["head.name=gme"]).head, 384)
