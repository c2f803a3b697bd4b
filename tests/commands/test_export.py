"""``adapt export``: each format against the torch model on real frames (Gardens Point from
../shared/data, else a synthetic route), model.json, and the rules of writing an export."""

import json
import os
import shutil
import sys

import numpy as np
import pytest
import torch

import adapt
from adapt.cli import main
from adapt.commands import export as export_mod
from adapt.commands.build import build_model, build_route, model_spec, select_traversals
from adapt.commands.export import MIN_COSINE, export_model
from adapt.config import load_config, to_yaml
from adapt.deploy.runtime import ExportedModel, read_export
from adapt.deploy.runtimes import RUNTIMES, Runtime, register
from adapt.errors import ConfigError, DataError
from adapt.evaluation.extract import ExtractOptions, extract_descriptors
from adapt.evaluation.recall import recall_at_k
from adapt.evaluation.search import build_index, search
from adapt.models.portable import save_model
from adapt.routes.adaptation import export_source as load_source
from adapt.utils.extras import MissingExtra
from adapt.utils.io import sha1_file
from adapt.utils.paths import REPO_ROOT, shared_data
from tests.conftest import write_generic_traversal
from tests.routes.test_localizer import make_route

for module in ("openvino", "onnxruntime", "onnx", "onnxscript"):
    pytest.importorskip(module, reason=f"{module} is in the [deploy] extra: pip install 'adapt-vpr[deploy]'")

# a 2-block ViT-S with a small SALAD head (the Sinkhorn graph is the hardest to convert), at a
# non-square size with a centre crop, so height/width order and the crop are both exercised
MODEL = [
    "model.backbone=vit_small_patch16_224",
    "model.depth=2",
    "model.weights=none",
    "data.image_size=[48,64]",
    "data.crop_ratio=0.875",
    "head.name=salad",
    "head.salad.clusters=8",
    "head.salad.cluster_dim=16",
    "head.salad.token_dim=32",
    "head.salad.hidden=64",
]
# every registered runtime: an export runtime added as one file is exported and checked here too
FORMATS = tuple(sorted(RUNTIMES))
KS = (1, 5, 10)


def write_run(folder, seed: int, overrides=MODEL):
    """A run dir as fit leaves it: config.yaml and model.pt (weights drawn from ``seed``)."""
    cfg = load_config(None, [*overrides, f"seed={seed}"])
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(to_yaml(cfg))
    model, source = build_model(cfg)
    save_model(folder / "model.pt", model, model_spec(cfg, source))
    return folder


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return write_run(tmp_path_factory.mktemp("runs") / "tiny", seed=3)


@pytest.fixture(scope="module")
def exports(run_dir):
    """One export per format into the run's default folders, each written once."""
    source = load_source(str(run_dir))
    out = {}
    for fmt in FORMATS:
        folder, written = export_model(source, fmt)
        assert written and folder == run_dir / "export" / fmt
        out[fmt] = folder
    return out


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """(name, config, database, query, positives): day_right against day_left of Gardens Point,
    else a synthetic route's night against its day."""
    root = shared_data("gardens_point_walking")
    if root is not None:
        cfg = load_config(
            REPO_ROOT / "configs/datasets/gardens_point.yaml",
            [f"data.root={root}", "data.queries=day_right", "data.database=day_left", "eval.split=all", *MODEL],
        )
    else:
        root = tmp_path_factory.mktemp("route")
        for seed, name in enumerate(["day", "night"]):
            write_generic_traversal(root / name, 40, seed, spacing=10.0)
        cfg = load_config(None, [f"data.root={root}", "data.database=day", "data.queries=[night]", "eval.split=all", *MODEL])
    route = build_route(cfg.data)
    db, (q,) = select_traversals(route, cfg.data, "all")
    return cfg, db, q, route.positives(q, db)


def cosines(a, b):
    return np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))


def recalls(db_desc, q_desc, positives):
    _, ranked = search(build_index(db_desc), q_desc, max(KS))
    return recall_at_k(ranked, positives, KS).recalls


@pytest.mark.parametrize("fmt", FORMATS)
def test_export_matches_torch_on_real_frames(exports, run_dir, pair, fmt):
    """Every frame's descriptor to a cosine of 0.9999 at fp32 (OpenVINO's CPU plugin told
    INFERENCE_PRECISION_HINT f32, ONNX Runtime's CPU provider is fp32), and the same Recall@K."""
    cfg, db, q, positives = pair
    model = load_source(str(run_dir)).model
    opts = ExtractOptions(size=cfg.data.image_size, crop_ratio=cfg.data.crop_ratio, precision="fp32", batch_size=32)
    torch_db, torch_q = (extract_descriptors(model, t.frames, opts)[0] for t in (db, q))
    exported = ExportedModel(exports[fmt], precision="f32", threads=1)
    assert exported.precision == "f32"
    got_db, got_q = (exported.describe(t.frames) for t in (db, q))
    assert got_db.dtype == np.float32 and got_db.shape == torch_db.shape
    assert np.allclose(np.linalg.norm(got_q, axis=1), 1, atol=1e-5)  # the L2 normalisation is in the graph
    assert cosines(got_db, torch_db).min() >= 0.9999 and cosines(got_q, torch_q).min() >= 0.9999
    assert recalls(got_db, got_q, positives) == recalls(torch_db, torch_q, positives)


