"""Self-distillation methods (``train.distill``): each one file here that registers its
``DistillMethod`` (``registry.register``), owning its crops (and whether its samples are clips),
its teacher's targets and the student's views, its loss, and the rules its settings must obey;
every module of this folder is imported below, so adding a method is adding its file. The crops
and losses they combine are ``adapt.augment``'s and ``adapt.losses``'."""

import importlib
import pkgutil

from adapt.training.distill.registry import METHODS, DistillMethod, DistillTargets, MethodSettings, register

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["METHODS", "DistillMethod", "DistillTargets", "MethodSettings", "register"]
