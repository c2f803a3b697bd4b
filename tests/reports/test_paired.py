"""Paper tables' paired column: each row's R@1 against the baseline row, query by query."""

import json

import numpy as np
import pytest
import yaml

from adapt.commands.grid import load_grid
from adapt.errors import ConfigError
from adapt.evaluation.stats import paired_effect
from adapt.reports.paper_tables import write_reports

COMMAND = "adapt grid t.yaml"
QUERIES = list(range(10, 18))
# rank-1 outcome per (setting, seed, query traversal, query id); Z has no finished run
RIGHT = {
    ("x", 0, "night"): {10, 11, 12},
    ("x", 1, "night"): {10, 11, 13},
    ("y", 0, "night"): {10, 11, 12, 13, 14, 15},
    ("y", 1, "night"): {10, 12, 13, 14, 15, 16},
    ("x", 0, "day"): {10},
    ("x", 1, "day"): {10},
    ("y", 0, "day"): {10, 11},
    ("y", 1, "day"): {10},
}


def make_grid(tmp_path, table: dict, datasets=("a",)) -> object:
    (tmp_path / "base.yaml").write_text("data:\n  queries: [day, night]\n")
    spec = {
        "base": "base.yaml",
        "out_dir": str(tmp_path / "runs"),
        "report_dir": str(tmp_path / "reports"),
        "axes": {
            "dataset": {d: {"dataset": d.upper()} for d in datasets},
            "setting": {
                "x": {"features": "X", "adaptation": "none"},
                "y": {"features": "Y", "adaptation": "video"},
                "z": {"features": "Z", "adaptation": "video"},
            },
            "seed": {"key": "seed", "values": [0, 1]},
        },
        "tables": {"t": table},
    }
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    grid = load_grid(tmp_path / "t.yaml")
    for cell in grid.cells:
        setting, seed = cell.id.split("__")[1], cell.cfg.seed
        cell.run_dir.mkdir(parents=True)
        if setting == "z":
            continue
        rows = [{"query_traversal": q, "query_id": i, "top_correct": [i in RIGHT[setting, seed, q], False]} for q in ("day", "night") for i in QUERIES]
        (cell.run_dir / "per_query.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        recall = {q: {"R@1": sum(r["top_correct"][0] for r in rows if r["query_traversal"] == q) / len(QUERIES)} for q in ("day", "night")}
        (cell.run_dir / "metrics.json").write_text(json.dumps({"dataset": "route", "queries": recall}))
    return grid


def naive_delta_and_ci(setting, query):
    """The (seeds x queries) outcomes of the setting and of the baseline X, through the one
    paired interval (its maths is checked in tests/evaluation/test_stats.py)."""

    def matrix(s):
        return np.array([[float(i in RIGHT[s, seed, query]) for i in QUERIES] for seed in (0, 1)])

    e = paired_effect(matrix(setting), matrix("x"))
    return e.delta, e.ci()


def row(md: str, label: str) -> list[str]:
    line = next(line for line in md.splitlines() if line.startswith(f"| {label} |"))
    return [c.strip() for c in line.strip("|").split("|")]


def parse(text: str) -> tuple[float, tuple[float, float]]:
    delta, ci = text.split(" [")
    lo, hi = ci.rstrip("]").split(", ")
    return float(delta), (float(lo), float(hi))


def test_each_row_against_the_baseline_per_query_group(tmp_path):
    grid = make_grid(tmp_path, {"rows": ["features", "adaptation"], "columns": ["dataset"], "baseline": {"features": "X"}})
    write_reports(grid, COMMAND)
    md = (tmp_path / "reports" / "t.md").read_text()
    header = [c.strip() for c in next(line for line in md.splitlines() if line.startswith("| features")).strip("|").split("|")]
    assert header[-2:] == ["A (day) ΔR@1 [95% CI]", "A (night) ΔR@1 [95% CI]"]
    assert row(md, "X")[-2:] == ["baseline", "baseline"]
    assert row(md, "Z")[-2:] == ["-", "-"]
    for query, text in zip(("day", "night"), row(md, "Y")[-2:]):
        delta, ci = parse(text)
        want_delta, want_ci = naive_delta_and_ci("y", query)
        assert delta == pytest.approx(want_delta, abs=1e-3) and ci == pytest.approx(want_ci, abs=1e-3)
    assert parse(row(md, "Y")[-1])[0] == pytest.approx(0.375, abs=1e-3)  # (6 + 6 - 3 - 3) / 2 / 8
    assert "$\\Delta$R@1 vs baseline [95\\% CI]" in (tmp_path / "reports" / "t.tex").read_text()


def test_query_rows_pair_with_the_baseline_of_the_same_query(tmp_path):
    grid = make_grid(tmp_path, {"rows": ["features"], "baseline": {"features": "X"}})
    write_reports(grid, COMMAND)
    md = (tmp_path / "reports" / "t.md").read_text()
    lines = [line for line in md.splitlines() if line.startswith("| Y |")]
    by_query = {c[2].strip(): c[-2].strip() for c in (line.split("|") for line in lines)}
    assert parse(by_query["night"])[0] == pytest.approx(naive_delta_and_ci("y", "night")[0], abs=1e-3)
    assert parse(by_query["day"])[0] == pytest.approx(naive_delta_and_ci("y", "day")[0], abs=1e-3)


def test_each_dataset_row_pairs_with_its_own_datasets_baseline(tmp_path):
    grid = make_grid(tmp_path, {"rows": ["dataset", "features"], "baseline": {"features": "X"}}, datasets=("a", "b"))
    write_reports(grid, COMMAND)
    md = (tmp_path / "reports" / "t.md").read_text()
    night = [line.split("|")[-2].strip() for line in md.splitlines() if " | Y | night |" in line]
    assert len(night) == 2 and all(parse(t)[0] == pytest.approx(0.375, abs=1e-3) for t in night)


@pytest.mark.parametrize(
    "baseline, message",
    [
        ({"dataset": "A"}, "not a row label of the table"),
        ({"features": "W"}, "no cell has the labels"),
    ],
)
def test_a_baseline_that_names_no_row_fails_at_load(tmp_path, baseline, message):
    with pytest.raises(ConfigError, match=message):
        make_grid(tmp_path, {"rows": ["features", "adaptation"], "columns": ["dataset"], "baseline": baseline})
