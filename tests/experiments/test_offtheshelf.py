"""experiments/offtheshelf.py: one table of the checkpoint's heads and the random-init contrast rows."""

import runpy
import sys

import pandas as pd
import pytest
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


def run_offtheshelf(monkeypatch, *argv) -> int:
    monkeypatch.setattr(sys, "argv", ["offtheshelf.py", *map(str, argv)])
    try:
        runpy.run_path(str(REPO_ROOT / "experiments" / "offtheshelf.py"), run_name="__main__")
    except SystemExit as e:
        return e.code
    return 0


@pytest.mark.parametrize("cached", [True, False])
def test_start_auto_is_dino_from_the_hub_cache_else_the_checkpoint_made_here(generic_route, tmp_path, monkeypatch, capsys, request, cached):
    if cached:
        request.getfixturevalue("dino_in_hub_cache")
    else:
        request.getfixturevalue("hub_cache")  # empty, and the hub offline
    monkeypatch.chdir(REPO_ROOT)  # the generic start's checkpoint path is the checkout's
    config = tmp_path / "offtheshelf.yaml"
    config.write_text(f"_base_: {REPO_ROOT / 'configs' / 'demo.yaml'}\nname: offtheshelf\n")
    tiny = [o for o in TINY_TRAIN if not o.startswith(("model.backbone=", "model.weights="))]
    out = tmp_path / "table"
    args = [config, f"data.root={generic_route}", f"out_dir={tmp_path / 'runs'}", *tiny, "--heads", "gem", "--start", "auto", "--out", out]
    assert run_offtheshelf(monkeypatch, *args) == 0
    start, label = ("dino", "timm:dino") if cached else ("generic", "generic_vits16.safetensors")
    banner = [line for line in capsys.readouterr().err.splitlines() if line.startswith("start: ")]
    assert len(banner) == 1 and banner[0].startswith("start: DINO ViT-S/16" if cached else "start: the generic ViT-S/16 made here")
    table = pd.read_csv(out.with_suffix(".csv"))
    assert list(dict.fromkeys(table["weights"])) == [label, "random init"]
    md = out.with_suffix(".md").read_text().splitlines()
    # the header reruns the same start, never auto
    assert f"--start {start} --out" in md[0] and "--start auto" not in md[0]
    assert md[5].startswith(f"Started from {'DINO ViT-S/16' if cached else 'the generic ViT-S/16 made here'} (`--start {start}`")
    assert md[5].endswith(f"Backbone weights (column `weights` of the CSV): {label}, random init.")


def test_start_refuses_a_config_that_does_not_start_from_the_generic_vits16(tmp_path, monkeypatch, capsys):
    config = tmp_path / "dora.yaml"
    config.write_text(f"_base_: {REPO_ROOT / 'configs' / 'backbones' / 'dora_vits16.yaml'}\n")
    assert run_offtheshelf(monkeypatch, config, "--start", "dino") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"offtheshelf.py: error: {config}: --start replaces the generic ViT-S/16")
