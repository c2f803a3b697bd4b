"""The head registry: ``@register("name", Args)`` on a head class is all a new head needs.

``Args`` is a frozen dataclass of the head's settings after the backbone width, one comment
per field (the config section ``head.<name>`` is made of it), field names equal to the
constructor's keywords: ``HEADS[name](dim, **asdict(args))`` builds the head.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import nn

HEADS: dict[str, type[nn.Module]] = {}
HEAD_ARGS: dict[str, type] = {}


@dataclass(frozen=True)
class NoArgs:
    """The settings of a head that has none."""


def register(name: str, args: type = NoArgs):
    """Class decorator: ``HEADS[name] = cls`` with its settings dataclass ``args``."""

    def add(cls):
        if name in HEADS:
            raise ValueError(f"head '{name}' is registered twice ({HEADS[name].__qualname__}, {cls.__qualname__})")
        HEADS[name], HEAD_ARGS[name] = cls, args
        return cls

    return add
