"""experiments/offtheshelf.py: one table of the checkpoint's heads and the random-init contrast rows."""

import runpy
import sys

import pandas as pd
import timm

from adapt.models.weights import save_backbone
from adapt.utils.paths import REPO_ROOT
from tests.training.conftest import TINY_TRAIN


def test_checkpoint_rows_and_random_init_rows(generic_route, tmp_path, monkeypatch):
    ckpt = tmp_path / "generic.safetensors"
    save_backbone(timm.create_model("vit_small_patch16_224", pretrained=False, depth=2, num_classes=0), ckpt)
    args = [f"data.root={generic_route}", f"out_dir={tmp_path / 'runs'}", *TINY_TRAIN, f"model.weights={ckpt}"]
    out, config = tmp_path / "table", tmp_path / "offtheshelf.yaml"
    config.write_text("name: offtheshelf\n")
    monkeypatch.setattr(sys, "argv", ["offtheshelf.py", str(config), *args, "--heads", "cls,gem", "--random-init", "gem", "--out", str(out)])
    try:
        runpy.run_path(str(REPO_ROOT / "experiments" / "offtheshelf.py"), run_name="__main__")
    except SystemExit as e:
        assert e.code == 0
    table = pd.read_csv(out.with_suffix(".csv"), comment="#")
    assert list(dict.fromkeys(zip(table["weights"], table["head"]))) == [("generic.safetensors", "cls"), ("generic.safetensors", "gem"), ("random init", "gem")]
    assert set(table["query"]) == {"day_offset", "night"}
    assert (tmp_path / "runs" / "offtheshelf_random_gem" / "metrics.json").is_file()
    assert "random init" in out.with_suffix(".md").read_text()
