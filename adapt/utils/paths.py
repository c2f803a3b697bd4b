"""Where the shared real datasets live (``../shared/data`` beside the checkout, or
``$ADAPT_SHARED_DATA``). Tests and benchmarks reach them only through here and skip when absent.
``checkout_root`` tells a source checkout from an installed wheel."""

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
