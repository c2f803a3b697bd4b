"""Grid files: schema errors, cartesian expansion, resumable runs, failures, --only, --dry-run."""

import json
from pathlib import Path

import pandas as pd
import pytest
import torch
import yaml

from adapt.cli import main
from adapt.commands.grid import cell_state, load_grid, run_grid
from adapt.config import to_yaml
from adapt.errors import ConfigError
from adapt.utils.paths import REPO_ROOT
from tests.conftest import TINY_MODEL

GRIDS = REPO_ROOT / "configs" / "grids"


def write_grid(tmp_path, **changes) -> Path:
    (tmp_path / "base.yaml").write_text("data:\n  queries: [night]\n")
    (tmp_path / "gem.yaml").write_text("head:\n  name: gem\n  gem:\n    p: 4.0\n")
    grid = {
        "base": "base.yaml",
        "name": "g",
        "out_dir": str(tmp_path / "runs"),
        "report_dir": str(tmp_path / "reports"),
        "overrides": {"eval.split": "all"},
        "axes": {
            "dataset": {"a": {"dataset": "A"}, "b": {"dataset": "B", "overrides": {"data.queries": ["day_offset", "night"]}}},
            "setting": {
                "gem": {"features": "GeM", "configs": ["gem.yaml"], "overrides": {"head.gem.p": 2.5}},
                "cls": {"features": "CLS", "overrides": {"head": {"name": "cls"}}},
            },
            "seed": {"key": "seed", "values": [0, 1]},
        },
        "tables": {"table1": {"rows": ["features"], "columns": ["dataset"]}},
    }
    grid.update(changes)
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(grid, sort_keys=False))
    return path


class FakeRun:
    """A run_cell that writes a complete metrics.json, optionally failing on some cells."""

    def __init__(self, fail=(), interrupt=()):
        self.calls, self.fail, self.interrupt = [], fail, interrupt

    def __call__(self, cfg, argv):
        self.calls.append(cfg.name)
        if cfg.name in self.interrupt:
            raise KeyboardInterrupt
        if cfg.name in self.fail:
            raise ValueError(f"boom in {cfg.name}\nsecond line")
        run_dir = Path(cfg.out_dir) / cfg.name
        run_dir.mkdir(parents=True, exist_ok=True)
        queries = {q: {"R@1": 0.5, "R@5": 0.7, "R@10": 0.9, "queries": 10} for q in cfg.data.queries}
        (run_dir / "metrics.json").write_text(json.dumps({"dataset": "route", "queries": queries}))
        return run_dir


def test_expansion_is_the_cartesian_product(tmp_path):
    grid = load_grid(write_grid(tmp_path))
    ids = [c.id for c in grid.cells]
    assert ids == [f"{d}__{s}__seed{k}" for d in "ab" for s in ("gem", "cls") for k in (0, 1)]
    cell = grid.cells[1]
    assert cell.labels == {"dataset": "A", "features": "GeM", "seed": 1}
    assert cell.sources == ("eval.split=all", "@gem.yaml", "head.gem.p=2.5", "seed=1")
    assert cell.overrides[-2:] == (f"name={cell.id}", f"out_dir={tmp_path / 'runs'}")
    # the setting's explicit overrides win over its config files
    assert cell.cfg.head.name == "gem" and cell.cfg.head.gem.p == 2.5 and cell.cfg.seed == 1
    assert cell.run_dir == tmp_path / "runs" / "a__gem__seed1"
    assert grid.cells[4].cfg.data.queries == ("day_offset", "night") and grid.cells[2].cfg.head.name == "cls"
    assert len({c.config_hash for c in grid.cells}) == 8
    assert grid.plot_by == ("dataset",) and grid.plot_lines == ("features",)


def test_defaults_for_name_and_folders(tmp_path):
    path = write_grid(tmp_path)
    raw = yaml.safe_load(path.read_text())
    for k in ("name", "out_dir", "report_dir"):
        del raw[k]
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    grid = load_grid(path)
    assert (grid.name, grid.out_dir, grid.report_dir) == ("g", "runs/g", "reports/g")


