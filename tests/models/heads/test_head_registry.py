import pytest

from adapt.build import build_head
from adapt.config import load_config
from adapt.errors import ConfigError
from adapt.models.heads import HEADS, SALAD, VLAD, CriSALAD, NetVLAD


def test_unknown_head_lists_every_valid_name():
    with pytest.raises(ConfigError) as e:
        build_head(load_config(None, ["head.name=salda"]).head, 384)
    assert "head.name: unknown name 'salda'" in str(e.value)
    assert all(name in str(e.value) for name in HEADS)


@pytest.mark.parametrize("overrides, cls, dim", [
    (["head.name=salad"], SALAD, 64 * 128 + 256),
    (["head.name=salad", "head.clusters=256"], SALAD, 256 * 128 + 256),
    (["head.name=crisalad", "head.cross_layers=1"], CriSALAD, 64 * 128 + 256),
    (["head.name=netvlad", "head.netvlad_clusters=8"], NetVLAD, 8 * 384),
    (["head.name=vlad"], VLAD, 32 * 384),
])
def test_build_maps_config_fields(overrides, cls, dim):
    head = build_head(load_config(None, overrides).head, 384)
    assert type(head) is cls and head.out_dim() == dim


def test_config_reaches_constructor_arguments():
    h = load_config(None, ["head.name=crisalad", "head.sinkhorn_iters=5", "head.sinkhorn_reg=0.5", "head.cross_heads=8"]).head
    head = build_head(h, 384)
    assert head.sinkhorn_iters == 5 and head.sinkhorn_reg == 0.5
    assert head.cross.layers[0].self_attn.num_heads == 8 and len(head.cross.layers) == h.cross_layers


def test_crisalad_heads_must_divide_cluster_dim():
    with pytest.raises(ConfigError, match="head.cross_heads"):
        build_head(load_config(None, ["head.name=crisalad", "head.cross_heads=3"]).head, 384)


def test_trainable_flags():
    assert SALAD.trainable and CriSALAD.trainable and NetVLAD.trainable and not VLAD.trainable
    assert not HEADS["cls"].trainable and not HEADS["mean"].trainable
