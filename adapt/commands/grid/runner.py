"""Running a grid: cells in order, finished ones skipped, failures recorded and passed over."""

from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import time
import traceback
from collections.abc import Callable
from pathlib import Path

import torch

from adapt.commands.grid.spec import Cell, Grid, Outcome, RunCell
from adapt.commands.runs import config_sha1
from adapt.config import Config, to_yaml
from adapt.errors import ConfigError
from adapt.utils.confine import remove_tree
from adapt.utils.io import atomic_write_json, read_json_object_or_empty
from adapt.utils.lock import exclusive


def select_cells(grid: Grid, only: str | None = None) -> list[Cell]:
    """The cells whose id matches one of the comma-separated globs ``only`` (all without)."""
    patterns = [p.strip() for p in (only or "").split(",") if p.strip()]
    if not patterns:
        return list(grid.cells)
    cells = [c for c in grid.cells if any(fnmatch.fnmatchcase(c.id, p) for p in patterns)]
    if not cells:
        raise ConfigError(f"--only {only!r}: matches no cell of {grid.path} (ids look like {grid.cells[0].id})")
    return cells


def _complete(cell: Cell) -> bool:
    queries = read_json_object_or_empty(cell.run_dir / "metrics.json").get("queries")
    return isinstance(queries, dict) and set(cell.cfg.data.queries) <= set(queries)


def _of_its_config(cell: Cell) -> bool:
    """Whether the cell's cell.json and metrics.json were both written under its config: a
    metrics.json of another config (copied in, or left by a run the grid did not record) would
    otherwise be reported as the cell's. One without a config sha1 has only cell.json's word."""
    recorded = read_json_object_or_empty(cell.run_dir / "cell.json").get("config_hash", cell.config_hash)
    results = read_json_object_or_empty(cell.run_dir / "metrics.json").get("config_sha1")
    return recorded == cell.config_hash and results in (None, config_sha1(to_yaml(cell.cfg)))


def cell_state(cell: Cell) -> str:
    """done | stale (finished under another config) | failed | interrupted | missing."""
    error = read_json_object_or_empty(cell.run_dir / "error.json")
    if error:
        return error.get("status", "failed")
    if not _complete(cell):
        return "missing"
    return "done" if _of_its_config(cell) else "stale"


def one_line(error: BaseException) -> str:
    """``Type: first line of the message``, as a grid reports a failed cell."""
    text = str(error).strip()
    return f"{type(error).__name__}: {text.splitlines()[0]}" if text else type(error).__name__


def _record(cell: Cell, status: str, seconds: float, error: BaseException | None = None) -> str:
    info = {
        "cell": cell.id,
        "status": status,
        "wall_s": round(seconds, 3),
        "config_hash": cell.config_hash,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "sources": list(cell.sources),
    }
    atomic_write_json(cell.run_dir / "cell.json", info)
    if error is None:
        return ""
    message = one_line(error)
    tb = "".join(traceback.format_exception(type(error), error, error.__traceback__))
    atomic_write_json(cell.run_dir / "error.json", {**info, "error": message, "traceback": tb})
    return message


def _checkpoint_config(run_dir: Path) -> str | None:
    """The config a run's last checkpoint was written under (mmap: no tensor is read)."""
    path = run_dir / "checkpoints" / "last.pt"
    if not path.is_file():
        return None
    try:
        return torch.load(path, map_location="cpu", weights_only=True, mmap=True).get("config")
    except Exception:  # noqa: BLE001 - an unreadable checkpoint cannot be resumed either
        return ""


def _set_aside_outdated(cell: Cell) -> None:
    """A run dir last attempted, or checkpointed, under another config (the grid file changed)
    would be resumed from a checkpoint of that config, which training refuses: move it to
    ``<cell>.outdated`` (replacing an older one), so the cell starts afresh and the old
    results stay readable."""
    recorded = read_json_object_or_empty(cell.run_dir / "cell.json").get("config_hash", cell.config_hash)
    checkpointed = _checkpoint_config(cell.run_dir)
    if recorded == cell.config_hash and checkpointed in (None, to_yaml(cell.cfg)):
        return
    aside = cell.run_dir.with_name(cell.run_dir.name + ".outdated")
    remove_tree(aside, cell.cfg.out_dir)
    cell.run_dir.rename(aside)
    print(f"{cell.id}: config changed since its last run; previous run moved to {aside}", flush=True)


def _run_one(grid: Grid, cell: Cell, run_cell: RunCell) -> Outcome:
    """One attempt at ``cell``, holding its run dir's lock throughout (a second grid on the
    same cell stops at once with the holder's PID; ``run_cell``'s own hold is nested)."""
    with exclusive(cell.run_dir):
        _set_aside_outdated(cell)  # the lock file moves aside with the old run
    with exclusive(cell.run_dir):
        return _attempt(grid, cell, run_cell)


