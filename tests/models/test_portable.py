"""An adapted model.pt rebuilds its network from what it holds, for every head."""

import pytest
import torch

from adapt.commands.build import build_model, model_spec
from adapt.commands.loading import load
from adapt.config import load_config, to_yaml
from adapt.errors import DataError
from adapt.models.portable import FORMAT, read_model_file, rebuild, save_model
from tests.conftest import TINY_MODEL

HEADS = ["gem", "cls", "mean", "salad", "crisalad", "netvlad", "vlad"]


def tiny(head: str, *extra: str):
    cfg = load_config(
        None, [*TINY_MODEL, f"head.name={head}", "head.salad.clusters=4", "head.crisalad.clusters=4", "head.netvlad.clusters=4", "head.vlad.clusters=4", *extra]
    )
    torch.manual_seed(0)
    model, source = build_model(cfg)
    if head == "vlad":
        model.head.set_vocabulary(torch.randn(4, 384))
    return cfg, model.eval(), source


@pytest.mark.parametrize("head", HEADS)
def test_rebuilt_model_gives_the_same_descriptors(tmp_path, capsys, head):
    cfg, model, source = tiny(head)
    save_model(tmp_path / "model.pt", model, model_spec(cfg, source))
    capsys.readouterr()
    spec, state = read_model_file(tmp_path / "model.pt")
    assert spec["backbone"]["name"] == "vit_small_patch16_224" and spec["backbone"]["kwargs"]["depth"] == 2
    assert spec["head"]["name"] == head and spec["preprocess"]["size"] == [32, 32] and spec["started_from"] == "random init"
    again = rebuild(spec, state, tmp_path / "model.pt")
    images = torch.randn(3, 3, 32, 48)
    with torch.no_grad():
        torch.testing.assert_close(again(images), model(images))
    assert again.fingerprint() == model.fingerprint() and not again.training
    assert "RANDOMLY" not in capsys.readouterr().err


def test_loading_reads_no_backbone_checkpoint(tmp_path, monkeypatch, capsys):
    """The checkpoint the backbone started from is gone and the builder is off limits."""
    import adapt.commands.build.model

    ckpt = tmp_path / "start.pth"
    torch.manual_seed(3)
    cfg = load_config(None, [*TINY_MODEL, f"model.weights={ckpt}"])
    torch.save(build_model(load_config(None, TINY_MODEL))[0].backbone.vit.state_dict(), ckpt)
    model, source = build_model(cfg)
    save_model(tmp_path / "model.pt", model, model_spec(cfg, source))
    ckpt.unlink()
    capsys.readouterr()
    monkeypatch.setattr(adapt.commands.build.model, "build_backbone", lambda *a, **k: pytest.fail("the backbone was built from its config"))
    loaded = load(tmp_path / "model.pt")
    assert loaded.fingerprint() == model.fingerprint() and loaded.info["spec"]["started_from"] == "start.pth"
    assert capsys.readouterr().err == ""


def test_an_old_bare_state_dict_loads_through_its_config(tmp_path, capsys):
    cfg, model, _ = tiny("salad")
    run = tmp_path / "run"
    run.mkdir()
    torch.save(model.state_dict(), run / "model.pt")
    with pytest.raises(DataError, match=r"an old model.pt without its architecture and no config.yaml beside it; re-export it"):
        load(run / "model.pt")
    (run / "config.yaml").write_text(to_yaml(cfg))
    capsys.readouterr()
    assert load(run).fingerprint() == model.fingerprint()
    assert "RANDOMLY" not in capsys.readouterr().err


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ({"format": "adapt.model/99", "spec": {}, "state_dict": {}}, "model format 'adapt.model/99' is not"),
        ({"format": FORMAT, "spec": {"backbone": {"name": "vit_small_patch16_224", "kwargs": {"depth": 2}}}, "state_dict": {}}, "cannot rebuild its model"),
        (
            {"format": FORMAT, "spec": {"backbone": {"name": "no_such_vit", "kwargs": {}}, "head": {"name": "gem", "kwargs": {}}}, "state_dict": {}},
            "cannot rebuild its model",
        ),
        ({"weights": [1, 2]}, "neither an adapted model nor a state dict"),
    ],
)
def test_bad_model_files_are_one_line_errors(tmp_path, content, message):
    torch.save(content, tmp_path / "model.pt")
    with pytest.raises(DataError, match=message) as e:
        load(tmp_path / "model.pt")
    assert "\n" not in str(e.value)


def test_weights_that_do_not_fit_the_spec_are_refused(tmp_path):
    cfg, model, source = tiny("gem")
    save_model(tmp_path / "deeper.pt", model, model_spec(load_config(None, [*TINY_MODEL, "model.depth=3"]), source))
    with pytest.raises(DataError, match=r"its weights do not fit its architecture: \d+ missing, 0 unexpected, e.g. backbone.vit.blocks.2.*; re-export it"):
        load(tmp_path / "deeper.pt")
    save_model(tmp_path / "narrower.pt", model, model_spec(load_config(None, [*TINY_MODEL, "model.backbone=vit_tiny_patch16_224"]), source))
    with pytest.raises(DataError, match=r"cannot rebuild its model \(size mismatch for .*\); re-export it"):
        load(tmp_path / "narrower.pt")
