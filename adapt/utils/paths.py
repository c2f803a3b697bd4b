"""Where the shared real datasets live (``../shared/data`` beside the checkout, or
``$ADAPT_SHARED_DATA``). Tests and benchmarks reach them only through here and skip when absent."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def shared_data(name: str = "") -> Path | None:
    """``shared/data/<name>`` if it exists, else None."""
    root = Path(os.environ.get("ADAPT_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))
    path = root / name if name else root
    return path if path.exists() else None
