"""The study's verdicts: measurements from run dirs, the claim and counter tests with Holm, the
verdict rules, chance, and the report."""

import json
import re

import numpy as np
import pytest
import yaml

from adapt.commands.grid import load_grid
from adapt.evaluation.stats import Effect, holm, paired_effect
from adapt.reports.study_report import monitor_curves, write_study_report
from adapt.reports.study_verdicts import MARGIN, Comparison, Finding, claim_and_counter, finding_rows, measure, overall, verdict

QUERIES = list(range(40))
SEEDS = (0, 1, 2, 3, 4)
# per setting and seed, how many queries are right at rank 1 (those whose rank in a fixed
# shuffle of the route is below the number: scattered along it, not one block), and on night
# how many (every setting near chance there)
RIGHT = {
    "gem_random": (4, 4, 4, 4, 4),
    "gem_none": (12, 12, 12, 12, 12),
    "gem_video": (30, 28, 31, 29, 30),
    "gem_image": (30, 28, 31, 29, 30),
    "salad_frozen": (10, 11, 9, 10, 12),
    "crisalad_frozen": (10, 11, 9, 10, 12),
    "salad_joint": (38, 37, 39, 38, 36),
}
NIGHT = 2
REGIMES = {
    "gem_random": "none",
    "gem_none": "none",
    "gem_video": "backbone",
    "gem_image": "backbone",
    "salad_frozen": "head",
    "crisalad_frozen": "head",
    "salad_joint": "joint",
}
CHANCE = {"R@1": 0.05, "R@1 band": 0.12}


ORDER = np.random.default_rng(0).permutation(len(QUERIES))


def right(setting, seed, query, network):
    n = NIGHT if query == "night" else RIGHT[setting][SEEDS.index(seed)]
    # the EMA teacher lags: two queries fewer than the student
    return n - 2 if network == "teacher" and query != "night" else n


def correct(i, setting, seed, query, network):
    return bool(ORDER[i] < right(setting, seed, query, network))


