"""Export formats and their runtimes (``adapt export --format``): each one file here that
registers its ``Runtime`` (``registry.register``), naming the model file it writes, the packages
and extra it needs, its converter from the torch model and its loader; every module of this
folder is imported below, so adding a runtime is adding its file (and its packages to its extra)."""

import importlib
import pkgutil

from adapt.deploy.runtimes.registry import INPUT, OUTPUT, RUNTIMES, Runtime, register

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["INPUT", "OUTPUT", "RUNTIMES", "Runtime", "register"]
