"""Confined paths: user-given names are single path components, and nothing is deleted or
replaced outside the store it belongs to.

A name (route, traversal, map, run) becomes a folder, so ``..``, ``/abs`` or ``sub/dir``
would write or delete elsewhere, or create something the store never lists. Every name
passes ``check_name`` before any file is touched, and every ``rmtree`` or replace goes
through ``confined`` / ``remove_tree`` with the root it must stay under.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

from adapt.errors import ConfigError, DataError

# ASCII only, and not starting with '.' or '-': a leading dot hides a folder from the
# listings (and covers '.' and '..'), a leading dash reads as a flag when retyped
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
NAME_MAX = 200  # a run dir gets suffixes (.outdated) and temp names (.NAME.xxxx.tmp) under 255


def check_name(value, what: str) -> str:
    """``value`` if it is a safe single path component, else a ConfigError naming ``what``."""
    if not isinstance(value, str) or not NAME.fullmatch(value) or len(value) > NAME_MAX:
        raise ConfigError(
            f"{what} {value!r}: a name is one folder name of letters, digits, '.', '_' and '-' (starting with a letter or digit, at most {NAME_MAX} characters)"
        )
    return value


def confined(target: str | os.PathLike, root: str | os.PathLike) -> Path:
    """``target`` if it lies strictly inside ``root``, else DataError. Its folder is resolved
    (symlinks followed), its last component is not: a link inside ``root`` is itself removed
    or replaced, never what it points to."""
    target = Path(target)
    real_root = Path(root).resolve()
    real = Path(os.path.normpath(target.parent.resolve() / target.name))
    if real == real_root or real_root not in real.parents:
        raise DataError(f"refusing to delete or replace {target}: not inside {root}")
    return target


def remove_tree(target: str | os.PathLike, root: str | os.PathLike) -> None:
    """``rmtree(target)`` (absent: nothing to do), refused unless strictly inside ``root``."""
    target = Path(target)
    if not target.exists() and not target.is_symlink():
        return
    confined(target, root)
    if target.is_symlink() or not target.is_dir():
        target.unlink()
    else:
        shutil.rmtree(target)


def replace_folder(staged: Path, target: Path, root: str | os.PathLike, aside: Path) -> None:
    """Rename ``staged`` to ``target``, both strictly inside ``root``. A ``target`` already
    there is first renamed into ``aside`` (an empty temp folder under ``root``, which its
    owner's next start clears if this process dies) and removed once ``staged`` is in place,
    so no reader ever sees a half-written or missing folder."""
    confined(staged, root)
    confined(target, root)
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.exists():
        os.replace(target, Path(aside) / target.name)
    os.replace(staged, target)
    remove_tree(aside, root)
