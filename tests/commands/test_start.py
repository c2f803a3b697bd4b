"""Where the demo and the study start: DINO ViT-S/16 where the machine can get it, else the
generic ViT-S/16 made here, resolved once and named everywhere."""

import os
import subprocess
import sys

import pytest

import adapt.models.weights as weights
from adapt.commands.start import check_starts_generic, generic_hint, pick_start, resolve_start, resolved_argv
from adapt.errors import ConfigError
from adapt.utils.paths import REPO_ROOT
from tests.conftest import write_hub_checkpoint


def test_auto_starts_from_dino_when_the_hub_cache_holds_it(dino_in_hub_cache, capsys):
    start, why = resolve_start("auto")
    assert (start.name, why) == ("dino", "DINO ViT-S/16 is in the hub cache")
    assert start.overrides() == ["model.backbone=vit_small_patch16_224.dino", "model.weights=auto"]
    assert pick_start("auto") == "dino"
    banner = capsys.readouterr().err.splitlines()
    assert len(banner) == 1 and banner[0].startswith("start: DINO ViT-S/16 (configs/backbones/dino_vits16.yaml: ")
    assert "--start generic (make START=generic)" in banner[0]


def test_auto_without_hub_or_cache_starts_from_the_checkpoint_made_here(hub_cache, capsys):
    start, why = resolve_start("auto")
    assert (start.name, why) == ("generic", "DINO ViT-S/16 is not in the hub cache and HF_HUB_OFFLINE is set")
    assert start.overrides() == ["model.backbone=vit_small_patch16_224", "model.weights=experiments/pretrain/generic_vits16.safetensors"]
    # a start named outright is taken as it is, and said nowhere but in what it writes
    assert pick_start("generic") == "generic" and pick_start("dino") == "dino" and capsys.readouterr().err == ""
    with pytest.raises(ConfigError, match="--start 'dinov2': expected one of auto, dino, generic"):
        resolve_start("dinov2")


@pytest.mark.parametrize("downloaded, start", [(True, "dino"), (False, "generic")])
def test_auto_downloads_dino_when_the_hub_answers(hub_cache, monkeypatch, tmp_path, downloaded, start):
    monkeypatch.delenv("HF_HUB_OFFLINE")
    monkeypatch.setattr(weights, "hub_reachable", lambda: True)
    fetched = []
    monkeypatch.setattr(weights, "download_timm_file", lambda cfg: fetched.append(cfg["hf_hub_id"]) or (str(tmp_path / "w") if downloaded else None))
    got, why = resolve_start("auto")
    assert got.name == start and fetched == ["timm/vit_small_patch16_224.dino"]
    assert why.startswith("downloaded DINO ViT-S/16 from https://huggingface.co") if downloaded else "the download of DINO ViT-S/16 failed" in why


@pytest.mark.parametrize("cached", [True, False])
def test_the_module_prints_the_start_for_make_and_one_line_why(hub_cache, cached):
    if cached:
        import timm

        write_hub_checkpoint(hub_cache, "timm/vit_small_patch16_224.dino", timm.create_model("vit_small_patch16_224", depth=1, num_classes=0).state_dict())
    # a fresh process reads the cache from HF_HUB_CACHE and the offline hub from HF_HUB_OFFLINE
    assert os.environ["HF_HUB_CACHE"] == str(hub_cache) and os.environ["HF_HUB_OFFLINE"] == "1"
    done = subprocess.run([sys.executable, "-m", "adapt.commands.start", "auto"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout == ("dino\n" if cached else "generic\n")
    banner = [line for line in done.stderr.splitlines() if line.startswith("start: ")]
    assert len(banner) == 1 and ("is in the hub cache" if cached else "HF_HUB_OFFLINE is set") in banner[0]


def test_resolved_argv_names_the_start_auto_became():
    assert resolved_argv(["cfg.yaml", "--start", "auto", "--out", "auto"], "dino") == ["cfg.yaml", "--start", "dino", "--out", "auto"]
    assert resolved_argv(["--start=auto"], "generic") == ["--start=generic"]
    assert resolved_argv(["--start", "dino"], "dino") == ["--start", "dino"]


def test_a_start_only_replaces_the_generic_vits16(tmp_path):
    check_starts_generic("demo")
    check_starts_generic(REPO_ROOT / "configs" / "demo_train.yaml", ["head.name=salad"])
    with pytest.raises(
        ConfigError,
        match=r"dora_vits16.yaml: --start replaces the generic ViT-S/16 .* but this starts from model.backbone=vit_small_patch16_224 model.weights=checkpoints/dora_vits16_wt_venice.pth",
    ):
        check_starts_generic(REPO_ROOT / "configs" / "backbones" / "dora_vits16.yaml")
    with pytest.raises(ConfigError, match="model.weights=none"):
        check_starts_generic("demo", ["model.weights=none"])


def test_generic_hint_only_for_the_dino_start_and_with_a_reachable_path(tmp_path, monkeypatch):
    assert generic_hint("dinov2_vits14") == "" and generic_hint("vit_small_patch16_224") == ""
    here = "; or start from the generic ViT-S/16 made here: model.backbone=vit_small_patch16_224 model.weights="
    monkeypatch.chdir(REPO_ROOT)
    assert generic_hint("dino_vits16") == here + "experiments/pretrain/generic_vits16.safetensors"
    monkeypatch.chdir(tmp_path)  # elsewhere, the checkout's file by its absolute path
    assert generic_hint("vit_small_patch16_224.dino") == here + str(REPO_ROOT / "experiments/pretrain/generic_vits16.safetensors")
