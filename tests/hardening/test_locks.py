"""One writer per run dir and per route: while another process holds the lock, every writing
command fails at once with one line naming the holder's PID, and writes nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from adapt.cli import main
from adapt.utils.lock import LOCK_NAME, Busy, exclusive
from adapt.utils.paths import REPO_ROOT
from tests.conftest import TINY_MODEL, place_image, write_image
from tests.hardening.conftest import tree_of
from tests.training.conftest import train_args


@pytest.fixture
def route(tmp_path):
    """Route ``r`` with one ingested traversal and a frames folder to ingest."""
    trav = tmp_path / "routes" / "r" / "traversals" / "day"
    for i in range(3):
        write_image(trav / "frames" / f"{i:06d}.jpg", place_image(i, size=(16, 16)))
        write_image(tmp_path / "src" / f"{i:06d}.jpg", place_image(i, size=(16, 16)))
    (trav / "timestamps.csv").write_text("frame,t\n" + "".join(f"{i:06d}.jpg,{i}.0\n" for i in range(3)))
    (trav / "meta.json").write_text(json.dumps({"name": "day", "frames": 3, "frame_rate_hz": 1.0}))
    return tmp_path


def _grid(tmp_path):
    (tmp_path / "base.yaml").write_text("{}\n")
    path = tmp_path / "g.yaml"
    path.write_text(
        json.dumps(
            {
                "base": "base.yaml",
                "out_dir": str(tmp_path / "runs"),
                "report_dir": str(tmp_path / "reports"),
                "axes": {"setting": {"gem": {"overrides": {"head.name": "gem"}}}},
            }
        )
    )
    return str(path)


# command -> (the folder it locks, its argv), relative to the ``route`` fixture's tmp_path
CASES = {
    "train": ("runs/x", lambda t: ["train", *train_args(t / "routes", t / "runs", "x")]),
    "eval": ("runs/x", lambda t: ["eval", f"out_dir={t / 'runs'}", "name=x", *TINY_MODEL]),
    "pretrain": ("runs/x", lambda t: ["pretrain", f"out_dir={t / 'runs'}", "name=x", "train.regime=backbone", "pretrain.val_root=v", *TINY_MODEL]),
    "grid cell": ("runs/gem", lambda t: ["grid", _grid(t)]),
    "route ingest": ("routes/r", lambda t: ["route", "ingest", str(t / "src"), "--route", "r", "--root", str(t / "routes")]),
    "route adapt": ("routes/r", lambda t: ["route", "adapt", "--root", str(t / "routes"), "r", *TINY_MODEL]),
    "route map": ("routes/r", lambda t: ["route", "map", "r", "--traversal", "day", "--root", str(t / "routes")]),
}


@pytest.mark.parametrize("command", list(CASES))
def test_a_held_lock_stops_every_writer_at_once(route, hold, capsys, command):
    folder, argv = CASES[command]
    args = argv(route)  # the grid case writes its grid file here, before the snapshot
    with hold(route / folder) as holder:
        before = tree_of(route)
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"PID {holder.pid}" in err[0] and str(route / folder) in err[0]
        assert tree_of(route) == before


def test_second_cli_process_fails_naming_the_first(train_route, tmp_path):
    """The lock taken by this process (a running ``adapt train``) stops ``adapt train`` in a
    subprocess before it writes anything; once released, the lock file names the next holder."""
    run_dir = tmp_path / "runs" / "x"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    argv = [sys.executable, "-m", "adapt", "train", *train_args(train_route, tmp_path / "runs", "x")]
    with exclusive(run_dir):
        proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
        assert sorted(p.name for p in run_dir.iterdir()) == [LOCK_NAME]
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("adapt: error:")]
    assert len(lines) == 1 and f"PID {os.getpid()}" in lines[0]


def test_a_killed_holder_releases_the_lock(tmp_path, hold):
    with hold(tmp_path / "run") as holder:
        with pytest.raises(Busy, match=f"PID {holder.pid}"):
            with exclusive(tmp_path / "run"):
                pass
        holder.kill()
        holder.wait()
        with exclusive(tmp_path / "run"):
            assert (tmp_path / "run" / LOCK_NAME).read_text().strip() == str(os.getpid())


def test_the_holder_may_lock_again_but_not_a_moved_folder(tmp_path, hold):
    run = tmp_path / "run"
    with exclusive(run):
        with exclusive(run):  # a grid cell's fit inside the grid's hold
            pass
        run.rename(tmp_path / "aside")  # the lock moves with the folder it was in
        with exclusive(run):
            assert (run / LOCK_NAME).is_file()
        with hold(run):  # released on leaving the inner block
            with pytest.raises(Busy):
                with exclusive(run):
                    pass


def test_a_folder_the_lock_created_goes_again_unless_written_to(tmp_path):
    with exclusive(tmp_path / "runs" / "failed"):
        pass  # a command that stopped before its first write
    assert not (tmp_path / "runs").exists()
    with exclusive(tmp_path / "runs" / "ran"):
        (tmp_path / "runs" / "ran" / "config.yaml").write_text("name: ran\n")
    assert sorted(p.name for p in (tmp_path / "runs" / "ran").iterdir()) == [LOCK_NAME, "config.yaml"]
    (tmp_path / "old").mkdir()
    with exclusive(tmp_path / "old"):
        pass
    assert (tmp_path / "old" / LOCK_NAME).is_file()  # an existing folder keeps its lock file
