"""``adapt inspect``: recordings read back with rerun's own chunk API, verified by the rerun
CLI, one-line errors, compare mode and (slow) the web viewer in headless Chromium."""

import importlib.util
import json
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import timm
import torch
from rerun.chunk import RrdReader

from adapt.cli import main
from adapt.config import load_config
from adapt.models.backbone import ViTBackbone
from adapt.training.fit import fit
from adapt.utils.paths import REPO_ROOT
from adapt.visualization import rerun_views as views
from adapt.visualization.attention import cls_attention
from tests.conftest import write_generic_traversal
from tests.training.conftest import train_args

# 32 x 48 px at patch 16: a (2, 3) grid, so a swapped height and width would show
SIZE = ["data.image_size=[32,48]"]
GRID = (2, 3)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A SALAD and a GeM run (no training: evaluation only) on a 40-frame route."""
    tmp = tmp_path_factory.mktemp("inspect")
    for seed, name in enumerate(["day", "day_offset", "night"]):
        write_generic_traversal(tmp / "route" / name, 40, seed)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HF_HUB_OFFLINE", "1")
        made = {h: fit(load_config(None, train_args(tmp / "route", tmp / "runs", h, "train.regime=none", f"head.name={h}", *SIZE)))
                for h in ("salad", "gem")}
    return made


def read(rrd: Path) -> dict[str, list]:
    """Entity path -> its chunks, through rerun's chunk store."""
    chunks = defaultdict(list)
    for c in RrdReader(rrd).stream().collect().stream():
        chunks[c.entity_path].append(c)
    return chunks


def rows(chunks, entity: str, static: bool = False) -> int:
    """Rows logged on the query timeline (or, with ``static``, once for the whole recording)."""
    return sum(c.num_rows for c in chunks.get(entity, []) if c.is_static == static)


def column(chunks, entity: str, name: str) -> list:
    return [v for c in chunks[entity] for v in c.to_record_batch().column(name).to_pylist()]


def verify(rrd: Path) -> None:
    rerun = Path(sys.executable).parent / "rerun"
    done = subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def query_rows(run_dir: Path) -> list[dict]:
    return [json.loads(r) for r in (run_dir / "per_query.jsonl").read_text().splitlines()]


def test_salad_recording_has_every_view(runs, tmp_path):
    out = tmp_path / "salad.rrd"
    assert main(["inspect", str(runs["salad"]), "--top-k", "3", "--out", str(out)]) == 0
    verify(out)
    chunks = read(out)
    queries = [r for r in query_rows(runs["salad"]) if r["query_traversal"] == "day_offset"]
    n = len(queries)
    for entity in ("/query/image", "/top1/image", "/truth/image", "/query/dustbin", "/top1/dustbin", "/scalars/correct_at_1", "/scalars/margin"):
        assert rows(chunks, entity) == n, entity
    assert [rows(chunks, f"/retrieved/{r}/image") for r in range(4)] == [n, n, n, 0]
    for entity in ("/query/image/assignment", "/top1/image/assignment"):
        formats = [f[0] for f in column(chunks, entity, "SegmentationImage:format")]
        assert len(formats) == n and {(f["height"], f["width"]) for f in formats} == {GRID}
    assert len(column(chunks, "/route/queries", "Points2D:positions")[0]) == n
    assert len(column(chunks, "/route/top1", "LineStrips2D:strips")[0]) == n
    for entity in ("/route/database", "/similarity/matrix", "/similarity/truth", "/recall", "/run", "/"):
        assert rows(chunks, entity, static=True) == 1, entity
    labels = column(chunks, "/retrieved/0/image/border", "Boxes2D:labels")
    assert all(lab[0].startswith("#1 f") and " fr, " in lab[0] and lab[0].endswith(" m)") for lab in labels)
    assert not any(p.startswith("/geo") for p in chunks)  # the generic format has no lat/lon


def test_gem_shows_cls_attention_for_chosen_queries(runs, tmp_path):
    out = tmp_path / "gem.rrd"
    ids = sorted(r["query_id"] for r in query_rows(runs["gem"]) if r["query_traversal"] == "night")[1:3]
    assert main(["inspect", str(runs["gem"]), "--traversal", "night", "--queries", f"{ids[0]}-{ids[1]}", "--out", str(out)]) == 0
    chunks = read(out)
    assert rows(chunks, "/query/attention") == rows(chunks, "/top1/attention") == 2
    assert column(chunks, "/query/attention", "Image:format")[0][0]["height"] == GRID[0]
    assert "/query/image/assignment" not in chunks
    assert column(chunks, "/query/image/border", "Boxes2D:labels") == [[f"query f{ids[0]}"], [f"query f{ids[1]}"]]


