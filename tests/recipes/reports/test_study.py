"""The study's verdicts: paired measurements against naive sums, the verdict rules, the report."""

import itertools
import json

import numpy as np
import pytest
import yaml

from adapt.recipes.grid import load_grid
from adapt.recipes.reports.study import measure, monitor_curves, overall, verdict
from adapt.recipes.reports.study_report import write_study_report

QUERIES = list(range(12))
# queries right at rank 1, per setting and seed: ids below the number
RIGHT = {
    "gem_random": (2, 2, 2), "gem_none": (5, 5, 5), "gem_video": (10, 9, 11), "gem_image": (10, 9, 11),
    "salad_frozen": (4, 4, 4), "crisalad_frozen": (4, 4, 4), "salad_joint": (12, 12, 11),
}
REGIMES = {"gem_random": "none", "gem_none": "none", "gem_video": "backbone", "gem_image": "backbone",
           "salad_frozen": "head", "crisalad_frozen": "head", "salad_joint": "joint"}


def make_grid(tmp_path):
    (tmp_path / "base.yaml").write_text("data:\n  queries: [day_offset, night]\n")
    spec = {
        "base": "base.yaml", "out_dir": str(tmp_path / "runs"), "report_dir": str(tmp_path / "reports"),
        "axes": {
            "dataset": {"synth": {"dataset": "world"}},
            "setting": {s: {"features": s, "overrides": {"train.regime": r}} for s, r in REGIMES.items()},
            "seed": {"key": "seed", "values": [0, 1, 2]},
        },
        "tables": {"t": {"rows": ["features"]}},
    }
    (tmp_path / "study.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    grid = load_grid(tmp_path / "study.yaml")
    for cell in grid.cells:
        setting, seed = cell.id.split("__")[1], cell.cfg.seed
        cell.run_dir.mkdir(parents=True)
        rows = [{"query_traversal": q, "query_id": i, "top_correct": [i < RIGHT[setting][seed]]} for q in ("day_offset", "night") for i in QUERIES]
        (cell.run_dir / "per_query.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        recall = {q: {"R@1": RIGHT[setting][seed] / len(QUERIES)} for q in ("day_offset", "night")}
        (cell.run_dir / "metrics.json").write_text(json.dumps({"queries": recall}))
        if REGIMES[setting] != "none":
            # R@1 rising from the baseline's 5/12 to the final value over 3 monitor rows
            final = RIGHT[setting][seed] / 12
            monitor = [{"global_step": s, "R@1/gem/day_offset": 5 / 12 + (final - 5 / 12) * s / 64, "R@1/gem/night": 0.1} for s in (0, 32, 64)]
            (cell.run_dir / "monitor.jsonl").write_text("".join(json.dumps(r) + "\n" for r in monitor))
            log = [{"stage": "x", "step": s, "global_step": s + 1, "loss": 5.0 - s / 32} for s in range(64)]
            (cell.run_dir / "train_log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in log))
    return grid


def naive(a, b):
    """ΔR@1, per-seed std and the exact sign-flip p over every assignment of signs."""
    diff = [sum((i < RIGHT[a][s]) - (i < RIGHT[b][s]) for s in range(3)) / 3 for i in QUERIES]
    per_seed = [(RIGHT[a][s] - RIGHT[b][s]) / len(QUERIES) for s in range(3)]
    observed = abs(sum(diff) / len(diff))
    flips = [abs(sum(x * d for x, d in zip(signs, diff)) / len(diff)) for signs in itertools.product((-1, 1), repeat=len(diff))]
    return sum(diff) / len(diff), float(np.std(per_seed, ddof=1)), sum(f >= observed - 1e-12 for f in flips) / len(flips)


@pytest.mark.parametrize("a, b", [("gem_video", "gem_none"), ("salad_frozen", "gem_none"), ("salad_joint", "salad_frozen"), ("gem_none", "gem_random")])
def test_measure_matches_naive_sums_and_the_exact_sign_flip(tmp_path, a, b):
    grid = make_grid(tmp_path)
    m = measure(grid, (a,), (b,), "day_offset", rounds=50_000)
    delta, std, p = naive(a, b)
    assert m["delta"] == pytest.approx(delta) and m["std"] == pytest.approx(std, abs=1e-12)
    assert m["p"] == pytest.approx(p, abs=0.01)
    assert (m["seeds"], m["queries"]) == (3, 12)
    assert m["r1_a"] == pytest.approx(np.mean(RIGHT[a]) / 12) and m["r1_b"] == pytest.approx(np.mean(RIGHT[b]) / 12)


def test_measure_needs_finished_cells_on_both_sides(tmp_path):
    grid = make_grid(tmp_path)
    assert measure(grid, ("no_such_setting",), ("gem_none",), "night") is None


@pytest.mark.parametrize("expect, delta, p, out", [
    ("greater", 0.1, 0.01, "reproduced"), ("greater", -0.1, 0.01, "not reproduced"), ("greater", 0.0, 0.01, "not reproduced"),
    ("greater", 0.1, 0.2, "inconclusive"), ("less", -0.1, 0.01, "reproduced"), ("less", 0.1, 0.01, "not reproduced"),
    ("less", -0.1, 0.5, "inconclusive"), ("no_gain", 0.1, 0.01, "not reproduced"), ("no_gain", 0.1, 0.3, "reproduced"),
    ("no_gain", -0.2, 0.001, "reproduced"),
])
def test_verdict_rules(expect, delta, p, out):
    assert verdict(expect, delta, p) == out


def test_overall_needs_every_measurement():
    assert overall(["reproduced", "reproduced"]) == "reproduced"
    assert overall(["not reproduced"] * 2) == "not reproduced"
    assert overall(["reproduced", "inconclusive"]) == overall(["reproduced", "not reproduced"]) == overall([]) == "inconclusive"


def test_monitor_curves_average_the_seeds(tmp_path):
    grid = make_grid(tmp_path)
    curves = monitor_curves(grid, {"in-context GeM": ("gem_video",)})
    end = curves[(curves["query"] == "day_offset") & (curves["global_step"] == 64)]
    assert end["mean"].item() == pytest.approx(np.mean(RIGHT["gem_video"]) / 12)
    assert end["std"].item() == pytest.approx(np.std(np.array(RIGHT["gem_video"]) / 12, ddof=1))
    assert sorted(set(curves["global_step"])) == [0, 32, 64]


def test_report_states_each_finding_with_its_verdict_and_figures(tmp_path):
    grid = make_grid(tmp_path)
    out = tmp_path / "study"
    text = write_study_report({"target": grid}, out, "python experiments/study_report.py").read_text()
    assert text.startswith("<!-- Generated by `python experiments/study_report.py`")
    # the base starts from timm's DINO ViT-S/16 (the dino start), which has no model card here
    assert "- generic backbone: `vit_small_patch16_224.dino`, timm's pretrained weights through the Hugging Face hub cache (model.weights=auto)" in text
    verdicts = {int(line.split("|")[1]): line.split("|")[3].strip() for line in text.splitlines() if line.startswith("| ") and line.split("|")[1].strip().isdigit() and len(line.split("|")) == 5}
    # 1: in-context GeM +0.4 on both queries; 2: frozen heads -0.08, not significant on 12 queries;
    # 3: joint beats frozen and off-the-shelf; 4 and 5: identical settings, no gain
    assert verdicts == {1: "reproduced", 2: "inconclusive", 3: "reproduced", 4: "reproduced", 5: "reproduced"}
    delta, std, p = naive("gem_video", "gem_none")
    assert f"| {delta:+.3f} ± {std:.3f} | {p:.3g}"[:18] in text
    # the pretraining check: generic against random init, with the bar
    line = next(line for line in text.splitlines() if line.startswith("| target (seed 0) | day_offset"))
    assert line.split("|")[-2].strip() == "yes"  # +0.25 >= +0.15
    for png in ("target_curves.png",):
        assert (out / png).is_file() and f"]({png})" in text
