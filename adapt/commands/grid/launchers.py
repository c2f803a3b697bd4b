"""Where a grid's cells run: ``local`` (this process, one cell after another: ``run_grid``), or
as jobs through submitit (the ``cluster`` extra): ``slurm`` submits each pending cell as an
sbatch job, ``submitit`` runs the very same jobs as processes on this machine (submitit's
``LocalExecutor``: the test double of ``slurm``, all cells at once).

A job is a ``CellJob``: the grid as submitted and one cell id, pickled by submitit into
``<out_dir>/.jobs/<job id>/`` beside the job's logs. It runs the cell as ``run_grid`` does,
holding the cell's lock (so a cell never runs twice at once: see ``adapt.utils.lock`` for the
file systems where that lock reaches every node), and when no cell of the grid is left to run
it writes the grid's reports. On SLURM's USR2 (sent ``signal_delay_s`` before the time limit,
or by ``scancel --signal=USR2``, or on preemption) submitit calls ``CellJob.checkpoint``, which
requeues the same job: the cell resumes from its last checkpoint (``checkpoints/last.pt``,
written every ``train.checkpoint_every`` steps and each epoch) to the same weights as a run
never stopped. A cell of several ranks trains through DDP with MASTER_ADDR, MASTER_PORT, RANK,
WORLD_SIZE and LOCAL_RANK exported from SLURM's environment by submitit.

``<out_dir>/.jobs/jobs.json`` records each cell's last job id (written atomically, under the
lock of ``.jobs``), which ``--status`` joins with the scheduler's ``squeue`` and the run dirs.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from adapt.commands.grid import resources as cell_resources
from adapt.commands.grid.runner import _run_one, cell_state, one_line, select_cells
from adapt.commands.grid.spec import Cell, Grid, RunCell
from adapt.errors import AdaptError, ConfigError
from adapt.utils.io import atomic_write_json, read_json_object_or_empty
from adapt.utils.lock import Busy, exclusive, holder_here, lock_scope_problem

LAUNCHERS = ("local", "submitit", "slurm")
JOBS = ".jobs"
# squeue states of a job that may still run the cell (the others are over)
ACTIVE = {
    "PENDING",
    "CONFIGURING",
    "RUNNING",
    "COMPLETING",
    "SUSPENDED",
    "REQUEUED",
    "REQUEUE_HOLD",
    "REQUEUE_FED",
    "RESIZING",
    "SIGNALING",
    "STAGE_OUT",
    "STOPPED",
    "RESV_DEL_HOLD",
}
WAITING = ("queued", "running", "requeued")  # the states --wait waits out
REPORT_WAIT_S = 120.0  # how long a job waits for another's report writing to end
SQUEUE_FIELDS = "JobID:|,State:|,RestartCnt:|,Reason:|"


class LauncherError(AdaptError):
    """A launcher that cannot run here, or a scheduler that refused a job."""


def jobs_dir(grid: Grid) -> Path:
    return Path(grid.out_dir) / JOBS


def read_jobs(grid: Grid) -> dict[str, dict]:
    """cell id -> its last job: job_id, launcher, config_hash, submitted, stdout, stderr."""
    cells = read_json_object_or_empty(jobs_dir(grid) / "jobs.json").get("cells", {})
    return cells if isinstance(cells, dict) else {}


def _write_jobs(grid: Grid, jobs: dict[str, dict]) -> None:
    atomic_write_json(jobs_dir(grid) / "jobs.json", {"grid": str(grid.path), "cells": jobs})


# ----------------------------------------------------------------------------- the job


def _fit(cfg, argv):
    from adapt.commands.fit import fit

    return fit(cfg, argv)


@dataclass
class CellJob:
    """What submitit runs: one cell of ``grid`` (``run_cell``: ``fit`` unless a test gives
    another); its return value is the cell's outcome (done | failed | busy)."""

    grid: Grid
    cell_id: str
    command: str  # heads the reports the last job writes
    launcher: str = "slurm"
    run_cell: RunCell | None = None

    def __call__(self) -> str:
        _job_logging()
        rank, size = _distributed_env()
        cell = next(c for c in self.grid.cells if c.id == self.cell_id)
        run_cell = self.run_cell or _fit
        if rank != 0:  # the other ranks train beside rank 0, which holds the lock and records
            run_cell(cell.cfg, [])
            return "rank"
        problem = lock_scope_problem(self.grid.out_dir) if self.launcher == "slurm" else ""
        if problem:
            print(f"adapt: cell {cell.id} not run: {problem}", file=sys.stderr, flush=True)
            return "failed"
        try:
            outcome = _run_one(self.grid, cell, run_cell)
        except Busy as e:
            print(f"adapt: cell {cell.id} not run: {e}", file=sys.stderr, flush=True)
            return "busy"
        took = f" ({outcome.seconds:.1f} s)" if outcome.seconds else ""
        print(f"{cell.id}: {outcome.status}{took}" + (f": {outcome.error}" if outcome.error else ""), flush=True)
        if outcome.status == "failed":
            print(f"adapt: cell {cell.id} failed: {outcome.error}", file=sys.stderr, flush=True)
        try:
            paths = report_when_finished(self.grid, self.command)
        except Exception as e:  # noqa: BLE001 - the cell's result stands; --report retries
            print(f"adapt: the reports of {self.grid.name} were not written: {one_line(e)}", file=sys.stderr, flush=True)
        else:
            if paths:
                print(f"every cell of {self.grid.name} has finished: reports in {self.grid.report_dir}/ ({len(paths)} files)", flush=True)
        return outcome.status

    def checkpoint(self, *args, **kwargs):
        """submitit's hook on USR2 (preemption, the time limit): requeue this very job, which
        resumes the cell from its last checkpoint."""
        from submitit.helpers import DelayedSubmission

        return DelayedSubmission(self, *args, **kwargs)


