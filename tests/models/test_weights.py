"""Checkpoint layouts the real releases use, written by the tests themselves."""

import argparse
import re

import pytest
import timm
import torch
from safetensors.torch import save_file

from adapt.commands.build import build_backbone
from adapt.config import load_config
from adapt.errors import ConfigError, DataError
from adapt.models.aliases import DINO_URL, DINOV2_URL, DORA_URL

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


def test_timm_tag_through_hub_cache(dino_in_hub_cache):
    cfg = load_config(None, ["model.backbone=vit_small_patch16_224.dino", "model.depth=2", "model.weights=timm"]).model
    backbone, source = build_backbone(cfg)
    assert source == "timm:dino"
    got = backbone.vit.state_dict()
    assert got.keys() == dino_in_hub_cache.keys()
    for k, v in dino_in_hub_cache.items():
        torch.testing.assert_close(got[k], v, msg=k)


def test_random_init_only_when_asked_and_loud(capsys):
    backbone, source = build_backbone(model_cfg("model.weights=none"))
    assert source == "random init"
    assert "RANDOMLY INITIALISED" in capsys.readouterr().err


@pytest.mark.parametrize("weights", ["auto", "timm"])
@pytest.mark.parametrize(
    ("backbone", "url"),
    [
        ("vit_small_patch16_224.dino", DINO_URL),
        ("dino_vits16", DINO_URL),
        ("dinov2_vits14", DINOV2_URL),
        ("vit_small_patch16_224", None),
    ],
)
def test_missing_hub_weights_are_an_error_saying_where_to_get_them(hub_cache, capsys, backbone, url, weights):
    with pytest.raises(DataError) as e:
        build_backbone(load_config(None, [f"model.backbone={backbone}", "model.depth=2", f"model.weights={weights}"]).model)
    message = str(e.value)
    assert "\n" not in message and f"model.weights={weights}: no pretrained weights for '{backbone}'" in message
    assert "HF_HUB_OFFLINE is set" in message and "model.weights=none" in message
    assert (url in message) if url else "download" not in message
    # DINO ViT-S/16 (the dino start) also names the generic start made here, which needs no hub
    generic = "or start from the generic ViT-S/16 made here: model.backbone=vit_small_patch16_224 model.weights="
    assert (generic in message and message.endswith("experiments/pretrain/generic_vits16.safetensors")) == (url == DINO_URL)
    assert "RANDOMLY" not in capsys.readouterr().err


def test_dora_is_not_on_the_hub_and_its_missing_file_names_the_release(tmp_path):
    with pytest.raises(DataError, match=re.escape(f"DoRA ViT-S/16 is not on the timm hub; download DoRA ViT-S/16 from {DORA_URL}")):
        build_backbone(model_cfg("model.backbone=dora_vits16"))
    missing = tmp_path / "dora_vits16_wt_venice.pth"
    with pytest.raises(DataError, match=re.escape(f"checkpoint file not found: {missing}; download DoRA ViT-S/16 from {DORA_URL}")):
        build_backbone(model_cfg(f"model.weights={missing}"))
    with pytest.raises(DataError, match=re.escape(f"not found: {tmp_path / 'mine.pth'}; point model.weights at a local checkpoint")):
        build_backbone(model_cfg(f"model.weights={tmp_path / 'mine.pth'}"))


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


# --------------------------------------------------------------------------- the DINO head

IN, HIDDEN, BOTTLENECK, OUT = 384, 32, 8, 50


def dino_head_tensors(seed, parametrized=False, prefix="head."):
    """A DINO head as DINO/DoRA save it: Linear/GELU MLP at mlp.0/2/4, then a weight-normed
    last layer with old-style weight_g (trained magnitudes, not 1) and weight_v."""
    g = torch.Generator().manual_seed(seed)
    dims = [IN, HIDDEN, HIDDEN, BOTTLENECK]
    state = {}
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        state[f"{prefix}mlp.{2 * i}.weight"] = torch.randn(b, a, generator=g) * 0.1
        state[f"{prefix}mlp.{2 * i}.bias"] = torch.randn(b, generator=g) * 0.1
    names = ("parametrizations.weight.original0", "parametrizations.weight.original1") if parametrized else ("weight_g", "weight_v")
    state[f"{prefix}last_layer.{names[0]}"] = torch.rand(OUT, 1, generator=g) + 0.5
    state[f"{prefix}last_layer.{names[1]}"] = torch.randn(OUT, BOTTLENECK, generator=g)
    return state


