"""The runtime registry: ``@register("name")`` on a ``Runtime`` subclass is all a new export format
needs; ``adapt export --format`` offers it, ``adapt.commands.export`` converts with it and
``adapt.deploy.runtime`` loads what it wrote."""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np

INPUT, OUTPUT = "images", "descriptors"  # the graph's tensor names, in every format


class Runtime(ABC):
    """An export format and the runtime that runs it. The class says what an export of it is;
    an instance is one loaded for inference on the CPU: ``Runtime(file, precision, threads)``,
    then ``(N, 3, H, W) float32 -> (N, D) float32`` calls."""

    name = ""  # --format and model.json's format; set by register
    title = ""  # the runtime's own name, for help and messages
    file = ""  # the model file it writes into an export folder
    extra = "deploy"  # the extra (pyproject.toml, adapt.utils.extras) that installs requires
    requires: tuple[str, ...] = ()  # what converting an export and checking it import
    # what the written file holds, for model.json: a runtime that stores fp16 weights says so
    stored = "fp32 weights and graph"
    precision: str  # what a loaded model computes in: "f32", or "bf16" where OpenVINO chooses it

    @abstractmethod
    def __init__(self, file: Path, precision: str, threads: int | None):
        """Load ``file``; ``precision`` is ``default`` (the runtime's choice) or ``f32``,
        ``threads`` caps the runtime's threads (None: all cores)."""

    @abstractmethod
    def __call__(self, batch: np.ndarray) -> np.ndarray: ...

    @staticmethod
    @abstractmethod
    def convert(program, size: tuple[int, int], folder: Path) -> dict:
        """Write ``file`` into ``folder`` from a ``torch.export.ExportedProgram`` whose input is
        (N, 3, *size) with N free, naming the tensors ``INPUT`` and ``OUTPUT``; returns the
        versions model.json records. Only ``adapt export`` calls it, and only then is torch
        imported, so that loading an export needs none."""


RUNTIMES: dict[str, type[Runtime]] = {}


def register(name: str):
    """Class decorator: ``RUNTIMES[name] = cls``."""

    def add(cls: type[Runtime]) -> type[Runtime]:
        if name in RUNTIMES:
            raise ValueError(f"runtime '{name}' is registered twice ({RUNTIMES[name].__qualname__}, {cls.__qualname__})")
        if not (isinstance(cls, type) and issubclass(cls, Runtime)):
            raise TypeError(f"runtime '{name}': {cls!r} is no Runtime")
        cls.name = name
        RUNTIMES[name] = cls
        return cls

    return add
