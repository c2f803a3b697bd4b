"""Atomic writes and safe loading of untrusted files.

Every checkpoint, cache and result goes through ``atomic_path`` so a crash never leaves a
half-written file where a reader expects a complete one.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import pickle
import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np

from adapt.errors import DataError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it over ``path`` only on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    # mkstemp creates 0600; give the final file the permissions open() would have given it
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def remove_orphaned_temps(folder: str | os.PathLike) -> list[Path]:
    """Delete what ``atomic_path`` left under ``folder`` when a process died mid-write (the
    ``.NAME.xxxx.tmp`` files); returns them. Only a folder's single writer may call this."""
    orphans = [p for p in Path(folder).rglob(".*.tmp") if p.is_file() and not p.is_symlink()]
    for p in orphans:
        p.unlink(missing_ok=True)
    return orphans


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
            if dtype != object:
                f.seek(0)
                return np.load(f, allow_pickle=False)
            payload = f.read()
        obj = _RestrictedUnpickler(io.BytesIO(payload)).load()
    except (pickle.UnpicklingError, ValueError, EOFError, OSError) as e:
        raise DataError(f"{path}: not a safe ground-truth .npy ({e})") from None
    _check_contents(obj, path)
    return obj