def naive_head(state, x, prefix="head."):
    """GELU MLP from the saved tensors, L2 normalisation, then W = g * v / ||v|| per row."""
    for i in (0, 2, 4):
        x = x @ state[f"{prefix}mlp.{i}.weight"].T + state[f"{prefix}mlp.{i}.bias"]
        if i < 4:
            x = torch.nn.functional.gelu(x)
    x = x / x.norm(dim=-1, keepdim=True)
    g = state.get(f"{prefix}last_layer.weight_g", state.get(f"{prefix}last_layer.parametrizations.weight.original0"))
    v = state.get(f"{prefix}last_layer.weight_v", state.get(f"{prefix}last_layer.parametrizations.weight.original1"))
    w = torch.stack([g[k, 0] * v[k] / v[k].norm() for k in range(v.shape[0])])
    return x @ w.T


def training_checkpoint(tmp_path, norm_last_layer=False, parametrized=False, args=True, center=None):
    teacher, student = tiny_vit(seed=1), tiny_vit(seed=2)
    teacher_head, student_head = dino_head_tensors(11, parametrized), dino_head_tensors(12, parametrized)
    ckpt = {
        "student": {f"module.backbone.{k}": v for k, v in student.state_dict().items()} | {f"module.{k}": v for k, v in student_head.items()},
        "teacher": {f"module.backbone.{k}": v for k, v in teacher.state_dict().items()} | {f"module.{k}": v for k, v in teacher_head.items()},
        "optimizer": {},
        "epoch": 100,
    }
    if center is not None:  # DINO's main_dino.py saves its DINOLoss state, whose buffer is the centre
        ckpt["dino_loss"] = {"center": center}
    if args:
        ckpt["args"] = argparse.Namespace(arch="vit_small", patch_size=16, norm_last_layer=norm_last_layer, out_dim=OUT, drop_path_rate=0.1)
    path = tmp_path / "checkpoint.pth"
    torch.save(ckpt, path)
    return path, teacher, teacher_head


def dino_head(path, *extra):
    from adapt.commands.build import build_dino_head

    cfg = load_config(None, [*TINY, f"model.weights={path}", *extra])
    return build_dino_head(cfg.dino, cfg.model, 384)


@pytest.mark.parametrize("parametrized", [False, True])
def test_dino_head_from_training_checkpoint_reproduces_its_outputs(tmp_path, parametrized):
    path, teacher, saved = training_checkpoint(tmp_path, norm_last_layer=False, parametrized=parametrized)
    assert_same(build_backbone(model_cfg(f"model.weights={path}"))[0], teacher)
    head = dino_head(path)
    x = torch.randn(5, IN)
    # the teacher's head (not the student's), widths and layers read off the checkpoint
    torch.testing.assert_close(head(x), naive_head(saved, x), rtol=1e-5, atol=1e-6)
    assert head.out_dim == OUT and len([m for m in head.mlp if isinstance(m, torch.nn.Linear)]) == 3
    # norm_last_layer=auto follows the checkpoint's args: trained magnitudes stay trainable
    assert head.last_layer.parametrizations.weight.original0.requires_grad