def _job_logging() -> None:
    """The CLI's logging in a job: adapt's INFO lines in the job's stderr log."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    logging.getLogger("faiss").setLevel(logging.WARNING)
    logging.getLogger("submitit").propagate = False  # it has its own handlers
    from adapt.utils.device import keep_freed_memory

    keep_freed_memory()


def _distributed_env() -> tuple[int, int]:
    """(rank, world size) of this task; a job of several tasks exports torchrun's variables
    (MASTER_ADDR = the job's first node, MASTER_PORT drawn from the job id) for DDP."""
    import submitit

    env = submitit.JobEnvironment()
    if env.num_tasks > 1:
        # every rank sees all of its node's GPUs and takes its local rank's, as under torchrun
        submitit.helpers.TorchDistributedEnvironment().export(set_cuda_visible_devices=False, overwrite=True)
    return env.global_rank, env.num_tasks


def _finished(grid: Grid) -> bool:
    return all(cell_state(c) in ("done", "failed") for c in grid.cells)


def report_when_finished(grid: Grid, command: str, wait_s: float = REPORT_WAIT_S) -> list[Path]:
    """The grid's reports, once every cell is done or failed ([] while some are not); one writer
    at a time, under the lock of ``.jobs/report`` (a second waits for the first, then rewrites
    them from the same results)."""
    if not _finished(grid):
        return []
    from adapt.reports.paper_tables import write_reports

    deadline = time.monotonic() + wait_s
    while True:
        try:
            with exclusive(jobs_dir(grid) / "report"):
                return write_reports(grid, command)
        except Busy:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


# ----------------------------------------------------------------------------- submitting


def _require_submitit(launcher: str):
    from adapt.utils.extras import require

    return require("submitit", f"adapt grid --launcher {launcher}", "cluster")


def _run(argv: list[str], timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, check=False)


def slurm_partitions() -> set[str] | None:
    """The partitions sinfo lists (None when sinfo cannot say)."""
    if shutil.which("sinfo") is None:
        return None
    try:
        out = _run(["sinfo", "-h", "-o", "%R"])
    except (OSError, subprocess.SubprocessError):
        return None
    return {line.strip() for line in out.stdout.splitlines() if line.strip()} if out.returncode == 0 else None


def check_slurm(plans: dict[str, cell_resources.Resources], out_dir: str) -> None:
    """Before the first sbatch: SLURM is here, every partition asked for exists, and the run
    dirs' file system carries the cells' locks to every node."""
    if shutil.which("sbatch") is None:
        raise LauncherError("--launcher slurm: sbatch is not on PATH (no SLURM client here); run the grid on the cluster's login node, or use --launcher local")
    asked = {r.partition for r in plans.values() if r.partition}
    known = slurm_partitions() if asked else None
    for cid, r in plans.items():
        if known is not None and r.partition and r.partition not in known:
            raise LauncherError(f"resources partition={r.partition} (cell {cid}): no such partition; sinfo lists {', '.join(sorted(known)) or 'none'}")
    problem = lock_scope_problem(out_dir)
    if problem:
        raise LauncherError(
            f"--launcher slurm: {problem}, so a cell could run on two nodes at once; put out_dir on a file system whose locks reach every node (docs/reproducing.md)"
        )


def _executor(launcher: str, folder: Path):
    submitit = _require_submitit(launcher)
    if launcher == "slurm":
        return submitit.SlurmExecutor(folder=folder / "%j")
    return submitit.LocalExecutor(folder=folder / "%j")


def _submit(executor, launcher: str, job: CellJob, params: dict, cell: Cell):
    """One job, or the scheduler's refusal as one line (sbatch's own message)."""
    from submitit.core.utils import FailedJobError, FailedSubmissionError

    try:
        executor.update_parameters(**params)
    except ValueError as e:
        raise LauncherError(f"cell {cell.id}: submitit refused its resources: {one_line(e)}") from None
    said = io.StringIO()
    try:
        with contextlib.redirect_stderr(said):  # submitit echoes sbatch's stderr: it goes in the one line
            return executor.submit(job)
    except (FailedJobError, FailedSubmissionError) as e:
        message = " ".join((str(e) or said.getvalue()).split()) or "no message"
        what = "sbatch" if launcher == "slurm" else "submitit"
        raise LauncherError(f"{what} refused the job of cell {cell.id}: {message}") from None


def plan_cells(grid: Grid, cells: list[Cell], launcher: str, resources: Iterable[str] = ()) -> dict[str, dict]:
    """cell id -> the executor parameters of its job: the grid's resources, its settings', then
    ``--resources``, mapped to ``launcher``'s names (checked here, before any submission)."""
    extra = cell_resources.parse_assignments(resources)
    plans = {c.id: cell_resources.resolve(cell_resources.merge(c.resources, extra)) for c in cells}
    if launcher == "slurm":
        check_slurm(plans, grid.out_dir)
        return {cid: cell_resources.slurm_parameters(r, f"{grid.name}/{cid}") for cid, r in plans.items()}
    return {cid: cell_resources.local_parameters(r) for cid, r in plans.items()}


def launch(
    grid: Grid,
    launcher: str,
    command: str,
    only: str | None = None,
    resources: Iterable[str] = (),
    wait: bool = False,
    run_cell: RunCell | None = None,
    poll_s: float = 2.0,
) -> list[CellStatus]:
    """Submit every selected cell that is neither done nor queued or running already (its
    recorded job still in the scheduler), one job per cell; with ``wait`` (always for
    ``submitit``, whose jobs are this machine's processes) watch them until none is left to
    run. Returns the cells' states: after the wait, or as submitted."""
    if launcher not in LAUNCHERS or launcher == "local":
        raise ConfigError(f"--launcher {launcher!r}: launch submits jobs: slurm or submitit")
    cells = select_cells(grid, only)
    plans = plan_cells(grid, cells, launcher, resources)
    folder = jobs_dir(grid)
    executor = _executor(launcher, folder)
    submitted = []
    with exclusive(folder):
        jobs = read_jobs(grid)
        before = {s.cell.id: s for s in statuses(grid, cells, launcher, jobs)}
        for i, cell in enumerate(cells, 1):
            now = before[cell.id]
            if now.state == "done" or now.state in WAITING:
                print(f"[{i}/{len(cells)}] {cell.id}: {now.describe()}; not submitted", flush=True)
                continue
            job = CellJob(grid, cell.id, command, launcher, run_cell)
            submission = _submit(executor, launcher, job, plans[cell.id], cell)
            submitted.append(submission)
            jobs[cell.id] = {
                "job_id": str(submission.job_id),
                "launcher": launcher,
                "config_hash": cell.config_hash,
                "submitted": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "stdout": str(submission.paths.stdout),
                "stderr": str(submission.paths.stderr),
            }
            _write_jobs(grid, jobs)  # after each: a refusal later keeps the jobs already queued
            print(f"[{i}/{len(cells)}] {cell.id}: queued (job {submission.job_id})", flush=True)
    if not (wait or launcher == "submitit"):
        return statuses(grid, cells, launcher)
    return watch(grid, cells, launcher, command, submitted, poll_s)


def watch(grid: Grid, cells: list[Cell], launcher: str, command: str, submitted=(), poll_s: float = 2.0) -> list[CellStatus]:
    """Poll the cells until none is queued, running or requeued, printing each change of state;
    then the reports, if every cell of the grid has finished (the last job wrote them already:
    this rewrites them from the same results)."""
    seen: dict[str, str] = {}
    while True:
        for job in submitted:  # a LocalExecutor's job is a child process: reap it once it ends
            with contextlib.suppress(Exception):
                job.done()
        now = statuses(grid, cells, launcher)
        for s in now:
            line = s.describe()
            if seen.get(s.cell.id) != line:
                seen[s.cell.id] = line
                print(f"{s.cell.id}: {line}", flush=True)
        if not any(s.state in WAITING for s in now):
            break
        time.sleep(poll_s)
    report_when_finished(grid, command)
    return now


# ----------------------------------------------------------------------------- watching


@dataclass(frozen=True)
class CellStatus:
    cell: Cell
    state: str  # pending | queued | running | requeued | done | failed
    job_id: str = ""
    detail: str = ""

    def describe(self) -> str:
        """e.g. ``queued (job 12)``, ``failed (job 12): ValueError: boom``."""
        job = f" (job {self.job_id})" if self.job_id else ""
        if self.state == "failed":
            return f"failed{job}: {self.detail}" if self.detail else f"failed{job}"
        return f"{self.state}{job}" + (f": {self.detail}" if self.detail else "")


@dataclass(frozen=True)
class JobState:
    state: str  # squeue's, e.g. PENDING, RUNNING, COMPLETED; FINISHED for a local job that ended
    restarts: int = 0
    reason: str = ""


def _parse_squeue(text: str) -> dict[str, JobState]:
    out = {}
    for line in text.splitlines():
        fields = [f.strip() for f in line.split("|")]
        if len(fields) >= 3 and fields[0]:
            restarts = int(fields[2]) if fields[2].isdigit() else 0
            out[fields[0]] = JobState(fields[1].split()[0] if fields[1] else "", restarts, fields[3] if len(fields) > 3 else "")
    return out


def slurm_states(job_ids: list[str]) -> dict[str, JobState]:
    """squeue's word on each job (a job it no longer lists, MinJobAge after its end, is absent)."""
    if not job_ids or shutil.which("squeue") is None:
        return {}
    argv = ["squeue", "-h", "-t", "all", "-O", SQUEUE_FIELDS]
    try:
        out = _run([*argv, "-j", ",".join(job_ids)])
        if out.returncode != 0:  # "Invalid job id specified" as soon as one id is gone
            out = _run([*argv, "--me"])
    except (OSError, subprocess.SubprocessError):
        return {}
    wanted = set(job_ids)
    return {k: v for k, v in _parse_squeue(out.stdout).items() if k in wanted} if out.returncode == 0 else {}


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, ended but not yet reaped, does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rpartition(")")[2].split()[:1] != ["Z"]


def local_states(job_ids: list[str]) -> dict[str, JobState]:
    """A LocalExecutor job's id is its controller's PID: running while that process is."""
    return {j: JobState("RUNNING" if j.isdigit() and _alive(int(j)) else "FINISHED") for j in job_ids}


def last_log_line(path: str | os.PathLike | None) -> str:
    """The last line a job wrote to its log, less submitit's own lines (and progress bars'
    carriage returns): for a failed cell its one-line error, for a killed job slurmstepd's."""
    if not path:
        return ""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 65536))
            text = f.read().decode(errors="replace")
    except OSError:
        return ""
    lines = [s.strip() for line in text.splitlines() for s in line.split("\r")]
    lines = [s for s in lines if s and not s.startswith("submitit ")]
    return lines[-1] if lines else ""


