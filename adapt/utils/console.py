"""What a command says to its user: notices, errors and progress bars, once per command.

Under ``torchrun`` every rank runs the same command; only rank 0 (``RANK`` in the environment,
set before the process group exists) speaks, or each message would print once per rank.
Progress bars draw only on a terminal: in a log file or a pipe their redraws are noise.
"""

from __future__ import annotations

import os
import sys

from tqdm import tqdm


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
