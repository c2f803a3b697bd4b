"""The head registry: each head file registers itself, its settings become its config section."""

import dataclasses
import inspect

import pytest
import torch

from adapt.commands.build import build_head, head_args
from adapt.config import HeadConfig, load_config
from adapt.errors import ConfigError
from adapt.models.heads import HEAD_ARGS, HEADS, NoArgs, register

SALAD, CriSALAD, NetVLAD, VLAD = HEADS["salad"], HEADS["crisalad"], HEADS["netvlad"], HEADS["vlad"]


def test_unknown_head_lists_every_valid_name():
    with pytest.raises(ConfigError) as e:
        load_config(None, ["head.name=salda"])
    assert "head.name: unknown name 'salda' (did you mean 'salad'?)" in str(e.value)
    assert all(name in str(e.value) for name in HEADS)


def test_every_head_with_settings_has_its_config_section():
    sections = {f.name for f in dataclasses.fields(HeadConfig)} - {"name"}
    assert sections == {name for name, args in HEAD_ARGS.items() if args is not NoArgs}
    for name in sections:
        assert isinstance(getattr(HeadConfig(), name), HEAD_ARGS[name])


@pytest.mark.parametrize("name", sorted(HEADS))
def test_settings_defaults_are_the_constructors(name):
    # the config's defaults and a direct HEADS[name](dim) build the same head
    # a subclass head (CriSALAD) passes its base's settings on through **kwargs
    params = {k: v for cls in reversed(HEADS[name].__mro__) if "__init__" in vars(cls) for k, v in inspect.signature(cls.__init__).parameters.items()}
    for f in dataclasses.fields(HEAD_ARGS[name]):
        assert f.name in params, f"{name}: setting {f.name} is no constructor keyword"
        assert params[f.name].default == f.default, f"{name}.{f.name}"


def test_registering_a_name_twice_or_no_head_fails():
    with pytest.raises(ValueError, match="registered twice"):
        register("salad")(type("Other", (), {}))
    with pytest.raises(TypeError, match="no Head"):
        register("plain")(type("Plain", (), {}))
    assert HEADS["salad"] is SALAD and "plain" not in HEADS and SALAD.name == "salad" and CriSALAD.name == "crisalad"


@pytest.mark.parametrize("name", sorted(HEADS))
def test_callers_ask_the_head_what_it_is(name):
    # the SALAD family assigns patches to clusters and departs from SALAD's reference where an
    # image has no more patches than clusters; no other head does either
    family = issubclass(HEADS[name], SALAD)
    h = load_config(None, [f"head.name={name}"]).head
    assert HEADS[name].assigns_patches is family
    assert (HEADS[name].few_patches(getattr(h, name, None), 4) is not None) is family
    assert HEADS[name].few_patches(getattr(h, name, None), 10**4) is None
    if family:
        head = build_head(h, 16)
        plan = head.patch_assignment(torch.randn(2, 5, 16))
        assert plan.shape == (2, 5, head.clusters + 1)
        assert f"head.{name}.few_patches=floor" in HEADS[name].few_patches(getattr(h, name), 4)
    else:
        with pytest.raises(TypeError, match="assigns no patches"):
            build_head(h, 16).patch_assignment(torch.randn(2, 5, 16))


@pytest.mark.parametrize(
    "overrides, cls, dim",
    [
        (["head.name=salad"], SALAD, 64 * 128 + 256),
        (["head.name=salad", "head.salad.clusters=256"], SALAD, 256 * 128 + 256),
        (["head.name=crisalad", "head.crisalad.cross_layers=1"], CriSALAD, 64 * 128 + 256),
        (["head.name=netvlad", "head.netvlad.clusters=8"], NetVLAD, 8 * 384),
        (["head.name=vlad"], VLAD, 32 * 384),
    ],
)
def test_build_maps_config_fields(overrides, cls, dim):
    head = build_head(load_config(None, overrides).head, 384)
    assert type(head) is cls and head.out_dim() == dim


def test_only_the_named_heads_section_reaches_the_constructor():
    h = load_config(
        None,
        [
            "head.name=crisalad",
            "head.crisalad.sinkhorn_iters=5",
            "head.crisalad.sinkhorn_reg=0.5",
            "head.crisalad.cross_heads=8",
            "head.salad.sinkhorn_iters=9",
        ],
    ).head
    head = build_head(h, 384)
    assert head.sinkhorn_iters == 5 and head.sinkhorn_reg == 0.5
    assert head.cross.layers[0].self_attn.num_heads == 8 and len(head.cross.layers) == h.crisalad.cross_layers
    assert head_args(h) == ("crisalad", dataclasses.asdict(h.crisalad))


def test_crisalad_test_time_rule_is_a_head_setting():
    # CricaVPR's rule, attention across the eval batch, unless the config says otherwise
    for overrides, want in (([], True), (["head.crisalad.eval_cross_image=false"], False)):
        h = load_config(None, ["head.name=crisalad", *overrides]).head
        assert build_head(h, 384).eval_cross_image is want and head_args(h)[1]["eval_cross_image"] is want


def test_crisalad_heads_must_divide_cluster_dim():
    with pytest.raises(ConfigError, match=r"head.crisalad.cross_heads=3: must divide cluster_dim \(128\)"):
        load_config(None, ["head.name=crisalad", "head.crisalad.cross_heads=3"])


def test_trainable_flags():
    assert SALAD.trainable and CriSALAD.trainable and NetVLAD.trainable and not VLAD.trainable
    assert not HEADS["cls"].trainable and not HEADS["mean"].trainable
