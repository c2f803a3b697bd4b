"""The export runtime's side that needs no OpenVINO or ONNX Runtime: the preprocessing (the
torch eval transform, in numpy), model.json checks, and the one-line error of a missing extra."""

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from adapt.cli import build_parser
from adapt.data.images import load_rgb, to_tensor
from adapt.deploy.runtime import ExportedModel, Preprocessing, read_export
from adapt.deploy.runtimes import RUNTIMES, Runtime, register
from adapt.errors import BadImageError, ConfigError, DataError
from adapt.utils.extras import EXTRAS, MissingExtra, require
from adapt.utils.paths import REPO_ROOT
from tests.conftest import place_image, write_image

META = {
    "adapt_export": 1,
    "format": "onnx",
    "file": "model.onnx",
    "preprocessing": {"size": [48, 64], "crop_ratio": 0.875, "mean": [0.485, 0.456, 0.406], "std": [0.229, 0.224, 0.225]},
    "descriptor": {"dim": 160},
}


@pytest.mark.parametrize("size", [(32, 32), (48, 64), (64, 48), (224, 224)])
@pytest.mark.parametrize("crop_ratio", [1.0, 0.875, 0.5])
@pytest.mark.parametrize("frame", [(40, 48), (270, 480), (97, 31)])
def test_preprocessing_is_the_torch_eval_transform(tmp_path, size, crop_ratio, frame):
    """Bit for bit: from a JPEG file (draft decoding), and from a decoded image in memory
    (a PNG, which decodes the same either way; greyscale is taken as RGB)."""
    pixels = np.asarray(Image.fromarray(place_image(3, seed=2)).resize(frame[::-1]))
    pre = Preprocessing(size, crop_ratio, tuple(META["preprocessing"]["mean"]), tuple(META["preprocessing"]["std"]))
    jpeg = write_image(tmp_path / "f.jpg", pixels)
    x = pre(jpeg)
    assert x.dtype == np.float32 and x.shape == (3, *size)
    np.testing.assert_array_equal(x, to_tensor(load_rgb(jpeg, size, crop_ratio)).numpy())
    png = write_image(tmp_path / "f.png", pixels)
    grey = write_image(tmp_path / "g.png", pixels[..., 0])
    for path in (png, grey):
        with Image.open(path) as im:
            np.testing.assert_array_equal(pre(im), to_tensor(load_rgb(path, size, crop_ratio)).numpy())


def test_an_unreadable_file_names_itself(tmp_path):
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"not a jpeg")
    with pytest.raises(BadImageError, match="bad.jpg"):
        Preprocessing((32, 32), 1.0, (0, 0, 0), (1, 1, 1))(bad)


def write_meta(folder, **changes):
    folder.mkdir(parents=True, exist_ok=True)
    meta = {**META, **changes}
    (folder / "model.json").write_text(json.dumps(meta))
    return folder


def test_read_export_accepts_a_complete_model_json(tmp_path):
    assert read_export(write_meta(tmp_path / "e"))["descriptor"]["dim"] == 160


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"adapt_export": 2}, "adapt_export 2 is not an export layout"),
        ({"adapt_export": "1"}, "adapt_export '1'"),
        ({"format": "tensorrt"}, f"format 'tensorrt'; valid: {', '.join(sorted(RUNTIMES))}"),
        ({"file": "../model.onnx"}, "incomplete or malformed"),
        ({"file": "/etc/passwd"}, "incomplete or malformed"),
        ({"descriptor": {}}, "incomplete or malformed \\(KeyError"),
        ({"preprocessing": {**META["preprocessing"], "size": [48]}}, "incomplete or malformed"),
        ({"preprocessing": {**META["preprocessing"], "mean": [0.5]}}, "3 channels"),
        ({"preprocessing": {**META["preprocessing"], "crop_ratio": "x"}}, "incomplete or malformed \\(ValueError"),
    ],
)
def test_read_export_refuses_a_bad_model_json(tmp_path, changes, message):
    with pytest.raises(DataError, match=message):
        read_export(write_meta(tmp_path / "e", **changes))


def test_a_folder_without_model_json_is_not_an_export(tmp_path):
    with pytest.raises(DataError, match="not an adapt export \\(no model.json\\); write one with `adapt export"):
        ExportedModel(tmp_path)


def test_a_missing_model_file_is_named(tmp_path):
    with pytest.raises(DataError, match="model.json names model.onnx, which is missing"):
        ExportedModel(write_meta(tmp_path / "e"))


def test_an_unknown_precision_lists_the_valid_ones(tmp_path):
    with pytest.raises(ConfigError, match="precision 'fp16'; valid: default, f32"):
        ExportedModel(write_meta(tmp_path / "e"), precision="fp16")


@pytest.mark.parametrize("module", ["openvino", "onnxruntime", "onnx", "onnxscript"])
def test_a_missing_package_says_which_extra_installs_it(monkeypatch, module):
    monkeypatch.setitem(sys.modules, module, None)  # import then raises ImportError
    with pytest.raises(MissingExtra, match=f"adapt export needs {module} .*: pip install .*\\[deploy\\]'$") as e:
        require(module, "adapt export", "deploy")
    assert "\n" not in str(e.value)


def test_the_runtime_imports_no_torch():
    """A robot runs an export with numpy, PIL and a runtime: importing the runtime (and the
    CLI's export command) must not pull PyTorch in."""
    code = "import sys, adapt.deploy.runtime, adapt.cli; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("name", sorted(RUNTIMES))
def test_every_runtime_names_its_file_and_its_packages_extra_and_the_cli_offers_it(name):
    runtime = RUNTIMES[name]
    assert runtime.name == name and runtime.title and runtime.file
    assert set(runtime.requires) <= set(EXTRAS[runtime.extra]), f"{name}: its packages are not all in [{runtime.extra}]"
    assert build_parser().parse_args(["export", "run", "--format", name]).format == name


def test_registering_a_runtime_twice_or_no_runtime_fails():
    with pytest.raises(ValueError, match="registered twice"):
        register("onnx")(type("Other", (Runtime,), {}))
    with pytest.raises(TypeError, match="no Runtime"):
        register("plain")(type("Plain", (), {}))
    assert RUNTIMES["onnx"].name == "onnx" and "plain" not in RUNTIMES