@pytest.mark.parametrize(
    "change, message",
    [
        ({"axis": 1}, "g.yaml: axis: unknown key; valid: base, name"),
        ({"base": "nope.yaml"}, "g.yaml: base: config file not found"),
        ({"axes": {}}, "g.yaml: axes: missing or empty"),
        ({"axes": {"d": {"a": {"dataset": "A", "overides": {"seed": 1}}}}}, "g.yaml: axes.d.a.overides: a label must be a scalar"),
        ({"axes": {"d": {"a": {"dataset": "A"}, "b": {"name": "B"}}}}, "g.yaml: axes.d.b: label 'dataset' is not on every setting"),
        ({"axes": {"d": {"a": {"configs": ["missing.yaml"]}}}}, "g.yaml: axes.d.a.configs: config file not found"),
        ({"axes": {"d": {"a": {"overrides": {"name": "x"}}}}}, "'name=x': name and out_dir are set by the grid"),
        ({"axes": {"d": {"a__b": {}}}}, "g.yaml: axes.d: expected a name"),
        ({"axes": {"s": {"key": "seed", "values": [1, 1]}}}, "g.yaml: axes.s.values: duplicate values"),
        ({"axes": {"s": {"key": "seed", "values": [1], "label": "x"}}}, "g.yaml: axes.s.label: unknown key; valid: key, values"),
        ({"axes": {"d": {"a": {"query": "x"}}}}, "label 'query' is reserved"),
        ({"axes": {"d": {"a": {"weights": "x"}}}}, "label 'weights' is reserved"),
        ({"axes": {"d": {"a": {"overrides": {"head.nam": "gem"}}}}}, "g.yaml: cell a: unknown key 'head.nam'"),
        ({"axes": {"d": {"a": {"overrides": {"eval.split": "tset"}}}}}, "g.yaml: cell a: eval.split: expected one of"),
        ({"tables": {"t": {"rows": ["feature"]}}}, "g.yaml: tables.t.rows: unknown label 'feature'"),
        ({"tables": {"t": {"rows": ["features"], "colums": []}}}, "g.yaml: tables.t.colums: unknown key"),
        ({"tables": {"t": {"rows": ["features"], "metrics": ["mAP"]}}}, "g.yaml: tables.t.metrics: invalid name 'mAP'; valid: R@K, AUC-PR"),
        ({"tables": {"t": {"rows": ["features"], "metrics": ["seq mAP"]}}}, "g.yaml: tables.t.metrics: invalid name 'seq mAP'"),
    ],
)
def test_schema_errors_name_the_file_and_key(tmp_path, change, message):
    with pytest.raises(ConfigError, match="^" + str(tmp_path / "g.yaml")) as e:
        load_grid(write_grid(tmp_path, **change))
    assert message in str(e.value)


def test_missing_base_and_file(tmp_path):
    path = write_grid(tmp_path)
    raw = yaml.safe_load(path.read_text())
    del raw["base"]
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    with pytest.raises(ConfigError, match="g.yaml: base: missing"):
        load_grid(path)
    with pytest.raises(ConfigError, match="grid file not found"):
        load_grid(tmp_path / "absent.yaml")


def test_dry_run_runs_nothing(tmp_path, capsys):
    path = write_grid(tmp_path)
    run = FakeRun()
    outcomes = run_grid(load_grid(path), run, dry_run=True)
    assert [o.status for o in outcomes] == ["planned"] * 8 and run.calls == []
    assert main(["grid", str(path), "--dry-run", "--only", "b__*"]) == 0
    out = capsys.readouterr().out
    assert 'b__cls__seed1\n    eval.split=all\n    data.queries=["day_offset", "night"]\n    head.name=cls\n    seed=1\n' in out and "a__gem" not in out
    assert "4 of 8 cells" in out and not (tmp_path / "runs").exists() and not (tmp_path / "reports").exists()


def test_finished_cells_are_skipped(tmp_path):
    grid = load_grid(write_grid(tmp_path))
    run = FakeRun()
    assert {o.status for o in run_grid(grid, run)} == {"done"} and len(run.calls) == 8
    assert [o.status for o in run_grid(grid, run)] == ["skipped"] * 8 and len(run.calls) == 8
    (tmp_path / "runs" / "b__cls__seed0" / "metrics.json").unlink()
    (tmp_path / "runs" / "a__cls__seed0" / "metrics.json").write_text('{"queries": {"ni')
    run_grid(grid, run)
    assert run.calls[8:] == ["a__cls__seed0", "b__cls__seed0"]
    info = json.loads((tmp_path / "runs" / "a__cls__seed0" / "cell.json").read_text())
    assert info["status"] == "done" and info["config_hash"] == grid.cells[2].config_hash