def statuses(grid: Grid, cells: list[Cell], launcher: str = "", jobs: dict[str, dict] | None = None) -> list[CellStatus]:
    """Each cell's state, from its run dir, its recorded job (of this very config) and the
    scheduler's word on that job."""
    jobs = read_jobs(grid) if jobs is None else jobs
    mine = {c.id: jobs[c.id] for c in cells if isinstance(jobs.get(c.id), dict) and jobs[c.id].get("config_hash") == c.config_hash}
    by_launcher: dict[str, list[str]] = {}
    for job in mine.values():
        by_launcher.setdefault(job.get("launcher", launcher), []).append(str(job.get("job_id", "")))
    states = {**local_states(by_launcher.get("submitit", [])), **slurm_states(by_launcher.get("slurm", []))}
    return [cell_status(c, mine.get(c.id), states) for c in cells]


def cell_status(cell: Cell, job: dict | None, states: dict[str, JobState]) -> CellStatus:
    jid = str(job.get("job_id", "")) if job else ""
    js = states.get(jid) if jid else None
    if js is not None and js.state in ACTIVE:
        again = f"requeued {js.restarts}x" if js.restarts else ""
        if (js.state == "PENDING" and js.restarts) or js.state.startswith("REQUEUE"):
            return CellStatus(cell, "requeued", jid, f"{js.restarts} restart(s), waiting: {js.reason}" if js.reason else "")
        if js.state == "PENDING":
            return CellStatus(cell, "queued", jid, js.reason if js.reason not in ("", "None") else "")
        return CellStatus(cell, "running", jid, ", ".join(x for x in (again, js.state.lower() if js.state != "RUNNING" else "") if x))
    state = cell_state(cell)
    if state == "done":
        return CellStatus(cell, "done", jid)
    log_line = last_log_line(job.get("stderr")) if job else ""
    if state == "failed":
        error = read_json_object_or_empty(cell.run_dir / "error.json").get("error", "")
        return CellStatus(cell, "failed", jid, log_line or error)
    if jid:  # its job is over (or forgotten by the scheduler) and left no result
        ended = f"job {js.state.lower()}" if js is not None and js.state not in ("FINISHED", "COMPLETED") else "job ended"
        return CellStatus(cell, "failed", jid, f"{ended} without results" + (f": {log_line}" if log_line else ""))
    pid = holder_here(cell.run_dir)
    if pid is not None:
        return CellStatus(cell, "running", "", f"PID {pid} on this host")
    if state == "interrupted":
        return CellStatus(cell, "pending", "", "interrupted")
    if state == "stale":
        return CellStatus(cell, "pending", "", "its config changed since its last run")
    return CellStatus(cell, "pending")


def status_report(grid: Grid, cells: list[Cell]) -> str:
    """``adapt grid GRID --status``: a line per cell, then the count of each state."""
    rows = statuses(grid, cells)
    width = max(len(s.cell.id) for s in rows)
    lines = [f"{s.cell.id:<{width}}  {s.describe()}" for s in rows]
    counts: dict[str, int] = {}
    for s in rows:
        counts[s.state] = counts.get(s.state, 0) + 1
    order = ("done", "running", "requeued", "queued", "pending", "failed")
    summary = ", ".join(f"{counts[k]} {k}" for k in order if k in counts)
    lines.append(f"{len(rows)} of {len(grid.cells)} cells: {summary}; runs in {grid.out_dir}/")
    return "\n".join(lines) + "\n"


def exit_status(rows: list[CellStatus]) -> int:
    return 1 if any(s.state == "failed" for s in rows) else 0
