"""Atomic writes and safe loading of untrusted files.

Every checkpoint, cache and result goes through ``atomic_path`` so a crash never leaves a
half-written file where a reader expects a complete one.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import json
import os
import pickle
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from adapt.errors import DataError


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def temp_dir(parent: str | os.PathLike, prefix: str = "", suffix: str = "") -> Path:
    """A new folder in ``parent`` with the permissions mkdir would give it: mkdtemp's 0700
    would otherwise stay on a folder that is published by renaming it (a robot that runs its
    localiser under another user could not read the map)."""
    path = Path(tempfile.mkdtemp(prefix=prefix, suffix=suffix, dir=parent))
    os.chmod(path, 0o777 & ~_umask())
    return path


# what an OSError of a write into a folder the user cannot write carries
UNWRITABLE = (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOTDIR, errno.EISDIR, errno.ENAMETOOLONG)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it over ``path`` only on success."""
    path = Path(path)
    if path.is_dir():
        raise DataError(f"cannot write {path}: it is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        if out_of_space(e):
            raise DataError(no_space_message(path)) from None
        raise DataError(unwritable_message(path, e)) from None
    os.close(fd)
    tmp = Path(tmp)
    # mkstemp creates 0600; give the final file the permissions open() would have given it
    os.chmod(tmp, 0o666 & ~_umask())
    try:
        yield tmp
        os.replace(tmp, path)
    except (OSError, RuntimeError) as e:
        if out_of_space(e, tmp):
            raise DataError(no_space_message(path)) from None
        if isinstance(e, OSError) and e.errno in UNWRITABLE:
            raise DataError(unwritable_message(path, e)) from None
        raise
    finally:
        tmp.unlink(missing_ok=True)


def unwritable_message(path: str | os.PathLike, error: OSError) -> str:
    """ "cannot write FILE: FOLDER is read-only" and the like, for an OSError of writing FILE:
    the folder to fix is named, not the temp file that the write first made in it."""
    path = Path(path)
    folder = path.parent
    while not folder.exists() and folder.parent != folder:
        folder = folder.parent
    if folder.exists() and not folder.is_dir():
        return f"cannot write {path}: {folder} is a file, not a folder"
    reason = error.strerror or type(error).__name__
    if error.errno == errno.EROFS:
        return f"cannot write {path}: {folder} is on a read-only file system"
    if error.errno in (errno.EACCES, errno.EPERM):
        return f"cannot write {path}: {folder} is not writable ({reason})"
    return f"cannot write {path}: {reason}"


def remove_orphaned_temps(folder: str | os.PathLike) -> list[Path]:
    """Delete what ``atomic_path`` left under ``folder`` when a process died mid-write (the
    ``.NAME.xxxx.tmp`` files); returns them. Only a folder's single writer may call this."""
    orphans = [p for p in Path(folder).rglob(".*.tmp") if p.is_file() and not p.is_symlink()]
    for p in orphans:
        p.unlink(missing_ok=True)
    return orphans


def out_of_space(error: BaseException, written: Path | None = None) -> bool:
    """Whether ``error`` is a full disk: ENOSPC, or torch's zip writer failing ("enforce fail
    at inline_container.cc") on a file system left with no free blocks. The free space is read
    while the partial ``written`` file still holds it."""
    if isinstance(error, OSError):
        return error.errno in (errno.ENOSPC, errno.EDQUOT)
    if "inline_container" not in str(error) and "PytorchStreamWriter" not in str(error):
        return False
    try:
        st = os.statvfs(written.parent if written is not None else ".")
    except OSError:
        return False
    return st.f_bavail * st.f_frsize < 1 << 20


def _mount_point(path: Path) -> Path:
    path = Path(os.path.abspath(path))
    while not path.exists() or not os.path.ismount(path):
        if path.parent == path:
            break
        path = path.parent
    return path


def no_space_message(path: str | os.PathLike) -> str:
    """ "no space left on DEVICE while writing FILE", DEVICE the file system holding FILE."""
    mount = _mount_point(Path(path).parent)
    device = str(mount)
    with contextlib.suppress(OSError):
        for line in Path("/proc/mounts").read_text().splitlines():
            fields = line.split()
            if len(fields) > 1 and fields[1] == str(mount):
                device = f"{fields[0]} (mounted on {mount})"
    return f"no space left on {device} while writing {path}"


def require_writable(folder: str | os.PathLike, what: str) -> None:
    """Fail before any work when ``folder`` (or, if it does not exist yet, its nearest existing
    parent) cannot be written: a read-only out or cache dir is otherwise found only when the
    first result is saved, after the expensive part."""
    folder = Path(folder)
    probe = folder
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise DataError(f"{what}: {probe} is a file, not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".adapt-write-check.", dir=probe)
    except OSError as e:
        reason = "a read-only file system" if e.errno == errno.EROFS else e.strerror or e
        raise DataError(f"{what}: cannot write in {probe} ({reason})") from None
    os.close(fd)
    os.unlink(tmp)


def require_writable_file(path: str | os.PathLike, what: str) -> Path:
    """``require_writable`` for a file the command will write at the end (a table, a JSON, a
    recording): it must not be a folder, and the folder it goes in must be writable."""
    path = Path(path)
    if path.is_dir():
        raise DataError(f"{what}: {path} is a folder; give a file name")
    if not path.name:
        raise DataError(f"{what}: {str(path)!r} names no file")
    require_writable(path.parent, what)
    return path


def output_files(path: str | os.PathLike, *suffixes: str) -> tuple[Path, ...]:
    """``path`` with each of ``suffixes`` appended, for the files one output PATH the user
    typed stands for (PATH.md and PATH.csv): a trailing suffix that is one of ``suffixes`` is
    dropped first, any other is part of the name. ``Path.with_suffix`` would turn table.v2
    into table.md, over the report of that name."""
    path = Path(path)
    if path.suffix in suffixes:
        path = path.with_suffix("")
    return tuple(path.with_name(path.name + suffix) for suffix in suffixes)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def atomic_write_json(path: str | os.PathLike, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def atomic_save_npy(path: str | os.PathLike, array: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, array, allow_pickle=False)


# The only globals an object-array ``.npy`` of index lists may reference: enough to rebuild
# ndarrays, dtypes and numpy scalars, nothing that can run code.
_SAFE_GLOBALS = {
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
}


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _SAFE_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"global '{module}.{name}' is not allowed")


def _check_contents(obj, path) -> None:
    """Admit only ndarrays of numbers, lists/tuples and ints (recursively)."""
    stack = [obj]
    while stack:
        x = stack.pop()
        if isinstance(x, np.ndarray):
            if x.dtype == object:
                stack.extend(x.ravel().tolist())
            elif x.dtype.kind not in "iub":
                raise DataError(f"{path}: unexpected array of dtype {x.dtype} in ground truth")
        elif isinstance(x, (list, tuple)):
            stack.extend(x)
        elif not isinstance(x, (int, np.integer)) or isinstance(x, bool):
            raise DataError(f"{path}: unexpected {type(x).__name__} in ground truth")


def load_object_npy(path: str | os.PathLike):
    """Load a ``.npy`` that may hold a pickled object array, without trusting it.

    Plain numeric arrays load as usual; object arrays are unpickled with a whitelist of numpy
    reconstruction globals, and the result must contain only arrays, lists and ints.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            major, _ = np.lib.format.read_magic(f)
            read_header = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
            shape, fortran, dtype = read_header(f)
            if dtype.kind != "O":
                f.seek(0)
                obj = np.load(f, allow_pickle=False)
            else:
                obj = _RestrictedUnpickler(io.BytesIO(f.read())).load()
    except (pickle.UnpicklingError, ValueError, EOFError, OSError) as e:
        raise DataError(f"{path}: not a safe ground-truth .npy ({e})") from None
    _check_contents(obj, path)
    return obj


def first_line(error: BaseException) -> str:
    """The first non-empty line of an exception's message, or its type name when it has none
    (EOFError of an empty file has an empty message)."""
    for line in str(error).splitlines():
        if line.strip():
            return line.strip()
    return type(error).__name__


def load_torch_file(path: str | os.PathLike, what: str, safe_globals=()) -> object:
    """``torch.load(weights_only=True)`` of an untrusted file, every failure one DataError that
    names ``what`` and ``path``: missing, a folder, empty, truncated or holding a pickle
    payload. Torch's advice to retry with weights_only=False is never shown: that would run
    the payload."""
    import torch

    path = Path(path)
    if not path.exists():
        raise DataError(f"{what}: checkpoint file not found: {path}")
    if not path.is_file():
        raise DataError(f"{what}: {path} is not a file")
    if path.stat().st_size == 0:
        raise DataError(f"{what}: {path} is empty")
    try:
        with torch.serialization.safe_globals(list(safe_globals)):
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any failure to parse is a bad file for the user
        payload = re.search(r"Unsupported global: GLOBAL (\S+)", str(e))
        if payload:
            reason = f"it holds a pickled object ({payload.group(1)}), which is never loaded; only tensors and plain containers are"
        elif isinstance(e, pickle.UnpicklingError) or "weights_only" in str(e):
            detail = re.search(r"WeightsUnpickler error: ([^\n]+)", str(e))
            reason = f"not a torch checkpoint, or a damaged one ({detail.group(1).strip() if detail else type(e).__name__})"
        else:
            reason = first_line(e)
        raise DataError(f"{what}: cannot read checkpoint {path}: {reason}") from None


def read_json_object(path: str | os.PathLike) -> dict:
    """The JSON object (a dict at the top level) in ``path``, or a DataError naming the file:
    missing, not UTF-8, not JSON, or another top-level type."""
    path = Path(path)
    try:
        obj = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise DataError(f"{path}: file not found") from None
    except UnicodeDecodeError as e:
        raise DataError(f"{path}: not UTF-8 text (byte {e.start})") from None
    except ValueError as e:
        raise DataError(f"{path}: invalid JSON ({e})") from None
    except OSError as e:
        raise DataError(f"{path}: unreadable ({e.strerror or e})") from None
    if not isinstance(obj, dict):
        raise DataError(f"{path}: expected a JSON object at the top level, got {type(obj).__name__}")
    return obj


def read_json_object_or_empty(path: str | os.PathLike) -> dict:
    """``read_json_object``, or {} where ``path`` holds no JSON object: for the records of a
    run that may not have finished (or started) yet, whose absence is an answer."""
    try:
        return read_json_object(path)
    except DataError:
        return {}


def sha1_file(path: str | os.PathLike) -> str:
    """The sha1 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
