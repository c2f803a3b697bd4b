"""End-to-end evaluation through the CLI on small routes, the descriptor cache, and bad input."""

import json
import logging
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from adapt.cli import main
from adapt.evaluation.evaluate import warn_trivial_ks, warn_wide_ground_truth
from adapt.evaluation.extract import ExtractOptions, extract_descriptors
from adapt.evaluation.search import build_index, search
from adapt.models.heads.pooling import MeanHead
from adapt.models.vpr import VPRModel
from tests.conftest import TINY_MODEL, place_image, write_generic_traversal


def eval_args(root, tmp_path, *extra):
    return ["eval", f"data.root={root}", f"out_dir={tmp_path / 'runs'}", f"cache.descriptors_dir={tmp_path / 'cache'}", *TINY_MODEL, *extra]


def test_eval_writes_run_directory(generic_route, tmp_path, capsys):
    assert main(eval_args(generic_route, tmp_path, "name=r1", "data.radius_m=1.5", "eval.split=all")) == 0
    out = capsys.readouterr().out
    assert "day_offset -> day: R@1" in out and "night -> day" in out
    run = tmp_path / "runs" / "r1"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["weights"] == "random init" and metrics["database"] == "day"
    assert metrics["queries"]["night"]["queries"] == 30
    for q in ("day_offset", "night"):
        assert 0.0 <= metrics["queries"][q]["R@1"] <= metrics["queries"][q]["R@5"] <= metrics["queries"][q]["R@10"] <= 1.0
    meta = json.loads((run / "meta.json").read_text())
    assert meta["versions"]["torch"].startswith("2.") and "git_sha" in meta and "eval" in meta["command"]
    # the machine the digits came from: the CPU's model name as /proc/cpuinfo says it, and the bf16 answer
    from adapt.utils.device import native_bf16

    cpuinfo = Path("/proc/cpuinfo")
    names = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines() if line.startswith("model name")] if cpuinfo.is_file() else []
    assert meta["cpu"] and (not names or meta["cpu"] == names[0])
    assert meta["cpu_native_bf16"] is native_bf16(torch.device("cpu"))
    assert "radius_m: 1.5" in (run / "config.yaml").read_text()
    rows = pd.read_json(run / "per_query.jsonl", lines=True)
    assert len(rows) == 60 and set(rows.query_traversal) == {"day_offset", "night"}
    first = rows.iloc[0]
    assert len(first.top_ids) == 10 and first.top_correct[0] == (first.top_ids[0] in first.positive_ids)
    assert {"query_x", "query_y"} <= set(rows.columns)
    # beside each result, what retrieval at random would score on the same queries
    for q in ("day_offset", "night"):
        mine = rows[rows.query_traversal == q]
        chance = metrics["queries"][q]["chance"]
        n = metrics["queries"][q]["database_size"]
        for k in (1, 5, 10):
            want = np.mean([1 - math.comb(n - len(p), k) / math.comb(n, k) for p in mine.positive_ids])
            assert chance[f"R@{k}"] == pytest.approx(want, abs=1e-6) and chance[f"R@{k}"] < chance[f"R@{k} band"] < 1
        assert f"{q} -> day: R@1" in out and "at random R@1 " in out


def test_without_a_name_each_config_gets_its_own_run_dir_and_a_rerun_the_same(generic_route, tmp_path, capsys):
    runs = tmp_path / "runs"
    dirs = []
    for extra in ([], ["head.name=mean"], ["data.queries=[night]"], []):
        assert main(eval_args(generic_route, tmp_path, *extra)) == 0
        said = [line for line in capsys.readouterr().out.splitlines() if line.startswith("run dir: ")]
        assert len(said) == 1
        dirs.append(said[0].removeprefix("run dir: "))
    assert dirs[0] == dirs[3] and len(set(dirs)) == 3
    assert sorted(p.name for p in runs.iterdir()) == sorted({d.rsplit("/", 1)[1] for d in dirs})
    assert all(name.startswith("route-") for name in (p.name for p in runs.iterdir()))
    assert any(p.name.startswith("route-mean-") for p in runs.iterdir())
    # each dir holds the results of its own config
    for d in set(dirs):
        assert json.loads((tmp_path / "runs" / d.rsplit("/", 1)[1] / "metrics.json").read_text())["name"] == d.rsplit("/", 1)[1]


