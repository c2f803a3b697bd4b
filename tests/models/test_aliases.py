"""The backbone names users type map to the canonical timm architectures."""

import pytest

from adapt.commands.build import backbone_args, build_backbone
from adapt.config import load_config
from adapt.errors import ConfigError
from adapt.models.aliases import BACKBONE_ALIASES, release_for, resolve_backbone, stated_patch_size


@pytest.mark.parametrize(
    ("alias", "timm_name", "patch"),
    [
        ("dino_vits16", "vit_small_patch16_224.dino", 16),
        ("dinov2_vits14", "vit_small_patch14_dinov2.lvd142m", 14),
        ("dora_vits16", "vit_small_patch16_224", 16),
    ],
)
def test_alias_builds_the_canonical_architecture(alias, timm_name, patch):
    m = load_config(None, [f"model.backbone={alias}", "model.depth=2", "model.weights=none"]).model
    assert resolve_backbone(alias) == timm_name and backbone_args(m)[0] == timm_name
    backbone, _ = build_backbone(m)
    assert backbone.patch_size == patch == stated_patch_size(alias) and backbone.embed_dim == 384 and len(backbone.blocks) == 2
    assert release_for(alias).timm_name == timm_name


def test_canonical_names_pass_through_and_find_their_release():
    assert resolve_backbone("vit_base_patch16_224") == "vit_base_patch16_224"
    assert stated_patch_size("vit_base_patch8_224") == 8 and stated_patch_size("resnet50") is None
    assert release_for("vit_small_patch14_dinov2.lvd142m") is BACKBONE_ALIASES["dinov2_vits14"]
    assert release_for("vit_small_patch16_224") is None
    assert release_for("vit_small_patch16_224", "ckpt/dinov2_vits14_pretrain.pth") is BACKBONE_ALIASES["dinov2_vits14"]


@pytest.mark.parametrize("name", ["dinov3_vits16", "dino_vit16", "vit_tiny_patch99"])
def test_unknown_backbone_lists_the_valid_ones(name):
    with pytest.raises(ConfigError, match="model.backbone: .*; valid: dino_vits16, dinov2_vits14, dora_vits16 or a timm ViT name"):
        build_backbone(load_config(None, [f"model.backbone={name}", "model.weights=none"]).model)
