"""An adapted ``model.pt`` that travels: the weights with everything needed to rebuild the
network (timm architecture and arguments, head and arguments) and to feed it (the evaluation
preprocessing), so loading it needs neither the config it was trained under nor the backbone
checkpoint it started from.

The file is ``{"format": FORMAT, "spec": {...}, "state_dict": {...}}`` of plain containers
and tensors, read with ``torch.load(weights_only=True)``. ``adapt.commands.build.model_spec`` writes
the spec; this module only replays it."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from adapt.errors import DataError
from adapt.models.backbone import ViTBackbone, create_vit
from adapt.models.heads import HEADS
from adapt.models.vpr import VPRModel
from adapt.utils.io import atomic_path, first_line, load_torch_file

FORMAT = "adapt.model/1"


def save_model(path: str | os.PathLike, model: VPRModel, spec: dict) -> None:
    """Write ``model``'s weights with ``spec``, atomically."""
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    with atomic_path(path) as tmp:
        torch.save({"format": FORMAT, "spec": spec, "state_dict": state}, tmp)


def read_model_file(path: str | os.PathLike) -> tuple[dict | None, dict[str, torch.Tensor]]:
    """(spec, state dict) of a model file; the spec is None for a bare state dict, the layout
    ``model.pt`` had before it carried its spec."""
    obj = load_torch_file(path, "model")
    if isinstance(obj, dict) and "format" in obj:
        if obj["format"] != FORMAT or not isinstance(obj.get("spec"), dict) or not isinstance(obj.get("state_dict"), dict):
            raise DataError(f"{path}: model format {obj['format']!r} is not {FORMAT!r}, the one this adapt reads")
        return obj["spec"], obj["state_dict"]
    if isinstance(obj, dict) and obj and all(isinstance(v, torch.Tensor) for v in obj.values()):
        return None, obj
    raise DataError(f"{path}: neither an adapted model nor a state dict")


def rebuild(spec: dict, state: dict[str, torch.Tensor], source: str | Path) -> VPRModel:
    """The network of ``spec`` with the weights ``state``, in eval mode: no backbone
    checkpoint is read and nothing is randomly initialised that ``state`` does not overwrite."""
    try:
        backbone, head = spec["backbone"], spec["head"]
        vit = create_vit(backbone["name"], **backbone["kwargs"])
        model = VPRModel(ViTBackbone(vit), HEADS[head["name"]](vit.embed_dim, **head["kwargs"]))
        result = model.load_state_dict(state, strict=False)
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        # load_state_dict's first line is only "Error(s) in loading state_dict": the reason follows
        reason = next((line.strip() for line in str(e).splitlines()[1:] if line.strip()), first_line(e))
        raise DataError(f"{source}: cannot rebuild its model ({reason}); re-export it with this adapt") from None
    if result.missing_keys or result.unexpected_keys:
        raise DataError(
            f"{source}: cannot rebuild its model (its weights do not fit its architecture: {len(result.missing_keys)} missing, "
            f"{len(result.unexpected_keys)} unexpected, e.g. {(result.missing_keys + result.unexpected_keys)[0]}); re-export it with this adapt"
        )
    return model.eval()