def write_rows(path, setting, seed, network):
    rows = [
        {"query_traversal": q, "query_id": i, "top_correct": [correct(i, setting, seed, q, network)], "positive_ids": [i], "database": "day"}
        for q in ("day_offset", "night")
        for i in QUERIES
    ]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def make_grid(tmp_path):
    (tmp_path / "base.yaml").write_text("data:\n  queries: [day_offset, night]\n")
    spec = {
        "base": "base.yaml",
        "out_dir": str(tmp_path / "runs"),
        "report_dir": str(tmp_path / "reports"),
        "axes": {
            "dataset": {"synth": {"dataset": "world"}},
            "setting": {s: {"features": s, "overrides": {"train.regime": r}} for s, r in REGIMES.items()},
            "seed": {"key": "seed", "values": list(SEEDS)},
        },
        "tables": {"t": {"rows": ["features"]}},
    }
    (tmp_path / "study.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    grid = load_grid(tmp_path / "study.yaml")
    for cell in grid.cells:
        setting, seed = cell.id.split("__")[1], cell.cfg.seed
        regime = REGIMES[setting]
        cell.run_dir.mkdir(parents=True)
        network = "teacher" if regime == "backbone" else "student"
        write_rows(cell.run_dir / "per_query.jsonl", setting, seed, network)
        if regime in ("backbone", "joint"):
            other = "student" if network == "teacher" else "teacher"
            write_rows(cell.run_dir / f"per_query.{other}.jsonl", setting, seed, other)
        recall = {
            q: {"R@1": right(setting, seed, q, network) / len(QUERIES), "queries": len(QUERIES), "database_size": 40, "chance": CHANCE}
            for q in ("day_offset", "night")
        }
        steps = {"none": 0, "backbone": 0, "head": 160, "joint": 160}[regime]
        (cell.run_dir / "metrics.json").write_text(json.dumps({"queries": recall, "network": network, "retrieval_steps": steps}))
        if regime != "none":
            final = RIGHT[setting][SEEDS.index(seed)] / len(QUERIES)
            monitor = [{"global_step": s, "R@1/gem/day_offset": 0.3 + (final - 0.3) * s / 64, "R@1/gem/night": 0.05} for s in (0, 32, 64)]
            (cell.run_dir / "monitor.jsonl").write_text("".join(json.dumps(r) + "\n" for r in monitor))
            log = [{"stage": "x", "step": s, "global_step": s + 1, "loss": 5.0 - s / 32} for s in range(64)]
            (cell.run_dir / "train_log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in log))
    return grid


def matrix(setting, query="day_offset", network="student"):
    return np.array([[float(correct(i, setting, s, query, network)) for i in QUERIES] for s in SEEDS])


@pytest.mark.parametrize(
    "a, b, network",
    [
        ("gem_video", "gem_none", None),
        ("salad_frozen", "gem_video", None),
        ("salad_joint", "gem_video", "student"),
        ("salad_joint", "gem_video", "teacher"),
        ("gem_none", "gem_random", None),
    ],
)
def test_measure_reads_the_runs_of_both_sides(tmp_path, a, b, network):
    grid = make_grid(tmp_path)
    m = measure(grid, (a,), (b,), "day_offset", network)
    net_a = network or ("teacher" if REGIMES[a] == "backbone" else "student")
    net_b = network or ("teacher" if REGIMES[b] == "backbone" else "student")
    want = paired_effect(matrix(a, network=net_a), matrix(b, network=net_b))
    assert m["effect"] == want and m["networks"] == (net_a, net_b)
    assert (m["seeds"], m["queries"]) == ((5, 5), 40) and m["ci"] == want.ci()
    assert (m["chance"], m["band"]) == (0.05, 0.12) and not m["at_chance"]
    assert m["steps"] == ({"none": 0, "backbone": 0, "head": 160, "joint": 160}[REGIMES[a]], {"none": 0, "backbone": 0, "head": 160, "joint": 160}[REGIMES[b]])


def test_both_sides_in_the_chance_band_are_at_chance(tmp_path):
    m = measure(make_grid(tmp_path), ("salad_joint",), ("gem_none",), "night")
    assert m["at_chance"] and m["r1_a"] == m["r1_b"] == NIGHT / 40


def test_measure_needs_finished_cells_on_both_sides(tmp_path):
    grid = make_grid(tmp_path)
    assert measure(grid, ("no_such_setting",), ("gem_none",), "night") is None
    # frozen SALAD has no teacher: nothing to compare teacher against teacher
    assert measure(grid, ("salad_frozen",), ("gem_video",), "day_offset", "teacher") is None


def effect(delta, se=0.01):
    return Effect(delta, se, 30.0, 0.5, 0.5, 5, 5, 100, 4, 50.0)


@pytest.mark.parametrize(
    "expect, delta, out",
    [
        ("greater", 0.1, "reproduced"),
        ("greater", -0.1, "not reproduced"),
        ("greater", -0.01, "not reproduced"),
        ("greater", 0.0, "inconclusive"),  # no gain seen, but a gain of the margin is not excluded either
        ("greater", 0.012, "inconclusive"),  # above 0 and below the margin: neither test rejects at se 0.01
        ("less", -0.1, "reproduced"),
        ("less", 0.1, "not reproduced"),
        ("less", -0.012, "inconclusive"),
        ("no_gain", -0.1, "reproduced"),
        ("no_gain", 0.0, "inconclusive"),
        ("no_gain", 0.1, "not reproduced"),
    ],
)
def test_verdict_of_the_claim_and_counter_tests(expect, delta, out):
    claim, counter = claim_and_counter(expect, effect(delta))
    assert verdict(claim, counter) == out


def test_no_gain_needs_evidence_of_absence():
    # no gain observed, but a standard error that cannot exclude a gain of the margin
    wide = effect(0.0, se=0.05)
    assert verdict(*claim_and_counter("no_gain", wide)) == "inconclusive"
    narrow = effect(0.0, se=MARGIN / 4)
    assert verdict(*claim_and_counter("no_gain", narrow)) == "reproduced"
    with pytest.raises(ValueError, match="unknown expectation"):
        claim_and_counter("bigger", wide)


def test_overall_rules():
    assert overall(["reproduced", "reproduced", "at chance"]) == "reproduced"
    assert overall(["not reproduced", "inconclusive"]) == overall(["not reproduced"] * 2) == "not reproduced"
    assert overall(["reproduced", "not reproduced"]) == overall(["reproduced", "inconclusive"]) == overall([]) == "inconclusive"
    assert overall(["at chance", "at chance"]) == "at chance"


def test_holm_runs_over_every_counted_row_and_extras_count_for_nothing(tmp_path):
    grid = make_grid(tmp_path)
    findings = [
        Finding("in-context beats off the shelf", (Comparison("target", ("gem_video",), ("gem_none",), "greater", "v vs n"),)),
        Finding(
            "joint beats in-context",
            (
                Comparison("target", ("salad_joint",), ("gem_video",), "greater", "j vs v", network="student"),
                Comparison("target", ("salad_joint",), ("gem_random",), "less", "j vs r, extra", counted=False),
            ),
        ),
    ]
    rows, overalls = finding_rows(findings, {"target": grid})
    counted = [r for r in rows if r["counted"]]
    assert [(r["comparison"], r["query"]) for r in counted] == [("v vs n", "day_offset"), ("j vs v", "day_offset")]
    assert [r["p_holm"] for r in counted] == pytest.approx(holm([r["p"] for r in counted]))
    by = {(r["comparison"], r["query"]): r["verdict"] for r in rows}
    assert by["v vs n", "night"] == by["j vs v", "night"] == "at chance" and by["j vs r, extra", "day_offset"] == "extra row"
    # the extra row says the opposite of its expectation, and still changes no verdict
    assert overalls == ["reproduced", "reproduced"]


def test_monitor_curves_average_the_seeds(tmp_path):
    grid = make_grid(tmp_path)
    curves = monitor_curves(grid, {"in-context GeM": ("gem_video",)})
    end = curves[(curves["query"] == "day_offset") & (curves["global_step"] == 64)]
    assert end["mean"].item() == pytest.approx(np.mean(RIGHT["gem_video"]) / 40)
    assert end["std"].item() == pytest.approx(np.std(np.array(RIGHT["gem_video"]) / 40, ddof=1))
    assert sorted(set(curves["global_step"])) == [0, 32, 64]


def test_report_states_each_finding_with_its_verdict_and_figures(tmp_path):
    grid = make_grid(tmp_path)
    out = tmp_path / "study"
    text = write_study_report({"target": grid}, out, "python experiments/study_report.py").read_text()
    assert text.startswith("<!-- Generated by `python experiments/study_report.py`")
    # the base starts from timm's DINO ViT-S/16 (the dino start), which has no model card here
    assert "- generic backbone: `vit_small_patch16_224.dino`, timm's pretrained weights through the Hugging Face hub cache (model.weights=auto)" in text
    verdicts = {
        int(line.split("|")[1]): line.split("|")[3].strip()
        for line in text.splitlines()
        if line.startswith("| ") and line.split("|")[1].strip().isdigit() and len(line.split("|")) == 5
    }
    # 1: in-context GeM far above off the shelf; 2: frozen heads far below in-context GeM; 3: joint
    # above both; 4 and 5: identical settings, but 40 queries cannot exclude a gain of the margin
    assert verdicts == {1: "reproduced", 2: "reproduced", 3: "reproduced", 4: "inconclusive", 5: "inconclusive"}
    e = paired_effect(matrix("gem_video", network="teacher"), matrix("gem_none"))
    lo, hi = e.ci()
    assert f"| {e.delta:+.3f} [{lo:+.3f}, {hi:+.3f}] |" in text
    assert f"the margin δ = {MARGIN}" in text and "p Holm" in text and "MDE" in text and "chance R@1 (band)" in text
    # night is at chance for every setting: reported, counted for nothing
    assert all(line.split("|")[-2].strip() == "at chance" for line in text.splitlines() if "| night |" in line and "vs" in line)
    line = next(line for line in text.splitlines() if line.startswith("| target (seed 0) | day_offset"))
    assert line.split("|")[-2].strip() == "yes"  # 12/40 - 4/40 = +0.20 against the +0.15 bar
    assert (out / "target_curves.png").is_file() and "](target_curves.png)" in text


def test_a_regenerated_report_says_which_verdicts_moved_and_what_decided_them(tmp_path):
    grid = make_grid(tmp_path)
    out = tmp_path / "study"
    first = write_study_report({"target": grid}, out, "python experiments/study_report.py").read_text()
    assert "## Verdicts against the report this one replaced\n\nNo previous report: nothing to compare." in first
    # the report it replaces said finding 4 was reproduced, under another name
    readme = out / "README.md"
    old = re.sub(r"^\| 4 \| (.+) \| inconclusive \|$", r"| 4 | CriSALAD gains nothing | reproduced |", readme.read_text(), flags=re.M)
    readme.write_text(old)
    text = write_study_report({"target": grid}, out, "python experiments/study_report.py").read_text()
    section = text.split("## Verdicts against the report this one replaced")[1].split("## Measurements")[0]
    assert "1 of 5 verdicts changed." in section
    rows = {line.split(" | ")[0]: line for line in section.splitlines() if line.startswith("| ") and line[2].isdigit()}
    assert rows["| 4"].startswith("| 4 | reproduced (was: CriSALAD gains nothing) | inconclusive | none of its 1 counted comparisons is decisive")
    # a verdict that held names the comparisons that decided it, with their adjusted p
    assert rows["| 1"].startswith("| 1 | reproduced | reproduced | ") and "on day_offset (ΔR@1 +" in rows["| 1"] and "p Holm" in rows["| 1"]
