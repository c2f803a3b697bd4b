"""adapt grid --launcher slurm on a real one-node SLURM (the session's ``slurm_cluster``): a tiny
3-cell grid submitted as sbatch jobs gives the metrics and the weights of the same grid run
here, cell by cell; its trained cell, sent USR2 mid-run with scancel, requeues and resumes from
its last checkpoint to the very weights of the unkilled run; --status follows the jobs; the
last job to finish writes the reports. Skipped, with the reason, where the machine cannot run
SLURM (not root, no apt-get)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import torch

from adapt.cli import main
from adapt.commands.fit import fit
from adapt.commands.grid import load_grid, run_grid
from adapt.commands.grid.launchers import read_jobs, slurm_states, statuses
from tests.commands.grid.test_grid import write_grid
from tests.conftest import write_generic_traversal
from tests.training.conftest import TINY_TRAIN

STEPS = 8  # 2 epochs of 4 steps, a checkpoint after each: the kill lands mid-run
AXES = {
    "setting": {
        "gem": {"features": "GeM", "overrides": {"train.regime": "none", "head.name": "gem"}},
        "salad": {"features": "SALAD", "overrides": {"train.regime": "head", "head.name": "salad"}},
        "cls": {"features": "CLS", "overrides": {"train.regime": "none", "head.name": "cls"}},
    }
}


def _grid(folder: Path, route: Path) -> Path:
    folder.mkdir()
    overrides = dict(o.split("=", 1) for o in TINY_TRAIN)
    overrides.update({"data.root": str(route), "eval.split": "all", "train.steps_per_epoch": "4", "train.checkpoint_every": "1"})
    return write_grid(folder, overrides=overrides, axes=AXES, tables={"table1": {"rows": ["features"]}})


def _wait(predicate, timeout: float, what: str, poll: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = predicate()
        if got:
            return got
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


@pytest.fixture(scope="module")
def grids(slurm_cluster, tmp_path_factory):
    """The grid submitted to SLURM, its salad cell killed with USR2 once it has a checkpoint,
    and the same grid run here; returns what the tests read."""
    root = tmp_path_factory.mktemp("slurm_grid")
    route = root / "route"
    for seed, name in enumerate(["day", "day_offset", "night"]):
        write_generic_traversal(route / name, 40, seed, spacing=10.0)
    on_slurm, here = _grid(root / "slurm", route), _grid(root / "local", route)
    grid = load_grid(on_slurm)
    start = time.perf_counter()
    assert main(["grid", str(on_slurm), "--launcher", "slurm", "--resources", "cpus_per_task=1", "time=10"]) == 0
    jobs = {cid: j["job_id"] for cid, j in read_jobs(grid).items()}
    salad = next(c for c in grid.cells if c.id == "salad")
    _wait(lambda: (salad.run_dir / "checkpoints" / "last.pt").is_file(), 180, "the salad cell's first checkpoint")
    steps_when_killed = len((salad.run_dir / "train_log.jsonl").read_text().splitlines())
    slurm_cluster.run("scancel", "--signal=USR2", jobs["salad"])
    seen = []

    def requeued():
        (s,) = statuses(grid, [salad])
        seen.append(s.describe())
        return s.state == "requeued" or (s.state == "running" and "requeued" in s.detail)

    _wait(requeued, 60, "the killed job to requeue", poll=0.2)
    # the same grid here, in this process, while SLURM runs the rest
    assert {o.status for o in run_grid(load_grid(here), fit)} == {"done"}
    assert main(["grid", str(on_slurm), "--launcher", "slurm", "--wait"]) == 0
    return {"grid": grid, "local": load_grid(here), "jobs": jobs, "steps_when_killed": steps_when_killed, "seen": seen, "wall_s": time.perf_counter() - start}


def test_slurm_cells_match_the_same_grid_run_here(grids, capsys):
    grid, local = grids["grid"], grids["local"]
    for cell, twin in zip(grid.cells, local.cells):
        ours, theirs = (json.loads((c.run_dir / "metrics.json").read_text()) for c in (cell, twin))
        assert ours["queries"] == theirs["queries"], cell.id
        assert ours["rank_fingerprints"] == theirs["rank_fingerprints"], cell.id
    assert main(["grid", str(grid.path), "--status"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:3] == [f"{c.id:<5}  done (job {grids['jobs'][c.id]})" for c in grid.cells]
    # the last job to finish wrote the tables, before --wait rewrote them from the same results
    logs = [Path(j["stdout"]).read_text() for j in read_jobs(grid).values()]
    assert sum("every cell of g has finished: reports in" in log for log in logs) >= 1
    results = (Path(grid.report_dir) / "results.csv").read_text()
    assert results.count(",done,") == 3


def test_a_killed_job_requeues_and_resumes_to_the_weights_of_an_unkilled_run(grids, slurm_cluster):
    grid, local, jid = grids["grid"], grids["local"], grids["jobs"]["salad"]
    assert 0 < grids["steps_when_killed"] < STEPS  # killed mid-run
    assert any(s.startswith("requeued (job ") for s in grids["seen"]) or any("requeued 1x" in s for s in grids["seen"]), grids["seen"]
    assert slurm_states([jid])[jid].restarts == 1
    job = read_jobs(grid)["salad"]
    err = Path(job["stderr"]).read_text()
    assert "Caught signal SIGUSR2" in err and "resuming salad from stage 0 epoch" in err
    assert "Requeued job" in Path(job["stdout"]).read_text()
    rows = [json.loads(line) for line in (grid.cells[1].run_dir / "train_log.jsonl").read_text().splitlines()]
    assert [r["global_step"] for r in rows] == list(range(1, STEPS + 1))  # each step once, as if never stopped
    for cell, twin in zip(grid.cells, local.cells):
        ours, theirs = (torch.load(c.run_dir / "model.pt", weights_only=True)["state_dict"] for c in (cell, twin))
        assert ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in ours), cell.id
    print(f"SLURM: install {slurm_cluster.install_s:.1f} s, daemons to an idle node {slurm_cluster.start_s:.2f} s, grid {grids['wall_s']:.1f} s")
