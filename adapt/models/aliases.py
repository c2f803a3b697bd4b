"""The backbone names users type (``dino_vits16``, ``dinov2_vits14``, ``dora_vits16``) and
where each one's official weights are released, for the error that a missing checkpoint gives."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Release:
    timm_name: str  # the timm architecture (with its pretrained tag where timm hosts the weights)
    title: str
    url: str  # the official release of the weights
    filename: str  # the file name that release downloads as


DINO_URL = "https://dl.fbaipublicfiles.com/dino/dino_deitsmall16_pretrain/dino_deitsmall16_pretrain.pth"
DINOV2_URL = "https://dl.fbaipublicfiles.com/dinov2/dinov2_vits14/dinov2_vits14_pretrain.pth"
# DoRA ViT-S/16, 100 epochs on WT-Venice, as linked from github.com/shashankvkt/DoRA_ICLR24
DORA_URL = "https://drive.google.com/file/d/1lkgfwyWWpzG0jKbn8h3zNhZJYxJOjqnN/view?usp=sharing"

BACKBONE_ALIASES = {
    "dino_vits16": Release("vit_small_patch16_224.dino", "DINO ViT-S/16", DINO_URL, "dino_deitsmall16_pretrain.pth"),
    "dinov2_vits14": Release("vit_small_patch14_dinov2.lvd142m", "DINOv2 ViT-S/14", DINOV2_URL, "dinov2_vits14_pretrain.pth"),
    # not on the timm hub: model.weights must name the downloaded file
    "dora_vits16": Release("vit_small_patch16_224", "DoRA ViT-S/16", DORA_URL, "dora_vits16_wt_venice.pth"),
}


def resolve_backbone(name: str) -> str:
    """The timm architecture name of ``name``: an alias's, else ``name`` itself."""
    release = BACKBONE_ALIASES.get(name)
    return release.timm_name if release else name


def stated_patch_size(name: str) -> int | None:
    """The patch size that the timm name of ``name`` states, as timm's ViT names do
    (``vit_small_patch16_224``: 16), or None: for what reads configs without building their
    backbones (a built one says ``ViTBackbone.patch_size``)."""
    found = re.search(r"patch(\d+)", resolve_backbone(name))
    return int(found[1]) if found else None


def release_for(backbone: str, weights: str = "") -> Release | None:
    """The release a config means: by its alias, its tagged timm name, or the checkpoint's file name."""
    if backbone in BACKBONE_ALIASES:
        return BACKBONE_ALIASES[backbone]
    for release in BACKBONE_ALIASES.values():
        if ("." in release.timm_name and release.timm_name == backbone) or (weights and Path(weights).name == release.filename):
            return release
    return None


def where_to_get(backbone: str, weights: str = "") -> str:
    """`` ; download <title> from <url> ...`` for a known release, else a pointer to the choices."""
    release = release_for(backbone, weights)
    if release is None:
        return "; point model.weights at a local checkpoint, or set model.weights=none for an explicit random init"
    return f"; download {release.title} from {release.url} and set model.weights=PATH (or model.weights=none for an explicit random init)"
