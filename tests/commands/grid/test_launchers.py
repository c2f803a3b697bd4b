"""adapt grid --launcher slurm|submitit without a cluster: resources from the grid file and the
command line, the sbatch script they make (a fake sbatch on PATH), --status from run dirs, the
jobs file and a fake squeue, the one-line errors, the lock's file system, and the submitit
LocalExecutor path end to end (a cell preempted with USR2 requeues and resumes; a failing cell
blocks nobody). tests/commands/grid/test_slurm.py runs the same code on a real SLURM."""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest
import yaml

from adapt.cli import main
from adapt.commands.grid import load_grid
from adapt.commands.grid import resources as res
from adapt.commands.grid.launchers import CellJob, JobState, _distributed_env, cell_status, last_log_line, launch, read_jobs, statuses
from adapt.errors import ConfigError
from adapt.utils import lock
from adapt.utils.lock import exclusive, holder_here, lock_scope_problem
from adapt.utils.paths import REPO_ROOT
from tests.commands.grid.cell_doubles import preempted_once
from tests.commands.grid.test_grid import FakeRun, write_grid


def grid_of(tmp_path, axes, **changes) -> Path:
    """write_grid with ``axes`` and a table by their first label."""
    first = next(iter(next(iter(axes.values())).values()))
    label = next(k for k in first if k not in ("configs", "overrides", "resources"))
    return write_grid(tmp_path, axes=axes, tables={"t": {"rows": [label]}}, **changes)


def test_time_and_memory_take_sbatchs_forms():
    assert [res.parse_time(t) for t in (90, "90", "30:00", "1:30:00", "2-0", "1-2:30", "0-0:0:30")] == [90, 90, 30, 90, 2880, 1590, 1]
    assert [res.parse_mem(m) for m in (64, "64G", "500M", "1T", "2.5GB")] == [64.0, 64.0, 500 / 1024, 1024.0, 2.5]
    for bad, message in [
        ({"time": "soon"}, "time: expected minutes"),
        ({"mem": "lots"}, "mem: expected GB"),
        ({"nodes": 0}, "nodes: expected an integer >= 1"),
    ]:
        with pytest.raises(ConfigError, match=message):
            res.check(bad)
    with pytest.raises(ConfigError, match="a rank trains on one GPU; for 4 GPUs set tasks_per_node: 4"):
        res.check({"gpus_per_task": 4})
    with pytest.raises(ConfigError, match="resources.gpu: unknown key; valid: partition, nodes"):
        res.check({"gpu": 1})


def test_resources_map_to_sbatch_and_to_this_machine():
    r = res.resolve(
        res.check(
            {
                "partition": "gpu",
                "nodes": 2,
                "tasks_per_node": 4,
                "gpus_per_task": 1,
                "cpus_per_task": 8,
                "mem": "64G",
                "time": "4:00:00",
                "account": "vis",
                "qos": "hi",
                "sbatch": {"constraint": "a100", "exclusive": True},
                "setup": ["module load cuda"],
            }
        )
    )
    assert r.ranks == 8
    assert res.slurm_parameters(r, "g/c") == {
        "job_name": "g/c",
        "time": 240,
        "nodes": 2,
        "ntasks_per_node": 4,
        "signal_delay_s": 90,
        "partition": "gpu",
        "gpus_per_node": 4,  # every rank of a node sees its GPUs, as under torchrun
        "cpus_per_task": 8,
        "mem": "64GB",
        "account": "vis",
        "qos": "hi",
        "additional_parameters": {"constraint": "a100", "exclusive": True},
        "setup": ["module load cuda"],
    }
    assert res.slurm_parameters(res.resolve({"time": 2}), "x")["signal_delay_s"] == 30  # a short limit still gets its USR2
    assert res.local_parameters(res.resolve({"tasks_per_node": 2, "time": 10})) == {"timeout_min": 10, "tasks_per_node": 2, "signal_delay_s": 90}
    with pytest.raises(ConfigError, match="--launcher submitit runs cells on this machine, one node"):
        res.local_parameters(res.resolve({"nodes": 2}))


