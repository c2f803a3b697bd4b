"""One writer per run dir or route: an exclusive ``fcntl.flock`` on ``FOLDER/.lock``, held
for the whole command, with the holder's PID written in it.

A second process fails at once naming that PID. The same process may take the lock again
(a grid cell's ``fit`` inside the grid's hold of the cell): the inner hold is a no-op. The
kernel drops the lock when the holder exits, however it exits, so a killed run never leaves
its dir locked.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from adapt.errors import AdaptError, DataError

LOCK_NAME = ".lock"

_held: dict[str, int] = {}  # lock file (absolute) -> this process's open descriptor on it


class Busy(AdaptError):
    """Another process holds the folder's lock."""


def _holds(fd: int, path: Path) -> bool:
    """Whether ``fd`` is still the file at ``path`` (a folder moved aside keeps its lock file)."""
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _holder(path: Path) -> str:
    try:
        pid = path.read_text().strip()
    except OSError:
        pid = ""
    return f"PID {pid}" if pid.isdigit() else "a process that is starting"


@contextlib.contextmanager
def exclusive(folder: str | os.PathLike) -> Iterator[Path]:
    """Hold ``folder``'s lock (creating the folder) for the ``with`` block; Busy if taken.
    A folder this call created and the block left empty goes again, with the lock file: a
    command that failed before writing leaves nothing behind."""
    folder = Path(folder)
    created = [p for p in [folder, *folder.parents] if not p.exists()]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DataError(f"{folder}: cannot create the folder ({e.strerror or e})") from None
    path = folder.resolve() / LOCK_NAME
    key = str(path)
    outer = _held.get(key)
    if outer is not None and _holds(outer, path):
        yield folder
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise Busy(f"{folder} is in use by another adapt command ({_holder(path)}, lock {path}); wait for it or stop it") from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    _held[key] = fd
    try:
        yield folder
    finally:
        if outer is None:
            del _held[key]
        else:
            _held[key] = outer
        if created and _holds(fd, path) and os.listdir(folder) == [LOCK_NAME]:
            path.unlink()  # still held: no other process can be writing here
            _remove_empty(created)
        os.close(fd)


def _remove_empty(folders: list[Path]) -> None:
    """rmdir ``folders`` (deepest first) until one is not empty (another command's by now)."""
    for p in folders:
        try:
            p.rmdir()
        except OSError:
            return
