"""Checkpoint layouts the real releases use, written by the tests themselves."""

import argparse

import pytest
import timm
import torch
from safetensors.torch import save_file

from adapt.build import build_backbone
from adapt.config import load_config
from adapt.errors import DataError

TINY = ["model.backbone=vit_small_patch16_224", "model.depth=2"]


def tiny_vit(name="vit_small_patch16_224", seed=1):
    torch.manual_seed(seed)
    return timm.create_model(name, pretrained=False, num_classes=0, depth=2, dynamic_img_size=True)


def model_cfg(*extra):
    return load_config(None, [*TINY, *extra]).model


def assert_same(backbone, reference):
    got, want = backbone.vit.state_dict(), reference.state_dict()
    assert got.keys() == want.keys()
    for k in want:
        torch.testing.assert_close(got[k], want[k], msg=k)


def test_dino_training_checkpoint_uses_teacher(tmp_path):
    teacher, student = tiny_vit(seed=1), tiny_vit(seed=2)
    ckpt = {
        "student": {f"module.backbone.{k}": v for k, v in student.state_dict().items()}
        | {"module.head.mlp.0.weight": torch.zeros(8, 384), "module.head.last_layer.weight_g": torch.ones(10, 1)},
        "teacher": {f"backbone.{k}": v for k, v in teacher.state_dict().items()} | {"head.mlp.0.weight": torch.zeros(8, 384)},
        "optimizer": {},
        "epoch": 100,
        "args": argparse.Namespace(arch="vit_small", patch_size=16),
    }
    torch.save(ckpt, tmp_path / "checkpoint.pth")
    backbone, source = build_backbone(model_cfg(f"model.weights={tmp_path / 'checkpoint.pth'}"))
    assert source == "checkpoint.pth"
    assert_same(backbone, teacher)


def test_dino_release_and_safetensors(tmp_path):
    ref = tiny_vit(seed=3)
    torch.save(ref.state_dict(), tmp_path / "dino_deitsmall16_pretrain.pth")
    assert_same(build_backbone(model_cfg(f"model.weights={tmp_path / 'dino_deitsmall16_pretrain.pth'}"))[0], ref)
    save_file({k: v.contiguous() for k, v in ref.state_dict().items()}, tmp_path / "w.safetensors")
    assert_same(build_backbone(model_cfg(f"model.weights={tmp_path / 'w.safetensors'}"))[0], ref)


def test_dinov2_hub_layout_is_converted(tmp_path):
    ref = tiny_vit("vit_small_patch14_dinov2", seed=4)
    state = dict(ref.state_dict()) | {"mask_token": torch.zeros(1, 384)}
    torch.save(state, tmp_path / "dinov2_vits14_pretrain.pth")
    cfg = load_config(None, ["model.backbone=vit_small_patch14_dinov2", "model.depth=2", f"model.weights={tmp_path / 'dinov2_vits14_pretrain.pth'}"]).model
    assert_same(build_backbone(cfg)[0], ref)


def test_timm_tag_through_hub_cache(tmp_path, monkeypatch):
    import huggingface_hub.constants as hub_constants

    ref = tiny_vit(seed=5)
    snapshot = tmp_path / "hub" / "models--timm--vit_small_patch16_224.dino" / "snapshots" / "0123abc"
    snapshot.mkdir(parents=True)
    save_file({k: v.contiguous() for k, v in ref.state_dict().items()}, snapshot / "model.safetensors")
    (snapshot.parents[1] / "refs").mkdir()
    (snapshot.parents[1] / "refs" / "main").write_text("0123abc")
    monkeypatch.setattr(hub_constants, "HF_HUB_CACHE", str(tmp_path / "hub"))
    cfg = load_config(None, ["model.backbone=vit_small_patch16_224.dino", "model.depth=2", "model.weights=timm"]).model
    backbone, source = build_backbone(cfg)
    assert source == "timm:dino"
    assert_same(backbone, ref)


def test_missing_weights_random_init_is_loud(capsys):
    backbone, source = build_backbone(model_cfg("model.weights=auto"))
    assert source == "random init"
    assert "RANDOMLY INITIALISED" in capsys.readouterr().err
    with pytest.raises(DataError, match="model.weights=timm: no pretrained weights for 'vit_small_patch16_224'"):
        build_backbone(model_cfg("model.weights=timm"))


def test_missing_and_unexpected_keys_are_reported(tmp_path, caplog):
    state = dict(tiny_vit().state_dict())
    state.pop("blocks.1.mlp.fc2.bias")
    state["extra.weight"] = torch.zeros(2)
    torch.save(state, tmp_path / "partial.pth")
    build_backbone(model_cfg(f"model.weights={tmp_path / 'partial.pth'}"))
    assert "1 missing keys left at init: blocks.1.mlp.fc2.bias" in caplog.text
    assert "1 unexpected keys ignored: extra.weight" in caplog.text


def test_wrong_architecture_and_bad_files(tmp_path):
    torch.save(tiny_vit("vit_tiny_patch16_224").state_dict(), tmp_path / "tiny.pth")
    with pytest.raises(DataError, match=r"shape of '.*' is \(.*192.*\), the model expects"):
        build_backbone(model_cfg(f"model.weights={tmp_path / 'tiny.pth'}"))
    torch.save({"unrelated": torch.zeros(3)}, tmp_path / "other.pth")
    with pytest.raises(DataError, match="does not fit the backbone"):
        build_backbone(model_cfg(f"model.weights={tmp_path / 'other.pth'}"))
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="cannot read checkpoint .*junk.pth"):
        build_backbone(model_cfg(f"model.weights={tmp_path / 'junk.pth'}"))
    with pytest.raises(DataError, match="checkpoint file not found"):
        build_backbone(model_cfg(f"model.weights={tmp_path / 'absent.pth'}"))


class _Payload:
    def __reduce__(self):
        return (print, ("pwned",))


def test_pickled_code_is_refused(tmp_path, capsys):
    torch.save({"teacher": {}, "evil": _Payload()}, tmp_path / "evil.pth")
    with pytest.raises(DataError, match="cannot read checkpoint"):
        build_backbone(model_cfg(f"model.weights={tmp_path / 'evil.pth'}"))
    assert "pwned" not in capsys.readouterr().out
