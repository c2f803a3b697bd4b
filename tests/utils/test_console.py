"""Notices and progress bars: once per command (rank 0 under torchrun), bars on a terminal only."""

from __future__ import annotations

import io
import logging

import pytest

from adapt.cli import main
from adapt.utils import console


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize("rank, world, shown", [(None, None, True), ("0", "4", True), ("1", "4", False), ("3", "4", False)])
def test_notices_print_on_rank_0_only(monkeypatch, rank, world, shown):
    for key, value in (("RANK", rank), ("WORLD_SIZE", world)):
        if value is None:
            monkeypatch.delenv(key, raising=False)
        else:
            monkeypatch.setenv(key, value)
    out = io.StringIO()
    console.notice("run dir: runs/x", out)
    assert out.getvalue() == ("run dir: runs/x\n" if shown else "")
    bar = console.progress_bar(range(3), file=Terminal())
    assert bar.disable == (not shown)
    bar.close()


@pytest.mark.parametrize("rank, lines", [("0", 1), ("2", 0)])
def test_an_error_prints_once_under_torchrun(monkeypatch, capsys, tmp_path, rank, lines):
    monkeypatch.setenv("RANK", rank)
    monkeypatch.setenv("WORLD_SIZE", "4")
    # basicConfig configures afresh, as in a new process; the level it sets is put back after
    monkeypatch.setattr(logging.root, "handlers", [])
    monkeypatch.setattr(logging.root, "level", logging.root.level)
    assert main(["config", "show", "head.nmae=gem"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == lines and all(line.startswith("adapt: error: unknown key 'head.nmae'") for line in err)
    assert logging.root.level == (logging.INFO if rank == "0" else logging.ERROR)


def test_progress_bars_draw_only_on_a_terminal_and_keep_leave_false():
    piped = console.progress_bar(range(3), file=io.StringIO(), leave=False)
    assert piped.disable and list(piped) == [0, 1, 2]
    shown = console.progress_bar(range(3), file=Terminal(), leave=False)
    assert not shown.disable and shown.leave is False
    shown.close()
    # a caller's own disable stays
    assert console.progress_bar(range(3), file=Terminal(), disable=True).disable


def test_step_progress_off_a_terminal_prints_the_plan_an_estimate_and_eta_lines(monkeypatch):
    clock = iter([0.0, 2.0, 30.0, 70.0, 75.0, 200.0])
    monkeypatch.setattr(console.time, "perf_counter", lambda: next(clock))
    out = io.StringIO()
    p = console.StepProgress(10, done=5, desc="stage joint", every_s=60, stream=out)
    for _ in range(5):
        p.update({"loss": "1.000"})
    p.close()
    assert out.getvalue().splitlines() == [
        "stage joint: 5 steps to run (5 of 10 done)",
        "stage joint: first step 2.0 s; about 8 s for the other 4",
        # 70 s after the start, 60 s after it last spoke: 3 steps in 70 s
        "stage joint: step 8/10 (80 %), 23.33 s/step, ETA 47 s, loss 1.000",
        "stage joint: step 10/10 (100 %), 40.00 s/step, ETA 0 s, loss 1.000",
    ]


def test_step_progress_is_silent_on_a_terminal_and_on_other_ranks(monkeypatch):
    monkeypatch.delenv("RANK", raising=False)
    tty = Terminal()
    p = console.StepProgress(3, desc="x", every_s=0, stream=tty)
    p.update()
    p.close()
    assert "steps to run" not in tty.getvalue()
    monkeypatch.setenv("RANK", "1")
    other = io.StringIO()
    p = console.StepProgress(3, desc="x", every_s=0, stream=other)
    p.update()
    p.close()
    assert other.getvalue() == ""