@pytest.mark.parametrize("fmt", FORMATS)
def test_batch_size_is_free_and_skipped_frames_are_flagged(exports, pair, tmp_path, fmt):
    _, db, _, _ = pair
    frames = list(db.frames[:7])
    exported = ExportedModel(exports[fmt], precision="f32", threads=1)
    whole = exported.describe(frames, batch_size=7)
    for batch_size in (1, 3):
        assert cosines(exported.describe(frames, batch_size=batch_size), whole).min() >= 0.9999
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"\xff\xd8 truncated")
    desc, ok = exported.extract([frames[0], bad, frames[1]], skip_bad=True)
    assert ok.tolist() == [True, False, True] and not desc[1].any()
    assert cosines(desc[[0, 2]], whole[:2]).min() >= 0.9999


def test_model_json_describes_the_descriptor_and_its_source(exports, run_dir):
    cfg = load_config(run_dir / "config.yaml")
    for fmt, folder in exports.items():
        meta = read_export(folder)
        assert meta["format"] == fmt and (folder / meta["file"]).is_file()
        assert meta["input"]["shape"] == [None, 3, 48, 64] and meta["output"]["shape"] == [None, 8 * 16 + 32]
        assert meta["descriptor"] == {"dim": 160, "normalisation": "L2, inside the graph", "similarity": "inner product (= cosine)"}
        pre = meta["preprocessing"]
        assert pre["size"] == [48, 64] and pre["crop_ratio"] == 0.875 and pre["mean"] == [0.485, 0.456, 0.406]
        src = meta["source"]
        assert src["kind"] == "run" and src["name"] == "tiny" and src["checkpoint_sha1"] == sha1_file(run_dir / "model.pt")
        assert src["fingerprint"] == load_source(str(run_dir)).model.fingerprint() and src["head"] == "salad"
        assert len(src["config_sha1"]) == 40 and meta["check"]["min_cosine_fp32"] >= 0.9999
        assert {"adapt", "torch", fmt if fmt == "openvino" else "onnx"} <= set(meta["versions"]) and cfg.data.image_size == (48, 64)
    assert isinstance(read_export(exports["onnx"])["versions"]["opset"], int)
    # the OpenVINO weights stay fp32 (save_model would halve them to f16 unless told not to)
    xml = (exports["openvino"] / "model.xml").read_text()
    assert 'element_type="f32"' in xml and 'element_type="f16"' not in xml


def test_the_same_export_again_is_up_to_date(exports, run_dir, capsys):
    before = os.stat(exports["onnx"] / "model.onnx").st_mtime_ns
    assert main(["export", str(run_dir), "--format", "onnx"]) == 0
    assert capsys.readouterr().out.strip() == f"export in {exports['onnx']} is up to date"
    assert os.stat(exports["onnx"] / "model.onnx").st_mtime_ns == before


