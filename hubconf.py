"""torch.hub entry: ``torch.hub.load(REPO_DIR, "adapted_model", path=..., source="local")``
returns what ``adapt.load(path)`` returns."""

dependencies = ["torch", "timm", "PIL", "numpy"]


def adapted_model(path, **kwargs):
    """An adapted model from a run dir, a route folder or a ``model.pt`` (see ``adapt.load``),
    in eval mode, with ``.transform`` and ``.describe(images)``."""
    from adapt.commands.loading import load

    return load(path, **kwargs)