def test_grid_settings_and_the_command_line_layer_their_resources(tmp_path):
    axes = {
        "dataset": {"a": {"dataset": "A"}, "b": {"dataset": "B", "resources": {"time": 30, "sbatch": {"constraint": "a100"}}}},
        "seed": {"key": "seed", "values": [0]},
    }
    path = grid_of(tmp_path, axes, resources={"partition": "gpu", "time": "2:00:00", "sbatch": {"exclusive": True}})
    grid = load_grid(path)
    a, b = grid.cells
    assert a.resources == {"partition": "gpu", "time": 120, "sbatch": {"exclusive": True}}
    assert b.resources == {"partition": "gpu", "time": 30, "sbatch": {"exclusive": True, "constraint": "a100"}}
    assert "resources" not in b.labels
    # where a cell runs is not what it computes: the hash is the one without resources
    plain = load_grid(grid_of(tmp_path, {"dataset": {"a": {"dataset": "A"}, "b": {"dataset": "B"}}, "seed": {"key": "seed", "values": [0]}}))
    assert [c.config_hash for c in plain.cells] == [c.config_hash for c in grid.cells]
    cli = res.parse_assignments(["time=45", "partition=debug", "sbatch.constraint=h100", "gpus_per_task=1"])
    final = res.resolve(res.merge(b.resources, cli))
    assert (final.partition, final.time_min, final.gpus_per_task, dict(final.sbatch)) == ("debug", 45, 1, {"constraint": "h100", "exclusive": True})
    with pytest.raises(ConfigError, match=r"g.yaml: axes.dataset.b.resources.gpus: unknown key"):
        load_grid(grid_of(tmp_path, {"dataset": {"b": {"dataset": "B", "resources": {"gpus": 1}}}}))
    with pytest.raises(ConfigError, match="--resources 'time': expected KEY=VALUE"):
        res.parse_assignments(["time"])


def fake_slurm(tmp_path, monkeypatch, squeue: str = "", sbatch_error: str = "", partitions: str = "debug\ngpu") -> Path:
    """sbatch, srun, sinfo and squeue as scripts on PATH: sbatch keeps each script it is given
    in ``bin/`` and answers job 41, 42, ... (or fails with ``sbatch_error``)."""
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    scripts = {
        "sbatch": (
            f'echo "{sbatch_error}" >&2; exit 1'
            if sbatch_error
            else f'n=$(ls {bin_}/job_*.sh 2>/dev/null | wc -l); id=$((41 + n)); cp "$1" {bin_}/job_$id.sh; echo "Submitted batch job $id"'
        ),
        "srun": "exit 0",
        "sinfo": f"printf '{partitions}\\n'",
        "squeue": f"printf '{squeue}'",
    }
    for name, body in scripts.items():
        (bin_ / name).write_text(f"#!/bin/sh\n{body}\n")
        (bin_ / name).chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_}{os.pathsep}{os.environ['PATH']}")
    return bin_


def test_slurm_submits_one_job_per_pending_cell_with_its_resources(tmp_path, monkeypatch, capsys):
    bin_ = fake_slurm(tmp_path, monkeypatch, squeue="41|PENDING|0|Priority|\n")
    axes = {"dataset": {"a": {"dataset": "A"}, "b": {"dataset": "B", "resources": {"tasks_per_node": 2, "gpus_per_task": 1}}}}
    path = grid_of(tmp_path, axes, resources={"partition": "gpu", "time": 90, "mem": 16})
    grid = load_grid(path)
    FakeRun()(grid.cells[0].cfg, [])  # cell a is done already: it is not submitted
    assert main(["grid", str(path), "--launcher", "slurm", "--resources", "account=vis", "sbatch.constraint=a100"]) == 0
    out = capsys.readouterr().out
    assert "[1/2] a: done; not submitted" in out and "[2/2] b: queued (job 41)" in out and "--status" in out
    script = (bin_ / "job_41.sh").read_text()
    for flag in (
        "--partition=gpu",
        "--time=90",
        "--mem=16GB",
        "--nodes=1",
        "--ntasks-per-node=2",
        "--gpus-per-node=2",
        "--account=vis",
        "--constraint=a100",
        "--signal=USR2@90",
        "--job-name=g/b",
    ):
        assert f"#SBATCH {flag}\n" in script, flag
    assert "-m submitit.core._submit" in script
    job = read_jobs(grid)["b"]
    assert (job["job_id"], job["launcher"], job["config_hash"]) == ("41", "slurm", grid.cells[1].config_hash)
    # a second submission finds the job in the queue and leaves it there
    assert main(["grid", str(path), "--launcher", "slurm"]) == 0
    assert "[2/2] b: queued (job 41): Priority; not submitted" in capsys.readouterr().out and not (bin_ / "job_42.sh").exists()