@pytest.mark.parametrize(
    "split, lines",
    [
        (
            "test",
            [
                "day_offset -> day: test blocks, 3 of 30 queries, database 3 of 30 (eval.split=all evaluates every frame)",
                "night -> day: test blocks, 3 of 30 queries, database 3 of 30 (eval.split=all evaluates every frame)",
            ],
        ),
        ("all", ["day_offset -> day: all frames, 30 queries, database 30", "night -> day: all frames, 30 queries, database 30"]),
    ],
)
def test_eval_says_which_frames_it_evaluates(generic_route, tmp_path, capsys, split, lines):
    assert main(eval_args(generic_route, tmp_path, f"eval.split={split}", "name=s")) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line for line in out if " -> day: " in line and "R@" not in line] == lines


def test_test_split_only_sees_test_blocks(generic_route, tmp_path):
    assert main(eval_args(generic_route, tmp_path, "name=r2", "eval.save_top_k=3", "eval.recall_ks=[1,2]")) == 0
    rows = pd.read_json(tmp_path / "runs" / "r2" / "per_query.jsonl", lines=True)
    # 30 frames 10 m apart: the test block starts at 24 and the 3-frame guard drops 24..26
    # (the 25 m guard alone would drop 24 and 25) -> ids 27..29
    assert sorted(set(rows.query_id)) == [27, 28, 29]
    assert all(min(ids) >= 27 for ids in rows.top_ids)


class CountingMean(MeanHead):
    calls = 0

    def forward(self, patches, cls, grid):
        CountingMean.calls += 1
        return super().forward(patches, cls, grid)


def tiny_model():
    import timm

    from adapt.models.backbone import ViTBackbone

    torch.manual_seed(0)
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, depth=2, dynamic_img_size=True)
    return VPRModel(ViTBackbone(vit), CountingMean(384))


def test_descriptor_cache_skips_the_model(generic_route, tmp_path):
    frames = sorted((generic_route / "day" / "frames").iterdir())[:6]
    model = tiny_model()
    first, ok = extract_descriptors(model, frames, ExtractOptions((32, 32), batch_size=4, cache_dir=str(tmp_path / "c")))
    calls = CountingMean.calls
    again, _ = extract_descriptors(model, frames, ExtractOptions((32, 32), batch_size=4, cache_dir=str(tmp_path / "c")))
    assert CountingMean.calls == calls and np.array_equal(first, again) and ok.all()
    with torch.no_grad():
        model.backbone.vit.norm.bias.add_(torch.randn(384))
    changed, _ = extract_descriptors(model, frames, ExtractOptions((32, 32), batch_size=4, cache_dir=str(tmp_path / "c")))
    assert CountingMean.calls > calls and not np.allclose(first, changed)


def test_descriptor_cache_is_keyed_by_the_forward_version(generic_route, tmp_path, monkeypatch):
    import adapt.evaluation.extract as extract

    frames = sorted((generic_route / "day" / "frames").iterdir())[:4]
    model, opts = tiny_model(), ExtractOptions((32, 32), cache_dir=str(tmp_path / "c"))
    extract_descriptors(model, frames, opts)
    calls = CountingMean.calls
    monkeypatch.setattr(extract, "FORWARD_VERSION", extract.FORWARD_VERSION + 1)
    extract_descriptors(model, frames, opts)
    assert CountingMean.calls > calls and len(list((tmp_path / "c").iterdir())) == 2


def test_bf16_descriptors_close_to_fp32(generic_route):
    frames = sorted((generic_route / "day" / "frames").iterdir())[:4]
    model = tiny_model()
    a, _ = extract_descriptors(model, frames, ExtractOptions((32, 32), precision="fp32"))
    b, _ = extract_descriptors(model, frames, ExtractOptions((32, 32), precision="bf16"))
    assert np.abs((a * b).sum(1) - 1).max() < 0.01


def test_compiled_extraction_matches_eager_and_compiles_once_per_weights(generic_route, monkeypatch):
    frames = sorted((generic_route / "day" / "frames").iterdir())[:6]  # batches of 4 and a padded 2
    model = tiny_model()
    compiles = []
    real_compile = torch.compile
    monkeypatch.setattr(torch, "compile", lambda module, **kw: compiles.append(kw) or real_compile(module, **kw))
    eager, _ = extract_descriptors(model, frames, ExtractOptions((32, 32), batch_size=4))
    opts = ExtractOptions((32, 32), batch_size=4, compile=True)
    compiled, ok = extract_descriptors(model, frames, opts)
    again, _ = extract_descriptors(model, frames[:3], opts)
    assert len(compiles) == 1 and compiles[0]["options"] == {"freezing": True} and ok.all()
    assert compiled.shape == eager.shape and np.abs((compiled * eager).sum(1) - 1).max() < 0.01
    np.testing.assert_allclose(again, compiled[:3], atol=1e-6)
    # frozen weights are constants of the graph: new weights must compile again
    with torch.no_grad():
        model.backbone.vit.norm.bias.add_(torch.randn(384))
    changed, _ = extract_descriptors(model, frames, opts)
    assert len(compiles) == 2 and not np.allclose(changed, compiled, atol=1e-3)


