"""What a command says to its user: notices, errors and progress bars, once per command.

Under ``torchrun`` every rank runs the same command; only rank 0 (``RANK`` in the environment,
set before the process group exists) speaks, or each message would print once per rank.
Progress bars draw only on a terminal: in a log file or a pipe their redraws are noise.
"""

from __future__ import annotations

import os
import sys
import time

from tqdm import tqdm

# seconds between two progress lines off a terminal (a log file, a pipe, a process manager)
PROGRESS_EVERY_S = 60.0


def process_rank() -> int:
    """This process's rank under torchrun (0 outside it)."""
    try:
        return int(os.environ.get("RANK", "0"))
    except ValueError:
        return 0


def is_main_process() -> bool:
    return process_rank() == 0


def notice(message: str, stream=None) -> None:
    """``message`` on a line of its own (stdout unless ``stream``: a failing command's stderr
    is its one-line error), on rank 0 only."""
    if is_main_process():
        print(message, file=stream or sys.stdout, flush=True)


def progress_bar(iterable=None, **kwargs) -> tqdm:
    """``tqdm(iterable, **kwargs)``, disabled off a terminal and on every rank but 0 (a
    caller's own ``disable=True`` stays)."""
    stream = kwargs.get("file") or sys.stderr
    shown = is_main_process() and hasattr(stream, "isatty") and stream.isatty()
    kwargs["disable"] = kwargs.get("disable", False) or not shown
    return tqdm(iterable, **kwargs)


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    h, m, s = seconds // 3600, seconds // 60 % 60, seconds % 60
    return f"{h} h {m:02d} min" if h else f"{m} min {s:02d} s" if m else f"{s} s"


class StepProgress:
    """Progress of ``total`` steps: a bar on a terminal; elsewhere (a log file, a pipe, a
    robot's process manager, where a bar prints nothing for minutes) the plan at the start,
    an estimate after the first step and a line with the rate and ETA every ``every_s``
    seconds. Rank 0 only. The bar draws on stderr and the lines go to stdout, beside the run's
    other notices: a failing command's stderr is its one-line error."""

    def __init__(self, total: int, done: int = 0, desc: str = "", every_s: float = PROGRESS_EVERY_S, stream=None):
        self.stream = stream or sys.stderr
        self.lines = stream or sys.stdout
        self.total, self.done, self.desc, self.every_s = total, done, desc, every_s
        self.main = is_main_process()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.bar = tqdm(total=total, initial=done, desc=desc, leave=False, file=self.stream, disable=not (self.main and self.tty))
        self.start = self.last = time.perf_counter()
        self.first = done
        self._say(f"{desc}: {total - done} steps to run" + (f" ({done} of {total} done)" if done else ""))

    def _say(self, line: str) -> None:
        if self.main and not self.tty:
            print(line, file=self.lines, flush=True)

    def update(self, postfix: dict | None = None) -> None:
        self.done += 1
        self.bar.update(1)
        if postfix:
            self.bar.set_postfix(postfix)
        now = time.perf_counter()
        ran = self.done - self.first
        per_step = (now - self.start) / ran
        left = (self.total - self.done) * per_step
        if ran == 1 and self.done < self.total:
            self._say(f"{self.desc}: first step {per_step:.1f} s; about {_duration(left)} for the other {self.total - self.done}")
        elif now - self.last >= self.every_s or self.done == self.total:
            terms = "".join(f", {k} {v}" for k, v in (postfix or {}).items())
            self._say(f"{self.desc}: step {self.done}/{self.total} ({100 * self.done / self.total:.0f} %), {per_step:.2f} s/step, ETA {_duration(left)}{terms}")
            self.last = now

    def close(self) -> None:
        self.bar.close()