@pytest.mark.parametrize(
    "setup, argv, message",
    [
        ("no sbatch", [], "--launcher slurm: sbatch is not on PATH (no SLURM client here)"),
        ("slurm", ["--resources", "partition=gpux"], "resources partition=gpux (cell a): no such partition; sinfo lists debug, gpu"),
        (
            "refuses",
            [],
            "sbatch refused the job of cell a: sbatch: error: Batch job submission failed: Invalid account or account/partition combination specified",
        ),
        ("no submitit", [], "adapt grid --launcher slurm needs submitit (not installed): pip install"),
        ("slurm", ["--resources", "nodes=two"], "--resources nodes: expected an integer >= 1, got 'two'"),
    ],
)
def test_bad_input_gets_one_line(tmp_path, monkeypatch, capsys, setup, argv, message):
    if setup == "no sbatch":
        monkeypatch.setenv("PATH", str(tmp_path / "nothing"))
    else:
        fake_slurm(
            tmp_path,
            monkeypatch,
            sbatch_error="sbatch: error: Batch job submission failed: Invalid account or account/partition combination specified" if setup == "refuses" else "",
        )
    if setup == "no submitit":
        monkeypatch.setitem(sys.modules, "submitit", None)
    path = grid_of(tmp_path, {"dataset": {"a": {"dataset": "A"}}})
    assert main(["grid", str(path), "--launcher", "slurm", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("adapt: error: ") and message in err, err


def test_resources_need_a_job_launcher(tmp_path, capsys):
    assert main(["grid", str(write_grid(tmp_path)), "--resources", "time=5"]) == 2
    assert "--resources is for the jobs of --launcher slurm|submitit" in capsys.readouterr().err


def test_a_mount_that_keeps_locks_per_host_is_refused(tmp_path, monkeypatch, capsys):
    mounts = "/dev/vda / ext4 rw 0 0\nsrv:/scratch /scratch nfs rw,vers=3,nolock 0 0\nsrv:/home /home nfs4 rw,local_lock=flock 0 0\n"
    mounts += "mds@tcp:/fs /lustre lustre rw,localflock 0 0\nmds@tcp:/fs2 /lus2 lustre rw,flock 0 0\nu@h:/x /mnt/ssh fuse.sshfs rw 0 0\nsrv:/ok /ok nfs4 rw,local_lock=none 0 0\n"
    problems = {p: lock_scope_problem(p, mounts) for p in ("/scratch/runs", "/home/me/runs", "/lustre/r", "/lus2/r", "/mnt/ssh/r", "/ok/r", "/tmp/r")}
    assert "with nolock: its locks stay on each host" in problems["/scratch/runs"]
    assert "local_lock=flock" in problems["/home/me/runs"] and "localflock" in problems["/lustre/r"] and "sshfs" in problems["/mnt/ssh/r"]
    assert problems["/lus2/r"] == problems["/ok/r"] == problems["/tmp/r"] == ""
    fake_slurm(tmp_path, monkeypatch)
    monkeypatch.setattr(lock, "mount_of", lambda path, mounts=None: ("/scratch", "nfs", {"rw", "nolock"}))
    assert main(["grid", str(write_grid(tmp_path)), "--launcher", "slurm"]) == 2
    err = capsys.readouterr().err
    assert "is on nfs mounted at /scratch with nolock: its locks stay on each host, so a cell could run on two nodes at once" in err


def test_the_lock_holder_is_read_without_taking_the_lock(tmp_path):
    assert holder_here(tmp_path / "run") is None
    with exclusive(tmp_path / "run"):
        assert holder_here(tmp_path / "run") == os.getpid()
        with exclusive(tmp_path / "run"):  # and it is still held: nothing was taken
            pass
    assert holder_here(tmp_path / "run") is None


def test_status_says_each_cells_state(tmp_path, monkeypatch, capsys):
    axes = {"setting": {k: {"features": k} for k in ("done", "failed", "queued", "running", "requeued", "gone", "oom", "pending", "here")}}
    path = grid_of(tmp_path, axes)
    grid = load_grid(path)
    cells = {c.id: c for c in grid.cells}
    FakeRun()(cells["done"].cfg, [])
    logs = tmp_path / "logs"
    logs.mkdir()
    jobs = {}
    for i, cid in enumerate(("failed", "queued", "running", "requeued", "gone", "oom"), 50):
        log = logs / f"{i}.err"
        jobs[cid] = {"job_id": str(i), "launcher": "slurm", "config_hash": cells[cid].config_hash, "stderr": str(log)}
        log.write_text("INFO adapt: training\nstage joint: 50%\r stage joint: 100%\nsubmitit INFO (x) - Job completed\n")
    (logs / "50.err").write_text("adapt: cell failed failed: ValueError: boom\nsubmitit INFO (x) - Exiting after successful completion\n")
    (logs / "55.err").write_text("step 3\nslurmstepd: error: Detected 1 oom-kill event(s) in StepId=55.0\n")
    cells["failed"].run_dir.mkdir(parents=True)
    (cells["failed"].run_dir / "error.json").write_text(json.dumps({"status": "failed", "error": "ValueError: boom"}))
    jobs["pending"] = {"job_id": "9", "launcher": "slurm", "config_hash": "an older config"}  # another config's job: not this cell's
    Path(jobs_file := tmp_path / "runs" / ".jobs" / "jobs.json").parent.mkdir(parents=True)
    jobs_file.write_text(json.dumps({"cells": jobs}))
    squeue = "50|COMPLETED|0|None|\n51|PENDING|0|Priority|\n52|RUNNING|0|None|\n53|PENDING|1|BeginTime|\n55|OUT_OF_MEMORY|0|OutOfMemory|\n"
    fake_slurm(tmp_path, monkeypatch, squeue=squeue)
    with exclusive(cells["here"].run_dir):
        assert main(["grid", str(path), "--status"]) == 0
    lines = capsys.readouterr().out.splitlines()
    got = {line.split()[0]: line.split(None, 1)[1] for line in lines[:-1]}
    assert got == {
        "done": "done",
        "failed": "failed (job 50): adapt: cell failed failed: ValueError: boom",
        "queued": "queued (job 51): Priority",
        "running": "running (job 52)",
        "requeued": "requeued (job 53): 1 restart(s), waiting: BeginTime",
        "gone": "failed (job 54): job ended without results: stage joint: 100%",
        "oom": "failed (job 55): job out_of_memory without results: slurmstepd: error: Detected 1 oom-kill event(s) in StepId=55.0",
        "pending": "pending",
        "here": f"running: PID {os.getpid()} on this host",
    }
    assert lines[-1] == f"9 of 9 cells: 1 done, 2 running, 1 requeued, 1 queued, 1 pending, 3 failed; runs in {tmp_path / 'runs'}/"
    # a running job that was requeued says so
    assert cell_status(cells["running"], jobs["running"], {"52": JobState("RUNNING", 2)}).describe() == "running (job 52): requeued 2x"
    assert last_log_line(logs / "absent.err") == "" and last_log_line(None) == ""


def test_a_multi_rank_job_exports_torchruns_variables_from_slurms(monkeypatch):
    slurm = {"SUBMITIT_EXECUTOR": "slurm", "SLURM_JOB_ID": "123", "SLURM_NTASKS": "8", "SLURM_JOB_NUM_NODES": "2", "SLURM_NODEID": "1"}
    slurm |= {"SLURM_PROCID": "5", "SLURM_LOCALID": "1", "SLURM_JOB_NODELIST": "gpu[07-08]"}
    for k, v in slurm.items():
        monkeypatch.setenv(k, v)
    # set first, so that monkeypatch restores what submitit writes: a delenv of an absent
    # variable records nothing, and MASTER_ADDR=gpu07 would reach the real SLURM test's jobs
    for k in ("MASTER_ADDR", "MASTER_PORT", "RANK", "WORLD_SIZE", "LOCAL_RANK", "LOCAL_WORLD_SIZE"):
        monkeypatch.setenv(k, "")
        monkeypatch.delenv(k)
    assert _distributed_env() == (5, 8)
    env = {k: os.environ[k] for k in ("MASTER_ADDR", "RANK", "WORLD_SIZE", "LOCAL_RANK", "LOCAL_WORLD_SIZE")}
    assert env == {"MASTER_ADDR": "gpu07", "RANK": "5", "WORLD_SIZE": "8", "LOCAL_RANK": "1", "LOCAL_WORLD_SIZE": "4"}
    assert 20000 <= int(os.environ["MASTER_PORT"]) <= 60000  # drawn from the job id: the same on every rank
    monkeypatch.setenv("SLURM_NTASKS", "1")
    monkeypatch.setenv("SLURM_PROCID", "0")
    monkeypatch.delenv("WORLD_SIZE")
    assert _distributed_env() == (0, 1) and "WORLD_SIZE" not in os.environ


def test_submitit_local_jobs_requeue_on_usr2_and_a_failure_blocks_nobody(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PYTHONPATH", str(REPO_ROOT))  # the jobs unpickle tests.commands.grid.cell_doubles
    path = grid_of(tmp_path, {"setting": {"a": {"features": "A"}, "b": {"features": "B"}}})
    grid = load_grid(path)
    pid_file = tmp_path / "runs" / "a" / "pid"

    def usr2_when_ready():
        deadline = time.monotonic() + 60
        while not pid_file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)  # the checkpoint is written: the job is inside the cell
        os.kill(int(pid_file.read_text()), signal.SIGUSR2)

    import threading

    threading.Thread(target=usr2_when_ready, daemon=True).start()
    rows = launch(grid, "submitit", f"adapt grid {path}", run_cell=preempted_once, poll_s=0.2)
    out = capsys.readouterr().out
    assert {s.cell.id: s.state for s in rows} == {"a": "done", "b": "failed"}, out
    failed = next(s for s in rows if s.cell.id == "b")
    assert failed.detail == "adapt: cell b failed: ValueError: boom in b"
    attempts = (tmp_path / "runs" / "a" / "attempts.txt").read_text().split()
    assert len(attempts) == 4 and attempts[0] != attempts[2] and attempts[1] == attempts[3]  # two processes, one job
    err = Path(read_jobs(grid)["a"]["stderr"]).read_text()
    assert "Caught signal SIGUSR2" in err
    # the last job to finish wrote the reports, the failed cell among them
    results = (tmp_path / "reports" / "results.csv").read_text()
    assert "boom in b" in results and ",done," in results
    assert CellJob(grid, "a", "x").checkpoint().function.cell_id == "a"
    assert [s.describe() for s in statuses(grid, list(grid.cells))] == [f"done (job {rows[0].job_id})", failed.describe()]


def test_grid_yaml_with_resources_round_trips(tmp_path):
    path = write_grid(tmp_path, resources={"time": "1:00:00"})
    assert yaml.safe_load(path.read_text())["resources"] == {"time": "1:00:00"}
    assert load_grid(path).cells[0].resources == {"time": 60}