def test_cls_attention_matches_timm_explicit_softmax():
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, dynamic_img_size=True, depth=2)
    backbone = ViTBackbone(vit).eval()
    x = torch.randn(2, 3, 32, 48)
    ours = cls_attention(backbone, x)
    # timm's unfused path materialises the softmax; attn_drop (identity in eval) receives it
    attn = vit.blocks[-1].attn
    attn.fused_attn = False
    seen = []
    handle = attn.attn_drop.register_forward_hook(lambda _m, _i, out: seen.append(out))
    with torch.no_grad():
        vit.forward_features(x)
    handle.remove()
    torch.testing.assert_close(ours, seen[0][:, :, 0, 1:].mean(1), atol=1e-5, rtol=1e-4)
    assert ours.shape == (2, 6) and bool((ours.sum(1) < 1).all())


def test_route_adds_geo_points_when_lat_lon_exist(tmp_path):
    rec = views.open_recording("geo", views.single_blueprint(2, "dustbin", True, (32, 48)), tmp_path / "geo.rrd")
    db, q = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), np.array([[0.0, 0.5], [2.0, 0.5]])
    latlon = np.array([[51.75, -1.25], [51.7501, -1.25], [51.7502, -1.25]])
    views.log_route(rec, db, q, np.array([True, False]), db[[0, 1]], latlon, latlon[[0, 2]])
    views.close(rec)
    chunks = read(tmp_path / "geo.rrd")
    assert len(column(chunks, "/geo/database", "GeoPoints:positions")[0]) == 3
    assert len(column(chunks, "/geo/queries", "GeoPoints:positions")[0]) == 2


def flip_one(run_a: Path, dest: Path) -> int:
    """A copy of ``run_a`` whose first day_offset query gets a wrong top-1; returns its id."""
    shutil.copytree(run_a, dest)
    rows_ = query_rows(run_a)
    first = next(r for r in rows_ if r["query_traversal"] == "day_offset" and r["top_correct"][0])
    wrong = next(i for i in range(1000) if i not in first["positive_ids"] and i in first["top_ids"][1:])
    first["top_ids"][0], first["top_correct"][0] = wrong, False
    (dest / "per_query.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows_))
    return first["query_id"]


def test_compare_shows_only_disagreements(runs, tmp_path):
    flipped = flip_one(runs["salad"], tmp_path / "worse")
    out = tmp_path / "compare.rrd"
    assert main(["inspect", str(runs["salad"]), str(tmp_path / "worse"), "--top-k", "2", "--out", str(out)]) == 0
    verify(out)
    chunks = read(out)
    assert rows(chunks, "/a/retrieved/0/image") == rows(chunks, "/b/retrieved/1/image") == rows(chunks, "/query/image") == 1
    assert column(chunks, "/query/image/border", "Boxes2D:labels") == [[f"query f{flipped}"]]
    assert column(chunks, "/b/retrieved/0/image/border", "Boxes2D:colors")[0] != column(chunks, "/a/retrieved/0/image/border", "Boxes2D:colors")[0]
    assert column(chunks, "/compare/a_right_b_wrong", "Scalars:scalars")[-1] == [1.0]
    assert column(chunks, "/compare/a_wrong_b_right", "Scalars:scalars")[-1] == [0.0]
    summary = column(chunks, "/compare/summary", "TextDocument:text")[0][0]
    assert "| A right, B wrong | 1 |" in summary and "| A wrong, B right | 0 |" in summary
    # and the failing copy alone, failures only: exactly that query
    assert main(["inspect", str(tmp_path / "worse"), "--failures-only", "--out", str(tmp_path / "f.rrd")]) == 0
    assert column(read(tmp_path / "f.rrd"), "/query/image/border", "Boxes2D:labels") == [[f"query f{flipped}"]]


def test_one_line_errors(runs, tmp_path, capsys):
    empty = tmp_path / "unfinished"
    empty.mkdir()
    shutil.copy(runs["salad"] / "config.yaml", empty)
    assert main(["inspect", str(empty)]) == 2
    assert main(["inspect", str(runs["salad"]), "--queries", "3,999"]) == 2
    assert main(["inspect", str(runs["salad"]), "--queries", "3-x"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("adapt: error:") and "metrics.json, per_query.jsonl" in lines[0]
    assert "--queries: 3 is not a query frame id" in lines[1]
    assert "not an id or a range" in lines[2] and len(lines) == 3


def _screenshot_module():
    spec = importlib.util.spec_from_file_location("inspect_screenshot", REPO_ROOT / "benchmarks" / "inspect_screenshot.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_web_viewer_draws_the_recording(runs, tmp_path):
    shot = _screenshot_module()
    why = shot.unavailable()
    if why:
        pytest.skip(why)
    rrd = tmp_path / "salad.rrd"
    assert main(["inspect", str(runs["salad"]), "--out", str(rrd)]) == 0
    png = tmp_path / "inspect.png"
    assert shot.screenshot(rrd, png, timeout=60) >= 0.08 and png.stat().st_size > 10_000