def test_changed_config_reruns_the_cell(tmp_path):
    run = FakeRun()
    run_grid(load_grid(write_grid(tmp_path)), run)
    changed = load_grid(write_grid(tmp_path, overrides={"eval.split": "all", "eval.recall_ks": [1, 5]}))
    assert cell_state(changed.cells[0]) == "stale"
    run_grid(changed, run, only="a__gem__seed0")
    assert run.calls[8:] == ["a__gem__seed0"] and cell_state(changed.cells[0]) == "done"


def test_failing_cell_is_recorded_and_the_grid_goes_on(tmp_path, capsys):
    grid = load_grid(write_grid(tmp_path))
    run = FakeRun(fail={"a__cls__seed0"})
    outcomes = run_grid(grid, run)
    assert [o.status for o in outcomes].count("failed") == 1 and len(run.calls) == 8
    error = json.loads((tmp_path / "runs" / "a__cls__seed0" / "error.json").read_text())
    assert error["error"] == "ValueError: boom in a__cls__seed0" and "Traceback" in error["traceback"]
    assert error["status"] == "failed" and cell_state(grid.cells[2]) == "failed"
    assert "a__cls__seed0: failed" in capsys.readouterr().out
    # the next run retries only the failed cell, and its success clears the error
    run_grid(grid, FakeRun())
    assert cell_state(grid.cells[2]) == "done" and not (tmp_path / "runs" / "a__cls__seed0" / "error.json").exists()


def test_interrupt_stops_after_recording(tmp_path):
    grid = load_grid(write_grid(tmp_path))
    run = FakeRun(interrupt={"a__gem__seed1"})
    with pytest.raises(KeyboardInterrupt):
        run_grid(grid, run)
    assert run.calls == ["a__gem__seed0", "a__gem__seed1"]
    assert [cell_state(c) for c in grid.cells[:3]] == ["done", "interrupted", "missing"]


def test_only_filters_by_globs(tmp_path):
    grid = load_grid(write_grid(tmp_path))
    run = FakeRun()
    run_grid(grid, run, only="a__gem__*, *__cls__seed1")
    assert run.calls == ["a__gem__seed0", "a__gem__seed1", "a__cls__seed1", "b__cls__seed1"]
    with pytest.raises(ConfigError, match="--only 'c__\\*': matches no cell"):
        run_grid(grid, run, only="c__*")


