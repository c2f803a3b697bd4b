"""Aggregation heads: patch tokens (+ CLS) -> one L2-normalised global descriptor.

Every head takes ``(patches, cls, grid)`` with ``patches`` (B, N, C), ``cls`` (B, C) and
``grid`` the (h, w) patch grid (N = h * w), and returns (B, D) unit vectors; ``out_dim()``
gives D, and ``trainable`` says whether the head has parameters an optimiser should see.
Each head is one file here that registers its ``Head`` subclass (``registry.register``) with the
dataclass of its settings; every module of this folder is imported below, so adding a head is
adding its file. What callers need to know of a head (where it departs from its reference,
whether it assigns patches to clusters) they ask its class, never its name. May import
``adapt.models`` siblings, ``adapt.utils`` and ``adapt.errors`` only.
"""

import importlib
import pkgutil

from adapt.models.heads.registry import HEAD_ARGS, HEADS, NoArgs, register

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["HEADS", "HEAD_ARGS", "NoArgs", "register"]