def test_each_options_object_owns_its_compiled_backbone(monkeypatch):
    compiles = []
    monkeypatch.setattr(torch, "compile", lambda module, **kw: compiles.append(module) or module)
    a, b = ExtractOptions((32, 32), compile=True), ExtractOptions((32, 32), compile=True)
    key = ("weights", "cpu", "bf16")
    first = a.compiled.backbone(key, torch.nn.Identity)
    assert a.compiled.backbone(key, torch.nn.Identity) is first and len(compiles) == 1
    assert b.compiled.backbone(key, torch.nn.Identity) is not first and len(compiles) == 2  # no shared state
    assert a.compiled.backbone(("other weights", "cpu", "bf16"), torch.nn.Identity) is not first and len(compiles) == 3
    assert a == b  # the cache is not part of what the options say


@pytest.mark.parametrize("kind", ["flat", "ivf", "hnsw", "ivfpq"])
def test_faiss_indexes_find_exact_duplicates(kind):
    rng = np.random.default_rng(0)
    db = rng.normal(size=(400, 64)).astype(np.float32)
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    index = build_index(db, kind, ivf_lists=8, ivf_probe=8, pq_m=16)
    scores, ids = search(index, db[:20], 5)
    assert ids.shape == (20, 5)
    assert (ids[:, 0] == np.arange(20)).mean() >= 0.9


def corrupt(path):
    path.write_bytes(path.read_bytes()[:200])