def test_cli_errors_are_one_line(tmp_path, capsys):
    path = write_grid(tmp_path, axes={"d": {"a": {"overrides": {"data.windw": 2}}}})
    assert main(["grid", str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("adapt: error: ") and "cell a: unknown key 'data.windw'" in err[0]


def test_two_cell_grid_end_to_end(generic_route, tmp_path, capsys):
    overrides = {o.partition("=")[0]: yaml.safe_load(o.partition("=")[2]) for o in TINY_MODEL}
    overrides.update({"data.root": str(generic_route), "data.radius_m": 1.5, "cache.descriptors_dir": str(tmp_path / "cache")})
    path = write_grid(
        tmp_path,
        overrides=overrides,
        axes={
            "dataset": {"route": {"dataset": "Route"}},
            "setting": {"gem": {"features": "GeM", "overrides": {"head.name": "gem"}}, "mean": {"features": "Mean", "overrides": {"head.name": "mean"}}},
        },
    )
    assert main(["grid", str(path)]) == 0
    assert "[2/2] route__mean: done" in capsys.readouterr().out
    meta = json.loads((tmp_path / "runs" / "route__gem" / "meta.json").read_text())
    assert meta["command"].endswith("--only route__gem")
    results = pd.read_csv(tmp_path / "reports" / "results.csv", skiprows=1)
    assert list(results["cell"]) == ["route__gem", "route__mean"] and set(results["status"]) == {"done"}
    assert results["R@1"].between(0, 1).all() and (results["route"] == "route").all()
    md = (tmp_path / "reports" / "table1.md").read_text()
    assert md.splitlines()[0] == f"<!-- Generated by `adapt grid {path}`; do not edit by hand. -->"
    assert "| GeM |" in md and "| Mean |" in md
    assert (tmp_path / "reports" / "plots" / "recall_route.png").stat().st_size > 1000
    assert main(["grid", str(path)]) == 0 and "route__gem: skipped" in capsys.readouterr().out


def test_cli_grid_trains_cells_with_fit(train_route, tmp_path, capsys):
    from tests.training.conftest import TINY_TRAIN

    base = dict(o.split("=", 1) for o in TINY_TRAIN)
    base["data.root"] = str(train_route)
    axes = {
        "r": {
            "joint": {"features": "joint", "overrides": {"train.regime": "joint", "head.name": "salad"}},
            "bad": {"features": "bad", "overrides": {"train.regime": "head", "head.name": "cls"}},
        }
    }
    path = write_grid(tmp_path, overrides=base, axes=axes, tables={"table1": {"rows": ["features"]}})
    assert main(["grid", str(path)]) == 1
    metrics = json.loads((tmp_path / "runs" / "joint" / "metrics.json").read_text())
    assert metrics["regime"] == "joint" and (tmp_path / "runs" / "joint" / "train_log.jsonl").is_file()
    error = json.loads((tmp_path / "runs" / "bad" / "error.json").read_text())
    assert "has nothing to train" in error["error"] and "1 cell(s) failed" in capsys.readouterr().err
    status = pd.read_csv(tmp_path / "reports" / "results.csv", skiprows=1).set_index("cell")["status"]
    assert status["bad"] == "failed" and status["joint"] != "failed"


@pytest.mark.parametrize("name, cells", [("table1", 72), ("table2", 96), ("gardens_point_day", 24)])
def test_paper_grids_dry_run(name, cells, capsys):
    grid = load_grid(GRIDS / f"{name}.yaml")
    assert len(grid.cells) == cells and len({c.id for c in grid.cells}) == cells
    # no infeasible cell (gardens_point_day's data is in ../shared/data: its plans are built;
    # the other grids' datasets are absent here, so their cells go unchecked)
    assert main(["grid", str(GRIDS / f"{name}.yaml"), "--dry-run"]) == 0
    out = capsys.readouterr()
    assert f"{cells} of {cells} cells listed" in out.out and "infeasible" not in out.err
    by_id = {c.id: c.cfg for c in grid.cells}
    if name == "table1":
        assert by_id["st_lucia__dino_gem__seed0"].model.backbone == "vit_small_patch16_224.dino"
        assert by_id["st_lucia__dino_gem__seed0"].data.format == "utm"
        joint = by_id["places17__dora_salad_joint__seed2"]
        assert (joint.train.regime, joint.head.name, joint.head.salad.clusters, joint.data.format) == ("joint", "salad", 256, "vprbench")
        # DoRA's 2 s between clip frames: in seconds on 16 Hz RobotCar, in metres on St Lucia's
        # 5 m sampling, in frames where there is neither clock nor position
        video = {d: by_id[f"{d}__dora_gem_video__seed0"].video for d in ("oxford", "st_lucia", "gardens", "places17")}
        assert [(v.clip_stride, v.clip_stride_s, v.clip_stride_m) for v in video.values()] == [(1, 2.0, 0.0), (1, 0.0, 15.0), (1, 0.0, 0.0), (1, 0.0, 0.0)]
    if name == "table2":
        assert by_id["oxford__crisalad_lowlight__seed1"].lowlight.enabled is True
        assert by_id["gardens__salad_window3__seed0"].infonce.pos_window == 3
    if name == "gardens_point_day":
        cfg = by_id["gardens_day__gem__seed0"]
        assert (cfg.data.database, cfg.data.queries, cfg.data.format) == ("day_left", ("day_right",), "gardens_point")


def test_changed_config_moves_the_old_run_aside(tmp_path):
    path = write_grid(tmp_path)
    grid = load_grid(path)
    fake = FakeRun()
    run_grid(grid, fake, only="a__gem__seed0")
    cell = next(c for c in grid.cells if c.id == "a__gem__seed0")
    (cell.run_dir / "checkpoints").mkdir()
    torch.save({"config": to_yaml(cell.cfg), "note": "from the old config"}, cell.run_dir / "checkpoints" / "last.pt")
    changed = write_grid(tmp_path, overrides={"eval.split": "test"})
    regrid = load_grid(changed)
    recell = next(c for c in regrid.cells if c.id == "a__gem__seed0")
    assert cell_state(recell) == "stale"
    outcomes = run_grid(regrid, fake, only="a__gem__seed0")
    assert [o.status for o in outcomes] == ["done"]
    aside = recell.run_dir.with_name("a__gem__seed0.outdated")
    assert torch.load(aside / "checkpoints" / "last.pt", weights_only=True)["note"] == "from the old config"
    assert not (recell.run_dir / "checkpoints").exists()


def test_checkpoint_of_another_config_is_set_aside_even_if_cell_json_agrees(tmp_path):
    # an attempt under the new config that failed on the old checkpoint has already
    # recorded the new hash in cell.json; the checkpoint itself still says otherwise
    grid = load_grid(write_grid(tmp_path))
    cell = next(c for c in grid.cells if c.id == "a__gem__seed0")
    (cell.run_dir / "checkpoints").mkdir(parents=True)
    torch.save({"config": "an older config"}, cell.run_dir / "checkpoints" / "last.pt")
    (cell.run_dir / "cell.json").write_text(json.dumps({"config_hash": cell.config_hash}))
    assert [o.status for o in run_grid(grid, FakeRun(), only=cell.id)] == ["done"]
    assert (cell.run_dir.with_name(cell.id + ".outdated") / "checkpoints" / "last.pt").is_file()


def test_show_prints_the_resolved_config_and_its_sources(tmp_path, capsys):
    path = write_grid(tmp_path)
    assert main(["grid", str(path), "--show", "b__gem__seed1", "--set", "head.gem.p=5.0", "eval.batch_size=8"]) == 0
    out = capsys.readouterr().out
    text = yaml.safe_load(out)  # the comments keep it valid YAML
    assert text["name"] == "b__gem__seed1" and text["head"]["gem"]["p"] == 5.0 and text["eval"]["batch_size"] == 8
    assert text["data"]["queries"] == ["day_offset", "night"] and text["seed"] == 1
    sources = [line[4:].strip() for line in out.splitlines() if line.startswith("#   ")]
    assert sources == [
        "eval.split=all",
        'data.queries=["day_offset", "night"]',
        "@gem.yaml",
        "head.gem.p=2.5",
        "seed=1",
        "head.gem.p=5.0",
        "eval.batch_size=8",
        "name=b__gem__seed1",
        f"out_dir={tmp_path / 'runs'}",
    ]
    assert "# base: base.yaml" in out


def test_show_of_an_unknown_cell_lists_valid_ids(tmp_path, capsys):
    assert main(["grid", str(write_grid(tmp_path)), "--show", "a__gem__seed7"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no such cell" in err and "a__gem__seed0" in err


def test_set_applies_after_every_cell_and_refuses_name(tmp_path):
    grid = load_grid(write_grid(tmp_path), ["head.gem.p=7.0"])
    assert {c.cfg.head.gem.p for c in grid.cells} == {7.0}  # wins over the setting's own 2.5
    assert grid.cells[0].config_hash != load_grid(write_grid(tmp_path)).cells[0].config_hash
    for bad in ("name=x", "out_dir=y", "novalue"):
        with pytest.raises(ConfigError, match="--set"):
            load_grid(write_grid(tmp_path), [bad])


def test_dry_run_flags_infeasible_cells(train_route, tmp_path, capsys):
    base = {
        "data.root": str(train_route),
        "train.distill": "dino",
        "train.regime": "backbone",
        "head.name": "gem",
        "train.batch_ret": 4,
        "infonce.pos_window": 1,
    }
    axes = {"setting": {"ok": {"features": "fits"}, "big": {"features": "too big", "overrides": {"train.batch_dist": 1000}}}}
    path = write_grid(tmp_path, overrides=base, axes=axes, tables={"table1": {"rows": ["features"]}})
    assert main(["grid", str(path), "--dry-run"]) == 1
    err = capsys.readouterr().err
    assert "infeasible: big: ConfigError: train.batch_dist" in err and "infeasible: ok" not in err
    assert not (tmp_path / "runs").exists()


def start_grid(tmp_path, overrides=None) -> Path:
    """A grid whose base starts from the generic ViT-S/16, as the demo's does: an off-the-shelf
    cell and a random-init one."""
    (tmp_path / "generic.yaml").write_text(f"_base_: {REPO_ROOT / 'configs' / 'backbones' / 'generic_vits16.yaml'}\ndata:\n  queries: [night]\n")
    return write_grid(
        tmp_path,
        base="generic.yaml",
        overrides=overrides or {},
        axes={
            "dataset": {"route": {"dataset": "Route"}},
            "setting": {
                "gem": {"features": "GeM", "overrides": {"head.name": "gem"}},
                "random": {"features": "GeM (random init)", "overrides": {"head.name": "gem", "model.weights": "none"}},
            },
        },
    )


def test_start_puts_its_backbone_before_every_override(tmp_path, capsys):
    path = start_grid(tmp_path)
    plain, generic, dino = load_grid(path), load_grid(path, start="generic"), load_grid(path, start="dino")
    # the generic start is what the base already says: same configs, same hashes, same runs
    assert [c.config_hash for c in generic.cells] == [c.config_hash for c in plain.cells]
    models = {c.id: (c.cfg.model.backbone, c.cfg.model.weights) for c in dino.cells}
    assert models == {"route__gem": ("vit_small_patch16_224.dino", "auto"), "route__random": ("vit_small_patch16_224.dino", "none")}
    # the two starts never share a run: every cell's hash differs
    assert not {c.config_hash for c in dino.cells} & {c.config_hash for c in generic.cells}
    assert (dino.start, generic.start, plain.start) == ("dino", "generic", "")
    assert main(["grid", str(path), "--start", "dino", "--show", "route__gem"]) == 0
    shown = capsys.readouterr().out.splitlines()
    assert shown[3:5] == ["#   --start dino: model.backbone=vit_small_patch16_224.dino", "#   --start dino: model.weights=auto"]
    # a grid of another backbone (the default DINO here, a paper grid's DoRA) is not the start's to swap
    with pytest.raises(ConfigError, match=r"base base.yaml: --start replaces the generic ViT-S/16 .* starts from model.backbone=vit_small_patch16_224.dino"):
        load_grid(write_grid(tmp_path), start="generic")


def test_start_auto_end_to_end_names_the_weights_in_results_and_headers(generic_route, tmp_path, dino_in_hub_cache, capsys):
    overrides = {o.partition("=")[0]: yaml.safe_load(o.partition("=")[2]) for o in TINY_MODEL if not o.startswith(("model.backbone=", "model.weights="))}
    overrides.update({"data.root": str(generic_route), "data.radius_m": 1.5, "cache.descriptors_dir": str(tmp_path / "cache")})
    path = start_grid(tmp_path, overrides)
    assert main(["grid", str(path), "--start", "auto"]) == 0
    banner = [line for line in capsys.readouterr().err.splitlines() if line.startswith("start: ")]
    assert len(banner) == 1 and "DINO ViT-S/16 is in the hub cache" in banner[0]
    results = pd.read_csv(tmp_path / "reports" / "results.csv", skiprows=1).set_index("cell")
    assert results["weights"].to_dict() == {"route__gem": "timm:dino", "route__random": "random init"}
    assert results.loc["route__gem", "config_hash"] == load_grid(path, start="dino").cells[0].config_hash
    md = (tmp_path / "reports" / "table1.md").read_text().splitlines()
    assert md[0] == f"<!-- Generated by `adapt grid {path} --start dino`; do not edit by hand. -->"
    assert md[5].startswith("Started from DINO ViT-S/16 (`--start dino`: configs/backbones/dino_vits16.yaml; ")
    assert md[5].endswith("Backbone weights (column `weights` of the CSV): timm:dino, random init.")
    assert f"% {md[5]}" in (tmp_path / "reports" / "table1.tex").read_text()
    meta = json.loads((tmp_path / "runs" / "route__gem" / "meta.json").read_text())
    assert meta["command"].endswith("--start dino --only route__gem")
