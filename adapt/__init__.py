"""adapt: in-context adaptation of self-supervised ViTs for visual place recognition.

``adapt.load(path)`` gives an adapted model (``.transform``, ``.describe(images)``) and
``adapt.Localizer(route)`` localises images on a mapped route; both import torch only when
first used, so ``import adapt`` stays cheap."""

from adapt.version import __version__

__all__ = ["Localizer", "load", "__version__"]


def __getattr__(name: str):
    if name == "load":
        from adapt.commands.loading import load

        return load
    if name == "Localizer":
        from adapt.routes.localizer import Localizer

        return Localizer
    raise AttributeError(f"module 'adapt' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + ["Localizer", "load"])
