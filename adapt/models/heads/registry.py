"""The head registry: ``@register("name", Args)`` on a ``Head`` subclass is all a new head needs.

``Args`` is a frozen dataclass of the head's settings after the backbone width, one comment
per field (the config section ``head.<name>`` is made of it), field names equal to the
constructor's keywords: ``HEADS[name](dim, **asdict(args))`` builds the head. What callers
need to know of a head besides its descriptors they ask the ``Head`` class, never its name.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


class Head(nn.Module):
    """``forward(patches, cls, grid) -> (B, D)`` unit descriptors, of size ``out_dim()``."""

    name = ""  # the registry's name, set by register
    trainable = True  # whether it has parameters an optimiser should see
    assigns_patches = False  # whether patch_assignment gives each patch's cluster masses
    # the settings with which the head has no trained parameters, so that it reads a backbone's
    # features alone (the pretraining monitor's heads); None: it needs training or fitting
    untrained_settings: dict | None = None

    @classmethod
    def few_patches(cls, args, patches: int) -> str | None:
        """How this head, with its settings ``args``, departs from its reference method on
        images of ``patches`` tokens, naming the setting that decides it; None where it does
        not (every head but the SALAD family)."""
        return None

    def patch_assignment(self, patches: torch.Tensor) -> torch.Tensor:
        """(B, n, k + 1) float32: how each of n patches (B, n, C) splits its unit mass over the
        head's k clusters and a dustbin (last column), where ``assigns_patches``."""
        raise TypeError(f"head '{self.name}' assigns no patches to clusters")


HEADS: dict[str, type[Head]] = {}
HEAD_ARGS: dict[str, type] = {}


@dataclass(frozen=True)
class NoArgs:
    """The settings of a head that has none."""


def register(name: str, args: type = NoArgs):
    """Class decorator: ``HEADS[name] = cls`` with its settings dataclass ``args``."""

    def add(cls):
        if name in HEADS:
            raise ValueError(f"head '{name}' is registered twice ({HEADS[name].__qualname__}, {cls.__qualname__})")
        if not (isinstance(cls, type) and issubclass(cls, Head)):
            raise TypeError(f"head '{name}': {cls!r} is no Head")
        cls.name = name
        HEADS[name], HEAD_ARGS[name] = cls, args
        return cls

    return add
