"""run_cell doubles that a grid's jobs run in another process: importable by name from the
repository root (``tests.commands.grid.cell_doubles``), as submitit's pickles refer to them."""

from __future__ import annotations

import os
import time
from pathlib import Path

from tests.commands.grid.test_grid import FakeRun


def preempted_once(cfg, argv):
    """A run_cell with a checkpoint of its own: the first attempt waits for a signal (the test's
    USR2), the requeued one finds the checkpoint and completes."""
    run_dir = Path(cfg.out_dir) / cfg.name
    run_dir.mkdir(parents=True, exist_ok=True)
    with (run_dir / "attempts.txt").open("a") as f:
        f.write(f"{os.getpid()} {os.environ.get('SUBMITIT_LOCAL_JOB_ID')}\n")
    if cfg.name == "b":
        raise ValueError("boom in b")
    if not (run_dir / "checkpoint").exists():
        (run_dir / "checkpoint").write_text("half way")
        (run_dir / "pid").write_text(str(os.getpid()))
        time.sleep(60)
        raise RuntimeError("no USR2 came")
    return FakeRun()(cfg, argv)
