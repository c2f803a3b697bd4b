"""``adapt report``: tables say what they hold and name each row's run and regime; a missing
run dir is a one-line error."""

from __future__ import annotations

import json

import pandas as pd

from adapt.cli import main
from adapt.reports.tables import recall_rows, recall_title


def _run(root, name: str, regime: str, split: str = "test"):
    run = root / name
    run.mkdir(parents=True)
    metrics = {
        "name": name,
        "backbone": "vit_s",
        "weights": "random init",
        "head": "gem",
        "database": "day",
        "regime": regime,
        "split": split,
        "queries": {"night": {"R@1": 0.5, "R@5": 0.75, "queries": 4}},
    }
    (run / "metrics.json").write_text(json.dumps(metrics))
    return run


def test_rows_name_their_run_and_regime_and_the_title_what_the_table_holds(tmp_path):
    runs = [_run(tmp_path, "a", "none"), _run(tmp_path, "b", "joint"), _run(tmp_path, "c", "head")]
    df = recall_rows(runs)
    assert list(df.columns[:2]) == ["run", "regime"] and list(df["run"]) == ["a", "b", "c"]
    assert list(df["regime"]) == ["none", "joint", "head"] and set(df["split"]) == {"test"}
    assert recall_title(df) == "Recall@K of 3 runs (regimes head, joint, none), test blocks"
    assert recall_title(recall_rows(runs[:1])) == "Recall@K of 1 run (off the shelf), test blocks"


def test_report_writes_the_title_and_columns(tmp_path, capsys):
    runs = [_run(tmp_path, "a", "none", "all"), _run(tmp_path, "b", "joint", "all")]
    assert main(["report", *map(str, runs), "--out", str(tmp_path / "t")]) == 0
    md = (tmp_path / "t.md").read_text()
    assert "# Recall@K of 2 runs (regimes joint, none), all blocks" in md
    assert list(pd.read_csv(tmp_path / "t.csv")["run"]) == ["a", "b"]
    assert main(["report", str(runs[0]), "--out", str(tmp_path / "u"), "--title", "Mine"]) == 0
    assert "# Mine\n" in (tmp_path / "u.md").read_text()


def test_report_of_a_missing_run_dir_is_one_line(tmp_path, capsys):
    assert main(["report", str(tmp_path / "absent"), "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"adapt: error: {tmp_path / 'absent'}: run directory not found"]
    assert not (tmp_path / "t.md").exists()


def test_report_keeps_the_suffix_the_user_typed_and_overwrites_no_other_report(tmp_path, capsys):
    runs = [_run(tmp_path, "a", "none"), _run(tmp_path, "b", "joint")]
    assert main(["report", str(runs[0]), "--out", str(tmp_path / "table")]) == 0
    first = {n: (tmp_path / n).read_text() for n in ("table.md", "table.csv")}
    assert main(["report", *map(str, runs), "--out", str(tmp_path / "table.v2")]) == 0
    assert {n: (tmp_path / n).read_text() for n in first} == first
    assert list(pd.read_csv(tmp_path / "table.v2.csv")["run"]) == ["a", "b"]
    assert "# Recall@K of 2 runs" in (tmp_path / "table.v2.md").read_text()
    assert capsys.readouterr().out.rstrip().endswith(f"tables in {tmp_path / 'table.v2.md'} and {tmp_path / 'table.v2.csv'}")
    # its own suffix names the same pair
    assert main(["report", str(runs[1]), "--out", str(tmp_path / "table.csv")]) == 0
    assert list(pd.read_csv(tmp_path / "table.csv")["run"]) == ["b"] and "| b " in (tmp_path / "table.md").read_text()
    assert not (tmp_path / "table.csv.md").exists()


def test_report_into_a_folder_or_onto_one_is_one_line_and_writes_nothing(tmp_path, capsys):
    run = _run(tmp_path, "a", "none")
    (tmp_path / "t.md").mkdir()
    for out, why in ((tmp_path, "is a folder; give a file name"), (tmp_path / "t", "t.md is a folder; give a file name")):
        assert main(["report", str(run), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("adapt: error: --out: ") and err[0].endswith(why), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "t.md"] and not any((tmp_path / "t.md").iterdir())
