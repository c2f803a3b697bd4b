"""The optional packages of the ``[deploy]`` extra, imported on demand with a one-line error."""

from __future__ import annotations

import importlib
from types import ModuleType

from adapt.errors import ConfigError

INSTALL = "pip install 'adapt-vpr[deploy]'"


def require(module: str, purpose: str) -> ModuleType:
    """``import module``, or a ConfigError saying which extra installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ConfigError(f"{purpose} needs the '{module}' package ({e.msg}): {INSTALL}") from None
