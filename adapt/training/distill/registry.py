"""The distillation-method registry: ``@register("name")`` on a ``DistillMethod`` subclass is all a
new method needs; ``train.distill`` names one.

A method takes ``MethodSettings``, the plain values of the config it may read
(``adapt.config.load.distill_settings`` makes them), and never sees a config.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from adapt.training.student import Teacher


@dataclass(frozen=True)
class MethodSettings:
    """What a distillation method may read of ``crops.*``, ``video.*`` and ``dino.*``; the
    defaults are the config's. A method that needs another setting adds it here, to the
    config's section and to ``distill_settings``."""

    n_global: int = 2
    n_local: int = 8
    global_size: int = 224
    local_size: int = 112
    global_scale: tuple[float, float] = (0.4, 1.0)
    local_scale: tuple[float, float] = (0.05, 0.4)
    clip_len: int = 8
    student_temp: float = 0.1
    dora_objects: int = 3
    dora_sinkhorn_iters: int = 30
    dora_sinkhorn_eps: float = 0.05
    dora_precrop_scale: tuple[float, float] = (0.2, 1.0)


@dataclass(frozen=True)
class DistillTargets:
    """The teacher's side of a distillation step."""

    teacher: list[torch.Tensor]  # its DINO-head outputs per global view
    # the student's views, called inside the student's forward pass (after its retrieval
    # pass), so that what a method draws there comes after that pass's dropout and drop path
    views: Callable[[], list[torch.Tensor]]
    mean: torch.Tensor  # the teacher's mean output over this rank's batch (for the centre)


class DistillMethod(ABC):
    """One self-distillation recipe: the crops of each sample of its pool, what the EMA teacher
    makes of a batch of them with the student's views, and the loss of the student's outputs.

    ``crops(sample) -> (teacher crops, student crops)`` runs in the data loader's workers on a
    decoded frame, or on a clip's frames where ``clips`` says so; ``StepBatches`` stacks the
    i-th crops of a batch's samples into ``batch["teacher"][i]`` and ``batch["student"][i]``.
    """

    name = ""  # the registry's name, set by register
    clips = False  # a sample is a clip of clip_len frames (else one frame)

    def __init__(self, settings: MethodSettings):
        self.settings = settings
        self.crops = self.make_crops(settings)

    @classmethod
    def check(cls, settings: MethodSettings) -> str | None:
        """Why ``settings`` cannot train this method, naming the config key, or None; asked when
        a config that distils with it is loaded."""
        return None

    @abstractmethod
    def make_crops(self, settings: MethodSettings) -> Callable:
        """The picklable ``crops`` callable of the class docstring."""

    @abstractmethod
    def targets(self, teacher: Teacher, batch: dict, device: torch.device) -> DistillTargets:
        """The teacher's outputs for ``batch`` and the student's views of it."""

    @abstractmethod
    def loss(self, student_out: Sequence[torch.Tensor], targets: DistillTargets, center: torch.Tensor, teacher_temp: float) -> torch.Tensor:
        """The loss of the student's outputs per view (in the order of ``targets.views``)
        against the teacher's, ``center`` being the teacher's running mean."""


METHODS: dict[str, type[DistillMethod]] = {}


def register(name: str):
    """Class decorator: ``METHODS[name] = cls``."""

    def add(cls: type[DistillMethod]) -> type[DistillMethod]:
        if name in METHODS:
            raise ValueError(f"distillation method '{name}' is registered twice ({METHODS[name].__qualname__}, {cls.__qualname__})")
        if not (isinstance(cls, type) and issubclass(cls, DistillMethod)):
            raise TypeError(f"distillation method '{name}': {cls!r} is no DistillMethod")
        cls.name = name
        METHODS[name] = cls
        return cls

    return add