def test_corrupt_image_is_named_and_nothing_half_written(generic_route, tmp_path, capsys):
    bad = generic_route / "night" / "frames" / "000028.jpg"
    corrupt(bad)
    assert main(eval_args(generic_route, tmp_path, "name=bad")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("adapt: error: cannot read image") and "000028.jpg" in err[-1]
    assert not (tmp_path / "runs" / "bad" / "metrics.json").exists()


def test_corrupt_image_skipped_and_counted(generic_route, tmp_path):
    bad = generic_route / "night" / "frames" / "000028.jpg"
    corrupt(bad)
    assert main(eval_args(generic_route, tmp_path, "name=skip", "data.on_bad_image=skip")) == 0
    metrics = json.loads((tmp_path / "runs" / "skip" / "metrics.json").read_text())
    assert metrics["skipped_images"] == [str(bad)]
    rows = pd.read_json(tmp_path / "runs" / "skip" / "per_query.jsonl", lines=True)
    assert 28 not in set(rows[rows.query_traversal == "night"].query_id)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["data.root=/nonexistent/route"], "data.root: folder not found: /nonexistent/route"),
        (["data.queries=dusk"], "no traversal 'dusk'; available: day, day_offset, night"),
        (["data.splits=[0.9,0.1,0.0]"], "the 'test' block of traversal 'day' is empty"),
        (["head.name=salad2"], "head.name: unknown name 'salad2'"),
    ],
)
def test_bad_input_one_line_error(generic_route, tmp_path, capsys, extra, message):
    assert main(eval_args(generic_route, tmp_path, "name=x", *extra)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and err[-1].startswith("adapt: error:")
    assert not (tmp_path / "runs" / "x").exists()


def test_index_lengths_disagree(tmp_path, capsys):
    write_generic_traversal(tmp_path / "r" / "day", 8, 0, poses=False)
    write_generic_traversal(tmp_path / "r" / "night", 6, 1, poses=False)
    assert main(eval_args(tmp_path / "r", tmp_path, "data.queries=night", "data.match=index")) == 2
    assert "equal length, got day 8, night 6" in capsys.readouterr().err


def test_report_table(generic_route, tmp_path, capsys):
    for h in ("cls", "gem"):
        assert main(eval_args(generic_route, tmp_path, f"name={h}", f"head.name={h}", "eval.split=all")) == 0
    out = tmp_path / "rep" / "table"
    assert main(["report", str(tmp_path / "runs" / "cls"), str(tmp_path / "runs" / "gem"), "--out", str(out)]) == 0
    md = out.with_suffix(".md").read_text()
    assert md.splitlines()[0].startswith("<!-- Generated by `") and "| gem" in md
    table = pd.read_csv(out.with_suffix(".csv"))
    assert len(table) == 4 and set(table["head"]) == {"cls", "gem"}
    assert np.all(table["R@1"] <= table["R@10"])


def test_synthetic_places_are_retrievable(tmp_path):
    # same-place frames (seed noise only) must beat different places even for a random ViT
    for seed, name in enumerate(["day", "again"]):
        write_generic_traversal(tmp_path / "r" / name, 20, seed, poses=False)
    assert main(eval_args(tmp_path / "r", tmp_path, "name=s", "data.queries=again", "data.window=0", "eval.split=all", "head.name=mean")) == 0
    m = json.loads((tmp_path / "runs" / "s" / "metrics.json").read_text())
    assert m["queries"]["again"]["R@1"] >= 0.8
    _ = place_image


def rename_to_latin1(frame):
    """``frame`` renamed to b'\\xff' + its name: a name that is not UTF-8, which Python lists
    with a surrogate escape ('\\udcff')."""
    folder = os.fsencode(frame.parent)
    new = os.fsdecode(folder + b"/\xff" + os.fsencode(frame.name))
    os.rename(frame, new)
    return Path(new)


def test_frame_names_that_are_not_utf8_reach_every_result_file(tmp_path, capsys):
    root = tmp_path / "route"
    for seed, name in enumerate(["day", "night"]):
        write_generic_traversal(root / name, 12, seed, poses=False)
    query = rename_to_latin1(root / "night" / "frames" / "000003.jpg")
    corrupt(rename_to_latin1(root / "day" / "frames" / "000005.jpg"))
    shown = f"{root}/night/frames/\\xff000003.jpg"
    assert main(eval_args(root, tmp_path, "name=latin1", "data.queries=night", "eval.split=all", "data.on_bad_image=skip")) == 0
    run = tmp_path / "runs" / "latin1"
    rows = pd.read_json(run / "per_query.jsonl", lines=True)
    assert len(rows) == 12 and rows.query_frame.tolist().count(shown) == 1
    # the name reached Python with a surrogate escape; it sorts after every digit
    assert "\udcff" in str(query) and rows.query_frame.iloc[-1] == shown
    metrics = json.loads((run / "metrics.json").read_text(encoding="utf-8"))
    assert metrics["skipped_images"] == [f"{root}/day/frames/\\xff000005.jpg"]
    assert metrics["queries"]["night"]["database_size"] == 11
    # and the listing of the route prints it
    assert main(["data", "show", f"data.root={root}", "data.queries=night"]) == 0
    assert "day: 12 frames, 000000.jpg .. \\xff000005.jpg; order: natural sort" in capsys.readouterr().out


def test_a_k_that_reaches_the_database_size_is_said_once(tmp_path, caplog):
    root = tmp_path / "route"
    for seed, name in enumerate(["day", "night"]):
        write_generic_traversal(root / name, 4, seed, poses=False)

    def said(ks, *names):
        warn_trivial_ks.cache_clear()
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="adapt.evaluation.evaluate"):
            for name in names:
                args = eval_args(root, tmp_path, f"name={name}", "data.queries=night", "eval.split=all", "data.window=0", f"eval.recall_ks={ks}")
                assert main(args) == 0
        return [r.getMessage() for r in caplog.records if "K >= the database size" in r.getMessage()]

    # twice on the same map, as a training monitor evaluates it: said once
    assert said("[1,3,4,9]", "a", "b") == [
        "database 'day' holds 4 frames: R@4 and R@9 retrieve all of them (K >= the database size) and are 1.0 for every query with a true match"
    ]
    metrics = json.loads((tmp_path / "runs" / "a" / "metrics.json").read_text())["queries"]["night"]
    # naive: at K >= 4 every query has its one true match among the 4 it retrieves
    assert metrics["R@4"] == metrics["R@9"] == 1.0 and metrics["queries"] == 4
    assert said("[1,3]", "c") == []


def test_a_ground_truth_that_makes_most_of_the_map_a_match_is_said(tmp_path, caplog):
    root = tmp_path / "route"
    for seed, name in enumerate(["day", "night"]):
        write_generic_traversal(root / name, 8, seed, poses=False)

    def said(window):
        warn_wide_ground_truth.cache_clear()
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="adapt.evaluation.evaluate"):
            assert main(eval_args(root, tmp_path, f"name=w{window}", "data.queries=night", "eval.split=all", f"data.window={window}")) == 0
        return [r.getMessage() for r in caplog.records if "R@1 by chance" in r.getMessage()]

    # naive: index correspondence +-w on 8 frames; query i matches the frames within w of i
    def chance(w):
        return sum(len([j for j in range(8) if abs(i - j) <= w]) / 8 for i in range(8)) / 8

    assert chance(1) < 0.5 <= chance(3)
    assert said(1) == []
    assert said(3) == [
        f"ground truth of 'night' against 'day': a query's true matches are {100 * chance(3):.0f}% of the 8 database frames on average "
        f"(R@1 by chance {chance(3):.2f}), so R@1 says little of the method; narrow data.window or data.radius_m, or use a longer database"
    ]
