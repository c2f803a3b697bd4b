"""Where the shared real datasets live (``../shared/data`` beside the checkout, or
``$ADAPT_SHARED_DATA``; tests and benchmarks reach them only through here and skip when
absent), where caches go (the user's cache dir, not the working directory, so a cache is found
again from wherever a command runs), and ``checkout_root``, which tells a source checkout from
an installed wheel."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def shared_data(name: str = "") -> Path | None:
    """``shared/data/<name>`` if it exists, else None."""
    root = Path(os.environ.get("ADAPT_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))
    path = root / name if name else root
    return path if path.exists() else None


def checkout_root() -> Path | None:
    """The source checkout this package runs from (a clone, editable or on PYTHONPATH), or None
    for an installed wheel, whose parent folder is site-packages."""
    if (REPO_ROOT / "pyproject.toml").is_file() and (REPO_ROOT / "configs").is_dir():
        return REPO_ROOT
    return None


def user_cache(sub: str = "") -> Path:
    """``$ADAPT_CACHE/<sub>``, else ``$XDG_CACHE_HOME/adapt/<sub>``, else ``~/.cache/adapt/<sub>``."""
    root = os.environ.get("ADAPT_CACHE")
    if not root:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "adapt"
    return Path(root) / sub


def cache_dir(value: str, sub: str) -> str | None:
    """A cache-dir config value resolved: ``auto`` is ``user_cache(sub)``, empty is no cache."""
    if value == "auto":
        return str(user_cache(sub))
    return value or None
