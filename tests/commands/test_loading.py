"""adapt.load: what it accepts, and descriptors equal to those evaluation computes."""

import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

import adapt
from adapt.commands.build import build_model, model_spec
from adapt.config import load_config, to_yaml
from adapt.data.images import load_rgb, to_tensor
from adapt.errors import DataError
from adapt.evaluation.extract import ExtractOptions, extract_descriptors
from adapt.models.portable import save_model
from adapt.utils.device import native_bf16
from adapt.utils.paths import REPO_ROOT
from tests.conftest import TINY_MODEL, place_image, write_image

REPO = REPO_ROOT


@pytest.fixture
def saved(tmp_path):
    """A tiny SALAD model saved as a run dir would hold it, and the VPRModel it came from."""
    cfg = load_config(None, [*TINY_MODEL, "head.name=salad", "head.salad.clusters=4", "data.image_size=[32,48]", "data.crop_ratio=0.875"])
    torch.manual_seed(0)
    model, source = build_model(cfg)
    run = tmp_path / "run"
    run.mkdir()
    save_model(run / "model.pt", model, model_spec(cfg, source))
    (run / "config.yaml").write_text(to_yaml(cfg))
    return run, model.eval()


@pytest.fixture
def files(tmp_path):
    """Frames of several shapes and formats (JPEG goes through draft decoding)."""
    shapes = [(40, 48), (54, 96), (90, 60), (33, 33)]
    return [write_image(tmp_path / "frames" / f"{i}.{'jpg' if i % 2 else 'png'}", place_image(i, size=s)) for i, s in enumerate(shapes)]


def test_import_is_cheap_and_names_the_api():
    code = "import sys, adapt; assert 'torch' not in sys.modules, 'torch imported'; assert callable(adapt.load) and callable(adapt.Localizer); print('ok')"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, env={"PYTHONPATH": str(REPO), "PATH": ""})
    assert out.stdout.strip() == "ok", out.stderr
    assert {"load", "Localizer"} <= set(dir(adapt))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        adapt.nope  # noqa: B018


def test_every_way_of_naming_a_model(saved, tmp_path):
    run, model = saved
    route = tmp_path / "routes" / "campus"
    (route / "model").mkdir(parents=True)
    (route / "traversals").mkdir()
    (route / "model" / "model.pt").write_bytes((run / "model.pt").read_bytes())
    for path in (run, run / "model.pt", str(run / "model.pt"), route):
        loaded = adapt.load(path)
        assert isinstance(loaded, torch.nn.Module) and not loaded.training
        assert loaded.fingerprint() == model.fingerprint() and len(loaded.checkpoint_sha1) == 40
    with pytest.raises(DataError, match="does not exist"):
        adapt.load(tmp_path / "nowhere")
    (tmp_path / "routes" / "empty" / "traversals").mkdir(parents=True)
    with pytest.raises(DataError, match="route .*empty has no adapted model yet; run `adapt route adapt empty --root"):
        adapt.load(tmp_path / "routes" / "empty")
    with pytest.raises(DataError, match="holds no model.pt"):
        adapt.load(tmp_path / "routes")
    with pytest.raises(DataError, match="precision must be one of auto, bf16, fp32, fp16"):
        adapt.load(run, precision="int8")


def test_describe_equals_evaluation_extraction(saved, files):
    run, model = saved
    loaded = adapt.load(run)
    want, ok = extract_descriptors(model, files, ExtractOptions(size=(32, 48), crop_ratio=0.875))
    assert ok.all()
    got = loaded.describe(files)
    assert got.dtype == np.float32 and got.shape == want.shape == (len(files), loaded.head.out_dim())
    np.testing.assert_allclose(got, want, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-6)
    # one path, paths as strings, small batches, and a stacked tensor of transformed images
    np.testing.assert_allclose(loaded.describe(files[1]), want[1:2], atol=1e-6)
    np.testing.assert_allclose(loaded.describe([str(f) for f in files], batch_size=3), want, atol=1e-6)
    np.testing.assert_allclose(loaded.describe(torch.stack([loaded.transform(f) for f in files])), want, atol=1e-6)
    assert loaded.describe([]).shape == (0, want.shape[1])


def test_pil_images_and_arrays_match_their_lossless_files(saved, files):
    loaded = adapt.load(saved[0])
    pngs = [f for f in files if f.suffix == ".png"]
    want = loaded.describe(pngs)
    images = [Image.open(f) for f in pngs]
    np.testing.assert_allclose(loaded.describe(images), want, atol=1e-6)
    np.testing.assert_allclose(loaded.describe([np.asarray(im.convert("RGB")) for im in images]), want, atol=1e-6)
    grey = np.asarray(images[0].convert("L"))
    np.testing.assert_allclose(loaded.describe(grey), loaded.describe(images[0].convert("L")), atol=1e-6)


def test_transform_is_the_evaluation_transform(saved, files):
    loaded = adapt.load(saved[0])
    for f in files:
        x = loaded.transform(f)
        assert x.shape == (3, 32, 48) and x.dtype == torch.float32
        torch.testing.assert_close(x, to_tensor(load_rgb(f, (32, 48), 0.875)))
    for bad in (np.zeros((4, 4, 3), np.float32), np.zeros((4, 4, 2), np.uint8), 3, None):
        with pytest.raises(DataError):
            loaded.transform(bad)
    with pytest.raises(DataError, match=r"a \(N, 3, H, W\) batch"):
        loaded.describe(torch.zeros(3, 32, 48))


def test_precision_is_configurable_and_weights_changes_are_seen(saved, files):
    run, _ = saved
    bf16, fp32 = adapt.load(run, precision="bf16"), adapt.load(run, precision="fp32")
    assert bf16.precision == "bf16" and fp32.precision == "fp32"
    # the run's eval.precision=auto, resolved for the device it loads on
    assert adapt.load(run).precision == ("bf16" if native_bf16(torch.device("cpu")) else "fp32")
    a, b = bf16.describe(files), fp32.describe(files)
    assert 0 < np.abs(a - b).max() < 0.05
    with torch.no_grad():
        fp32.backbone.vit.blocks[0].mlp.fc1.weight.mul_(2)
    assert np.abs(fp32.describe(files) - b).max() > 1e-4


def test_run_network_is_the_model_pt_or_the_off_the_shelf_model(saved, tmp_path, caplog):
    from adapt.commands.loading import off_the_shelf, run_network

    run, model = saved
    cfg = load_config(run / "config.yaml")
    trained = run_network(run, cfg, "whatever")
    assert all(torch.equal(a, b) for a, b in zip(trained.head.state_dict().values(), model.head.state_dict().values()))
    bare = tmp_path / "eval_run"  # an `adapt eval` run: no model.pt, rebuilt from its config
    bare.mkdir()
    rebuilt = run_network(bare, cfg, "random init")
    assert "evaluated with weights" not in caplog.text
    again = off_the_shelf(cfg)
    assert all(torch.equal(a, b) for a, b in zip(rebuilt.state_dict().values(), again.state_dict().values()))
    run_network(bare, cfg, "timm:vit_small")
    assert "evaluated with weights 'timm:vit_small' but they rebuild as 'random init'" in caplog.text