def test_dino_head_keeps_the_loss_centre_of_its_checkpoint(tmp_path):
    center = torch.randn(1, OUT, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    path, _, _ = training_checkpoint(tmp_path, center=center)
    head = dino_head(path)
    torch.testing.assert_close(head.start_center, center.float(), rtol=0, atol=0)
    assert "start_center" not in head.state_dict()  # run checkpoints and model.pt keep their keys
    # a new head has nothing to do with that centre; a checkpoint without one starts at zero
    assert torch.equal(dino_head(path, "dino.head_init=fresh", "dino.out_dim=64", "dino.hidden=16", "dino.bottleneck=4").start_center, torch.zeros(1, 64))
    path, _, _ = training_checkpoint(tmp_path)
    assert torch.equal(dino_head(path).start_center, torch.zeros(1, OUT))
    # DINO's (1, K) or a flat (K,) centre; another width or a NaN is the file's fault
    path, _, _ = training_checkpoint(tmp_path, center=center[0])
    torch.testing.assert_close(dino_head(path).start_center, center.float())
    for bad, message in (
        (torch.zeros(1, OUT + 1), rf"its dino_loss centre has shape \(1, {OUT + 1}\), but its DINO head has {OUT} outputs"),
        (torch.full((1, OUT), float("nan")), "its dino_loss centre holds non-finite values"),
    ):
        path, _, _ = training_checkpoint(tmp_path, center=bad)
        with pytest.raises(DataError, match=rf"model.weights: .*checkpoint.pth: {message}"):
            dino_head(path)


def test_norm_last_layer_auto_follows_args_then_magnitudes(tmp_path):
    g = "last_layer.parametrizations.weight.original0"
    path, _, _ = training_checkpoint(tmp_path, norm_last_layer=True)
    assert not dict(dino_head(path).named_parameters())[g].requires_grad
    assert dict(dino_head(path, "dino.norm_last_layer=false").named_parameters())[g].requires_grad
    # no args: magnitudes that left 1 were trained, so the last layer was not normalised
    path, _, _ = training_checkpoint(tmp_path, args=False)
    assert dict(dino_head(path).named_parameters())[g].requires_grad
    # a backbone-only file: a new head, normalised as DINO's default
    torch.save(tiny_vit().state_dict(), tmp_path / "release.pth")
    fresh = dino_head(tmp_path / "release.pth")
    assert fresh.out_dim == 65536 and not dict(fresh.named_parameters())[g].requires_grad
    with pytest.raises(ConfigError, match=r"dino.head_init=checkpoint: model.weights=.*release.pth holds no DINO head"):
        dino_head(tmp_path / "release.pth", "dino.head_init=checkpoint")
    with pytest.raises(ConfigError, match="dino.norm_last_layer: expected one of auto | True | False, got 1"):
        load_config(None, ["dino.norm_last_layer=1"])


def test_dino_head_widths_follow_the_checkpoint_unless_set(tmp_path):
    path, _, _ = training_checkpoint(tmp_path)
    assert dino_head(path, f"dino.out_dim={OUT}", f"dino.bottleneck={BOTTLENECK}").out_dim == OUT
    with pytest.raises(
        ConfigError,
        match=rf"dino.out_dim=4096, but the DINO head in .*checkpoint.pth has out_dim {OUT} \(out_dim {OUT}, hidden {HIDDEN}, bottleneck {BOTTLENECK}\)",
    ):
        dino_head(path, "dino.out_dim=4096")
    fresh = dino_head(path, "dino.out_dim=64", "dino.hidden=16", "dino.bottleneck=4", "dino.head_init=fresh")
    assert fresh.out_dim == 64 and torch.equal(fresh.last_layer.parametrizations.weight.original0.detach(), torch.ones(64, 1))


def test_dinov2_dino_head_and_timm_classifier(tmp_path):
    state = {f"backbone.{k}": v for k, v in tiny_vit().state_dict().items()} | dino_head_tensors(3, prefix="dino_head.")
    state |= {k.replace("dino_head.", "ibot_head."): v for k, v in dino_head_tensors(4, prefix="dino_head.").items()}
    torch.save({"teacher": state}, tmp_path / "dinov2.pth")
    x = torch.randn(2, IN)
    torch.testing.assert_close(dino_head(tmp_path / "dinov2.pth")(x), naive_head(dino_head_tensors(3), x), rtol=1e-5, atol=1e-6)
    # a classifier's head.weight is not a DINO head: a new one, no error
    torch.save(tiny_vit().state_dict() | {"head.weight": torch.zeros(10, 384), "head.bias": torch.zeros(10)}, tmp_path / "cls.pth")
    assert dino_head(tmp_path / "cls.pth").out_dim == 65536


def test_batch_norm_heads_are_refused(tmp_path):
    state = dino_head_tensors(5) | {"head.mlp.1.running_mean": torch.zeros(HIDDEN)}
    torch.save({"teacher": {f"backbone.{k}": v for k, v in tiny_vit().state_dict().items()} | state}, tmp_path / "bn.pth")
    with pytest.raises(DataError, match="batch norm"):
        dino_head(tmp_path / "bn.pth")


def test_exported_backbone_loads_as_model_weights_up_to_fp16(tmp_path):
    import hashlib

    from adapt.models.weights import save_backbone

    ref = tiny_vit(seed=5)
    path = tmp_path / "generic.safetensors"
    sha = save_backbone(ref, path, {"config_sha1": "abc"})
    assert sha == hashlib.sha256(path.read_bytes()).hexdigest()
    params = sum(v.numel() for v in ref.state_dict().values())
    assert params * 2 < path.stat().st_size < params * 2 + 64_000  # fp16 tensors and a small header
    backbone, source = build_backbone(model_cfg(f"model.weights={path}"))
    assert source == "generic.safetensors"
    rounded = tiny_vit(seed=5)
    rounded.load_state_dict({k: v.half().float() for k, v in ref.state_dict().items()})
    x = torch.randn(2, 3, 48, 64, generator=torch.Generator().manual_seed(0))
    backbone.eval(), ref.eval(), rounded.eval()
    with torch.no_grad():
        got, exact, want = backbone(x)[0], ref.forward_features(x)[:, 0], rounded.forward_features(x)[:, 0]
    torch.testing.assert_close(got, want, atol=0, rtol=0)  # the same network as the weights rounded to fp16
    torch.testing.assert_close(got, exact, atol=0.05, rtol=0.01)
