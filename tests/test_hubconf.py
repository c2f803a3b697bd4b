"""torch.hub.load of this repository gives what adapt.load gives."""

from pathlib import Path

import numpy as np
import torch

import adapt
from adapt.commands.build import build_model, model_spec
from adapt.config import load_config
from adapt.models.portable import save_model
from tests.conftest import TINY_MODEL, place_image, write_image

REPO = Path(__file__).resolve().parents[1]


def test_hub_entry_loads_a_local_model(tmp_path):
    cfg = load_config(None, [*TINY_MODEL, "head.name=gem"])
    model, source = build_model(cfg)
    save_model(tmp_path / "model.pt", model, model_spec(cfg, source))
    hub = torch.hub.load(str(REPO), "adapted_model", path=tmp_path / "model.pt", source="local")
    direct = adapt.load(tmp_path / "model.pt")
    assert type(hub).__name__ == "AdaptedModel" and not hub.training
    assert hub.fingerprint() == direct.fingerprint()
    frames = [write_image(tmp_path / f"{i}.png", place_image(i)) for i in range(3)]
    np.testing.assert_array_equal(hub.describe(frames), direct.describe(frames))
    fp32 = torch.hub.load(str(REPO), "adapted_model", path=tmp_path, source="local", precision="fp32")
    assert fp32.precision == "fp32"