def test_other_weights_replace_an_export_only_with_overwrite(exports, run_dir, tmp_path, capsys):
    other = write_run(tmp_path / "other", seed=4)
    out = tmp_path / "shared-export"
    shutil.copytree(exports["openvino"], out)
    assert main(["export", str(other), "--format", "openvino", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds an export of other weights or settings (tiny); add --overwrite" in err.strip().splitlines()[-1]
    assert read_export(out)["source"]["name"] == "tiny"
    assert main(["export", str(other), "--format", "openvino", "--out", str(out), "--overwrite"]) == 0
    assert "openvino export of run other in" in capsys.readouterr().out
    assert read_export(out)["source"]["checkpoint_sha1"] == sha1_file(other / "model.pt")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other", "shared-export"]  # no temp folder left


def test_a_failed_conversion_leaves_nothing(run_dir, tmp_path, monkeypatch):
    def broken(program, size, folder):
        (folder / "model.xml").write_text("half")
        raise RuntimeError("converter crashed")

    monkeypatch.setattr(RUNTIMES["openvino"], "convert", staticmethod(broken))
    with pytest.raises(RuntimeError, match="converter crashed"):
        export_model(load_source(str(run_dir)), "openvino", tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_an_export_that_does_not_reproduce_torch_is_refused(exports, run_dir, tmp_path, monkeypatch):
    def other_weights(program, size, folder):  # the files of another model
        for f in ("model.xml", "model.bin"):
            shutil.copy(exports["openvino"] / f, folder / f)
        return {}

    other = write_run(tmp_path / "other", seed=6)
    monkeypatch.setattr(RUNTIMES["openvino"], "convert", staticmethod(other_weights))
    with pytest.raises(DataError, match="does not reproduce the torch model: cosine"):
        export_model(load_source(str(other)), "openvino", tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other"]


@pytest.fixture
def pt2():
    """A toy runtime, registered for one test: all a new runtime is (torch.export's own files, run by torch)."""

    @register("pt2")
    class PT2(Runtime):
        title = "torch.export"
        file = "model.pt2"

        def __init__(self, file, precision, threads):
            self.module = torch.export.load(file).module()
            self.precision = "f32"

        def __call__(self, batch):
            with torch.no_grad():
                return self.module(torch.from_numpy(batch)).numpy()

        @staticmethod
        def convert(program, size, folder):
            torch.export.save(program, folder / PT2.file)
            return {"torch.export": torch.__version__}

    yield PT2
    del RUNTIMES["pt2"]


def test_a_runtime_registered_in_one_class_is_offered_exported_checked_and_loaded(pt2, run_dir, tmp_path, capsys):
    assert main(["export", str(run_dir), "--format", "pt2", "--out", str(tmp_path / "pt2")]) == 0
    assert "pt2 export of run tiny in" in capsys.readouterr().out
    meta = read_export(tmp_path / "pt2")
    assert meta["file"] == "model.pt2" and meta["check"]["min_cosine_fp32"] >= MIN_COSINE and "torch.export" in meta["versions"]
    desc = ExportedModel(tmp_path / "pt2").describe(np.zeros((2, 3, 48, 64), np.float32))
    assert desc.shape == (2, meta["descriptor"]["dim"])


@pytest.mark.parametrize(
    "where, message",
    [
        ("file", "a file, not a folder"),
        ("foreign", "a folder that is not an adapt export; it is never replaced"),
        ("source", "would replace the run it exports"),
        ("parent", "would replace the run it exports"),
    ],
)
def test_out_is_confined(run_dir, tmp_path, where, message):
    source = load_source(str(run_dir))
    out = {"file": tmp_path / "f", "foreign": tmp_path / "notes", "source": run_dir, "parent": run_dir.parent}[where]
    if where == "file":
        out.write_text("x")
    if where == "foreign":
        out.mkdir()
        (out / "keep.txt").write_text("mine")
    with pytest.raises(ConfigError, match=message):
        export_model(source, "openvino", out, overwrite=True)
    assert where != "foreign" or (out / "keep.txt").read_text() == "mine"


def test_a_route_is_exported_from_its_adapted_model(tmp_path):
    root = tmp_path / "routes"
    (root / "lab" / "traversals" / "day" / "frames").mkdir(parents=True)
    model_dir = write_run(root / "lab" / "model", seed=5)
    source = load_source("lab", root)
    assert source.kind == "route" and source.folder == root / "lab" and source.checkpoint_sha1 == sha1_file(model_dir / "model.pt")
    assert export_mod.default_out(source, "onnx") == root / "lab" / "export" / "onnx"


@pytest.mark.parametrize(
    "spec, error, message",
    [
        ("nowhere", DataError, "no route 'nowhere' under"),
        ("no/such/run", DataError, "no/such/run: no such run directory"),
    ],
)
def test_an_unknown_source_is_one_line(tmp_path, spec, error, message):
    with pytest.raises(error, match=message):
        load_source(spec, tmp_path)


def test_a_folder_without_config_is_not_a_run(tmp_path, capsys):
    assert main(["export", str(tmp_path), "--format", "onnx"]) == 2
    assert "no config.yaml, so not a run directory" in capsys.readouterr().err


def test_an_off_the_shelf_run_has_no_checkpoint(tmp_path):
    run = write_run(tmp_path / "eval-run", seed=0)
    (run / "model.pt").unlink()
    source = load_source(str(run))
    assert source.checkpoint_sha1 is None and source.name == "eval-run"
    assert json.loads(json.dumps(export_mod.describe_export(source, "onnx", 160, {})))["source"]["checkpoint_sha1"] is None


def test_a_missing_package_fails_before_any_work(run_dir, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnxscript", None)
    with pytest.raises(MissingExtra, match="adapt export --format onnx needs onnxscript \\(not installed\\): pip install .*\\[deploy\\]'"):
        export_model(load_source(str(run_dir)), "onnx", tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("fmt", FORMATS)
def test_route_localize_runs_from_an_export_with_only_the_map(tmp_path, capsys, fmt):
    """A route's map plus its export is all a robot needs: with model/ gone, `route localize
    --model EXPORT_DIR` finds the same top-1 frames as the torch Localizer did."""
    store, _ = make_route(tmp_path)
    frames = sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))
    want = [m[0]["id"] for m in adapt.Localizer(store.dir, precision="fp32").localize(frames)]
    assert main(["export", "campus", "--root", str(store.root), "--format", fmt]) == 0
    shutil.rmtree(store.model_dir)
    out = tmp_path / "found.json"
    args = ["route", "localize", "campus", *map(str, frames), "--root", str(store.root), "--top-k", "2", "--json", str(out)]
    assert main([*args, "--model", str(store.dir / "export" / fmt)]) == 0
    got = [q["matches"][0]["id"] for q in json.loads(out.read_text())["queries"]]
    assert got == want == list(range(len(frames)))
    assert main(args) == 2  # without the export the route has no model to run
    assert "has no adapted model" in capsys.readouterr().err