def _attempt(grid: Grid, cell: Cell, run_cell: RunCell) -> Outcome:
    (cell.run_dir / "error.json").unlink(missing_ok=True)
    # meta.json records this as the run's command: it reruns exactly this cell
    argv = ["adapt", "grid", str(grid.path), *(["--start", grid.start] if grid.start else []), "--only", cell.id]
    start = time.perf_counter()
    try:
        run_dir = Path(run_cell(cell.cfg, argv))
        if run_dir.resolve() != cell.run_dir.resolve():
            raise RuntimeError(f"run_cell wrote {run_dir}, the grid expects {cell.run_dir}")
        if not _complete(cell):
            raise RuntimeError(f"run_cell finished without a complete {cell.run_dir / 'metrics.json'}")
    except KeyboardInterrupt as e:
        _record(cell, "interrupted", time.perf_counter() - start, e)
        raise
    except Exception as e:  # one broken cell must not stop the grid
        seconds = time.perf_counter() - start
        return Outcome(cell, "failed", seconds, _record(cell, "failed", seconds, e))
    seconds = time.perf_counter() - start
    _record(cell, "done", seconds)
    return Outcome(cell, "done", seconds)


def run_grid(grid: Grid, run_cell: RunCell, only: str | None = None, dry_run: bool = False) -> list[Outcome]:
    """Run the selected cells in order; finished cells are skipped, failures recorded and passed.

    KeyboardInterrupt records the cell in flight as interrupted and propagates.
    """
    cells = select_cells(grid, only)
    if dry_run:
        return [Outcome(c, "planned") for c in cells]
    outcomes = []
    for i, cell in enumerate(cells, 1):
        if cell_state(cell) == "done":
            outcomes.append(Outcome(cell, "skipped"))
        else:
            print(f"[{i}/{len(cells)}] {cell.id}: running", flush=True)
            outcomes.append(_run_one(grid, cell, run_cell))
        o = outcomes[-1]
        took = f" ({o.seconds:.1f} s)" if o.seconds else ""
        print(f"[{i}/{len(cells)}] {cell.id}: {o.status}{took}" + (f": {o.error}" if o.error else ""), flush=True)
    return outcomes


def setting_key(cfg: Config) -> str:
    """What a feasibility check depends on: the config less its seed and run dir (seeds of
    one setting train the same shapes on the same data)."""
    return to_yaml(dataclasses.replace(cfg, seed=0, name="", out_dir=""))


def check_cells(cells: list[Cell], check: Callable[[Config], object], unchecked: tuple[type, ...] = (), progress: bool = False) -> list[Outcome]:
    """``check(cell.cfg)`` for each distinct setting (``setting_key``), writing nothing: ok, or
    failed with the one-line error it raised, for every cell of that setting; an error of a
    type in ``unchecked`` (e.g. missing data in a dry run) leaves the cells unchecked
    instead. KeyboardInterrupt stops the checks."""
    outcomes, done = [], {}
    for i, cell in enumerate(cells, 1):
        key = setting_key(cell.cfg)
        if key in done:
            first = done[key]
            outcome = Outcome(cell, first.status, 0.0, first.error)
            if progress:
                print(f"[{i}/{len(cells)}] {cell.id}: {outcome.status} (the setting of {first.cell.id})", flush=True)
            outcomes.append(outcome)
            continue
        start = time.perf_counter()
        try:
            check(cell.cfg)
            outcome = Outcome(cell, "ok", time.perf_counter() - start)
        except unchecked as e:
            outcome = Outcome(cell, "unchecked", time.perf_counter() - start, one_line(e))
        except Exception as e:  # noqa: BLE001 - every way a cell can fail is a finding to report
            outcome = Outcome(cell, "failed", time.perf_counter() - start, one_line(e))
        done[key] = outcome
        outcomes.append(outcome)
        if progress:
            note = f": {outcome.error}" if outcome.error else ""
            print(f"[{i}/{len(cells)}] {cell.id}: {outcome.status} ({outcome.seconds:.1f} s){note}", flush=True)
    return outcomes


def find_cell(grid: Grid, cell_id: str) -> Cell:
    """The cell ``cell_id``; an unknown id fails naming the closest valid ones."""
    for cell in grid.cells:
        if cell.id == cell_id:
            return cell
    ids = [c.id for c in grid.cells]
    near = difflib.get_close_matches(cell_id, ids, n=3, cutoff=0.0) or ids[:3]
    raise ConfigError(f"--show {cell_id!r}: no such cell of {grid.path} ({len(ids)} cells, e.g. {', '.join(near)})")


def show_cell(grid: Grid, cell: Cell) -> str:
    """A cell's resolved config as YAML, headed by comments naming where each value came from."""
    lines = [f"# cell {cell.id} of {grid.path}", f"# base: {grid.base}", "# then, in order:"]
    lines += [f"#   {s}" for s in cell.sources] + [f"#   name={cell.id}", f"#   out_dir={grid.out_dir}"]
    return "\n".join(lines) + "\n" + to_yaml(cell.cfg)


def describe(cells: list[Cell]) -> str:
    """One block per cell: its id and its overrides as written in the grid."""
    return "\n".join(f"{c.id}\n" + "".join(f"    {s}\n" for s in c.sources) for c in cells)
