"""One writer per run dir or route: an exclusive ``fcntl.flock`` on ``FOLDER/.lock``, held
for the whole command, with the holder's PID written in it.

A second process fails at once naming that PID. The same process may take the lock again
(a grid cell's ``fit`` inside the grid's hold of the cell): the inner hold is a no-op. The
kernel drops the lock when the holder exits, however it exits, so a killed run never leaves
its dir locked.

Across the hosts of a cluster the lock holds only where the shared file system carries
``flock`` to its server: NFSv4, and NFSv3 with its lock manager (Linux sends ``flock`` as a
whole-file lock), Lustre mounted with ``-o flock``, GPFS/Spectrum Scale, CephFS, BeeGFS with
global file locks. ``lock_scope_problem`` names the mounts that keep each host's locks to
itself (NFS with ``nolock`` or ``local_lock=flock|all``, Lustre without ``flock`` or with
``localflock``, sshfs, SMB with ``nobrl``), which ``adapt grid --launcher slurm`` refuses.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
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


def _unescape(field: str) -> str:
    """A /proc/mounts field: spaces, tabs and backslashes come as octal escapes."""
    return re.sub(r"\\([0-7]{3})", lambda m: chr(int(m[1], 8)), field)


def mount_of(path: str | os.PathLike, mounts: str | None = None) -> tuple[str, str, set[str]]:
    """(mount point, file system type, mount options) of the mount that holds ``path``: the
    last-mounted of those whose mount point is its longest prefix (``mounts``: the text of
    /proc/mounts, read when not given)."""
    target = Path(os.path.realpath(path))
    if mounts is None:
        try:
            mounts = Path("/proc/mounts").read_text()
        except OSError:
            return "/", "", set()
    best = ("/", "", set())
    for line in mounts.splitlines():
        fields = line.split()
        if len(fields) < 4:
            continue
        point = Path(_unescape(fields[1]))
        if (target == point or point in target.parents) and len(point.parts) >= len(Path(best[0]).parts):
            best = (str(point), fields[2], set(fields[3].split(",")))
    return best


def lock_scope_problem(folder: str | os.PathLike, mounts: str | None = None) -> str:
    """Why ``folder``'s locks would not be seen by the other hosts of a cluster, when its mount
    says so ("" when nothing does): a cell locked there could run on two nodes at once."""
    point, fstype, options = mount_of(folder, mounts)
    where = f"{folder} is on {fstype or 'an unknown file system'} mounted at {point}"
    local_lock = next((o.partition("=")[2] for o in options if o.startswith("local_lock=")), "none")
    if fstype in ("nfs", "nfs4"):
        if "nolock" in options:
            return f"{where} with nolock: its locks stay on each host"
        if local_lock in ("flock", "all"):
            return f"{where} with local_lock={local_lock}: its flock locks stay on each host"
    if fstype == "lustre":
        if "localflock" in options:
            return f"{where} with localflock: its locks stay on each host (mount with -o flock)"
        if "flock" not in options:
            return f"{where} without -o flock: flock is not shared between its clients"
    if fstype in ("fuse.sshfs", "sshfs"):
        return f"{where}: sshfs keeps each host's locks to itself"
    if fstype in ("cifs", "smb3") and "nobrl" in options:
        return f"{where} with nobrl: its locks stay on each host"
    return ""


def holder_here(folder: str | os.PathLike) -> int | None:
    """The PID of a process on this host that holds ``folder``'s lock (from /proc/locks; a
    holder on another host is not listed there), or None. Reads only: never takes the lock."""
    try:
        st = os.stat(Path(folder) / LOCK_NAME)
        table = Path("/proc/locks").read_text()
    except OSError:
        return None
    device = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    for line in table.splitlines():
        fields = line.split()
        if len(fields) >= 6 and fields[1] == "FLOCK" and fields[5] == device and fields[4].lstrip("-").isdigit():
            pid = int(fields[4])
            return pid if pid > 0 else None
    return None
