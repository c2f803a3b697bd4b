"""The distribution and its optional parts. ``adapt`` installs as ``adapt-vpr`` (the index's
``adapt`` is another project); what only some commands need sits in extras (pyproject.toml), and
``require`` imports it or says in one line which ``pip install`` brings it."""

from __future__ import annotations

import importlib
from importlib import metadata
from types import ModuleType

from adapt.errors import AdaptError
from adapt.utils.paths import checkout_root
from adapt.version import __version__

DIST = "adapt-vpr"

# extra -> the import names its requirements provide (tests check them against pyproject.toml);
# rerun_views colours its overlays with matplotlib's colormaps, so the viewer needs both
EXTRAS = {
    "viz": ("rerun", "matplotlib"),
    "plots": ("matplotlib",),
    "ros": ("av", "mcap", "mcap_ros2", "rosbags"),
    "deploy": ("openvino", "onnxruntime", "onnx", "onnxscript"),
    "cluster": ("submitit",),
}


class MissingExtra(AdaptError):
    """An optional package a command needs is not importable."""


def version() -> str:
    """The installed distribution's version; from a checkout that was never installed, the
    source's own ``adapt.version.__version__`` (which pyproject.toml reads as the version)."""
    try:
        return metadata.version(DIST)
    except metadata.PackageNotFoundError:
        return f"{__version__} (not installed)"


def install_command(extra: str) -> str:
    """What to run for ``extra``: from a checkout, an editable install of that checkout (the
    one being run); otherwise the distribution by name."""
    root = checkout_root()
    if root is not None:
        return f"pip install -e '{root}[{extra}]'"
    return f"pip install '{DIST}[{extra}]'"


def require(module: str, purpose: str, extra: str) -> ModuleType:
    """``import module``, or a MissingExtra naming ``purpose`` (e.g. "adapt inspect"), the
    missing package and the pip install of ``extra``, the extra that provides it."""
    top = module.split(".")[0]
    if top not in EXTRAS.get(extra, ()):
        raise ValueError(f"{module} is not in extra '{extra}' ({EXTRAS})")
    try:
        return importlib.import_module(module)
    except ImportError as e:
        # a package that is there but fails to load (a missing shared library) is not "not installed"
        absent = isinstance(e, ModuleNotFoundError) and (e.name or "").split(".")[0] == top
        why = "not installed" if absent else " ".join(str(e).split())
        raise MissingExtra(f"{purpose} needs {top} ({why}): {install_command(extra)}") from None


def require_extra(extra: str, purpose: str) -> None:
    """Every package of ``extra`` importable, checked before a command starts work that needs it."""
    for module in EXTRAS[extra]:
        require(module, purpose, extra)
