"""Runs are never lost or mixed: a refused rerun changes nothing, a run dir's outputs belong to
its config.yaml, and what a killed command left half-written is cleared at the next start."""

from __future__ import annotations

import json
import re

import pandas as pd
import pytest

import adapt.commands.eval
from adapt.cli import main
from adapt.commands.fit import fit
from adapt.commands.runs import SUPERSEDED, prepare_run_dir
from adapt.config import load_config
from adapt.errors import DataError
from adapt.routes.store import RouteStore
from adapt.training import loop
from adapt.utils.lock import LOCK_NAME
from tests.conftest import TINY_MODEL, place_image, write_image
from tests.hardening.conftest import tree_of
from tests.training.conftest import train_args


def _files(run_dir):
    """The run dir as a reader sees it (the lock file only records who last held it)."""
    return {k: v for k, v in tree_of(run_dir).items() if k != LOCK_NAME}


def _eval(root, tmp_path, *extra):
    return ["eval", f"data.root={root}", f"out_dir={tmp_path / 'runs'}", "name=e", "cache.descriptors_dir=", *TINY_MODEL, *extra]


def test_refused_rerun_changes_nothing_and_the_run_still_resumes(train_route, tmp_path, monkeypatch, capsys):
    args = train_args(train_route, tmp_path, "x", "train.regime=joint", "head.name=salad", "train.checkpoint_every=1")
    real, calls = loop.retrieval_loss, {"n": 0}

    def interrupted(*a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(loop, "retrieval_loss", interrupted)
    with pytest.raises(KeyboardInterrupt):
        fit(load_config(None, args))
    monkeypatch.setattr(loop, "retrieval_loss", real)
    run_dir = tmp_path / "x"
    before = _files(run_dir)
    capsys.readouterr()
    assert main(["train", *args, "optim.lr=0.001"]) == 2
    # the random-init banner of model.weights=none comes first; the refusal is one line
    err = [line for line in capsys.readouterr().err.strip().splitlines() if line.startswith("adapt: error")]
    assert len(err) == 1 and "holds a run of another config; resume it with `adapt train --resume" in err[0]
    assert _files(run_dir) == before
    # what a kill mid-write leaves, cleared when the same run starts again
    (run_dir / "checkpoints" / ".last.pt.k1ll3d.tmp").write_bytes(b"half a checkpoint")
    (run_dir / "checkpoints" / "unconfirmed.pt").write_bytes(b"not confirmed")
    (run_dir / ".metrics.json.abc123.tmp").write_text("{")
    assert main(["train", "--resume", str(run_dir)]) == 0
    assert json.loads((run_dir / "metrics.json").read_text())["queries"]
    left = {p.name for p in run_dir.rglob("*")}
    assert not {".last.pt.k1ll3d.tmp", "unconfirmed.pt", ".metrics.json.abc123.tmp"} & left
    # --overwrite: the other config's run, its checkpoint too, moves aside and a fresh run starts
    finished = {n: (run_dir / n).read_bytes() for n in ("config.yaml", "metrics.json", "model.pt")}
    assert main(["train", *args, "optim.lr=0.001", "--overwrite"]) == 0
    assert {n: (run_dir / SUPERSEDED / n).read_bytes() for n in finished} == finished
    assert (run_dir / SUPERSEDED / "checkpoints" / "last.pt").is_file()
    assert "lr: 0.001" in (run_dir / "config.yaml").read_text()
    assert json.loads((run_dir / "metrics.json").read_text())["queries"]


def test_a_new_config_is_refused_without_overwrite_and_moves_the_old_results_aside_with_it(generic_route, tmp_path, monkeypatch, capsys):
    """Refused, the run dir stays as it was; with --overwrite, a failing eval of another
    config leaves no old metrics beside its config.yaml."""
    assert main(_eval(generic_route, tmp_path)) == 0
    run_dir = tmp_path / "runs" / "e"
    before = _files(run_dir)
    capsys.readouterr()
    assert main(_eval(generic_route, tmp_path, "head.name=cls")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{run_dir} holds a run of another config" in err[0] and "--overwrite" in err[0]
    assert _files(run_dir) == before
    # the same config reruns in place, nothing moved aside
    assert main(_eval(generic_route, tmp_path)) == 0
    assert not (run_dir / SUPERSEDED).exists()
    old = {n: (run_dir / n).read_bytes() for n in ("config.yaml", "metrics.json", "per_query.jsonl")}

    def fails(*a, **k):
        raise DataError("the evaluation failed")

    monkeypatch.setattr(adapt.commands.eval, "evaluate", fails)
    assert main([*_eval(generic_route, tmp_path, "head.name=cls"), "--overwrite"]) == 2
    assert "name: cls" in (run_dir / "config.yaml").read_text()
    assert not (run_dir / "metrics.json").exists() and not (run_dir / "per_query.jsonl").exists()
    assert {n: (run_dir / SUPERSEDED / n).read_bytes() for n in old} == old


def test_report_of_a_run_whose_config_no_longer_matches_says_so(generic_route, tmp_path, capsys):
    assert main(_eval(generic_route, tmp_path)) == 0
    run_dir = tmp_path / "runs" / "e"
    assert main(["report", str(run_dir), "--out", str(tmp_path / "t")]) == 0
    config = run_dir / "config.yaml"
    config.write_text(config.read_text().replace("name: gem", "name: cls"))
    capsys.readouterr()
    assert main(["report", str(run_dir), "--out", str(tmp_path / "t2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"adapt: error: {run_dir}: metrics.json is the result of another config than its config.yaml "
        "(head: 'gem' in metrics.json, head.name: 'cls' in config.yaml); rerun it"
    ]
    assert not (tmp_path / "t2.md").exists()
    # a setting that metrics.json does not record differs: the hashes say it
    config.write_text(config.read_text().replace("name: cls", "name: gem").replace("seed: 0", "seed: 1"))
    assert main(["report", str(run_dir), "--out", str(tmp_path / "t2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(r"\(config sha1 [0-9a-f]{12} in metrics.json, [0-9a-f]{12} of config.yaml\); rerun it$", err[0]), err


def test_a_result_beside_another_config_is_never_reported(generic_route, tmp_path, capsys):
    """metrics.json of another run, copied in with its config sha1 removed (or written before
    adapt hashed configs), is refused by report and inspect: a table would print it as the
    result of the config beside it. A whole run copied, config.yaml with it, is reported."""
    assert main(_eval(generic_route, tmp_path)) == 0
    assert main([*_eval(generic_route, tmp_path, "head.name=cls")[:-1], "name=c"]) == 0
    run_dir, other = tmp_path / "runs" / "e", tmp_path / "runs" / "c"
    metrics = json.loads((other / "metrics.json").read_text())
    del metrics["config_sha1"]
    (run_dir / "metrics.json").write_text(json.dumps(metrics))
    capsys.readouterr()
    why = "metrics.json is the result of another config than its config.yaml (name: 'c' in metrics.json, name: 'e' in config.yaml); rerun it"
    assert main(["report", str(other), str(run_dir), "--out", str(tmp_path / "t")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"adapt: error: {run_dir}: {why}"]
    assert main(["inspect", str(run_dir), "--out", str(tmp_path / "x.rrd")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"adapt: error: {run_dir}: {why}"]
    # its own result without the hash: nothing shows which config it is of
    metrics.update(name="e", head="gem")
    (run_dir / "metrics.json").write_text(json.dumps(metrics))
    assert main(["report", str(run_dir), "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "metrics.json records no config_sha1" in err[0] and str(run_dir) in err[0]
    assert not any(tmp_path.glob("t.*")) and not (tmp_path / "x.rrd").exists()
    for name in ("config.yaml", "metrics.json"):
        (run_dir / name).write_bytes((other / name).read_bytes())
    assert main(["report", str(run_dir), "--out", str(tmp_path / "t")]) == 0
    assert set(pd.read_csv(tmp_path / "t.csv")["run"]) == {"c"}


def test_eval_refuses_a_training_run_dir(tmp_path, capsys):
    run_dir = tmp_path / "runs" / "t"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "last.pt").write_bytes(b"a training run's state")
    (run_dir / "config.yaml").write_text("name: t\n")
    before = _files(run_dir)
    assert main(["eval", f"out_dir={tmp_path / 'runs'}", "name=t", *TINY_MODEL]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds a training run" in err[0] and "--overwrite" in err[0]
    assert _files(run_dir) == before


def test_a_run_start_removes_orphaned_temp_files_only(tmp_path):
    run_dir = tmp_path / "runs" / "x"
    (run_dir / "checkpoints").mkdir(parents=True)
    orphans = [run_dir / ".config.yaml.q1w2e3.tmp", run_dir / "checkpoints" / ".last.pt.r4t5y6.tmp"]
    kept = [run_dir / "notes.tmp", run_dir / "checkpoints" / "last.pt"]
    for p in orphans + kept:
        p.write_text("x")
    prepare_run_dir(load_config(None, [f"out_dir={tmp_path / 'runs'}", "name=x"]), ["adapt"])
    assert not any(p.exists() for p in orphans) and all(p.exists() for p in kept)


def test_a_route_command_clears_what_a_killed_one_left_in_staging(tmp_path, capsys):
    root = tmp_path / "routes"
    for i in range(3):
        write_image(tmp_path / "src" / f"{i:06d}.jpg", place_image(i, size=(16, 16)))
    half = root / "r" / ".staging" / "tmpk1ll3d"
    write_image(half / "frames" / "000000.jpg", place_image(0, size=(16, 16)))
    (root / "r" / ".staging" / "tmpempty").mkdir()
    assert main(["route", "ingest", str(tmp_path / "src"), "--route", "r", "--root", str(root)]) == 0
    assert list((root / "r" / ".staging").iterdir()) == []
    assert RouteStore(root, "r").traversal_names() == ["src"]
