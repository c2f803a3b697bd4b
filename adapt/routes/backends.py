"""What runs ``adapt.Localizer``'s network, and on how many threads.

A backend is the route's ``model.pt`` (``adapt.load``), an ``adapt export`` folder given by
its path (``adapt.deploy.runtime.ExportedModel``: OpenVINO or ONNX Runtime, no PyTorch model),
or an object that already has ``transform``, ``describe`` and ``checkpoint_sha1``.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import torch

from adapt.errors import ConfigError, DataError
from adapt.routes.store import RouteStore

BACKEND = ("transform", "describe", "checkpoint_sha1")


def check_threads(threads) -> int:
    # bool is an int to Python, and True threads is no thread count
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ConfigError(f"threads: must be an integer >= 1, got {threads!r}")
    return threads


def open_backend(model, store: RouteStore, *, device: str, precision: str | None, batch_size: int, threads: int, version=None):
    """The descriptor backend ``model`` names (None: the model.pt of ``version``, an
    ``adapt.routes.versions.Version``, default the active one); an export runs on ``threads``
    of its runtime."""
    if model is None:
        from adapt.commands.loading import load

        path = store.model_file() if version is None or version.legacy else store.model_file(version.name)
        return load(path, device=device, precision=precision, batch_size=batch_size)
    if isinstance(model, (str, os.PathLike)):
        from adapt.deploy.runtime import ExportedModel

        path = Path(model)
        if not path.is_dir():
            raise DataError(
                f"model={path}: no such folder; expected an `adapt export` folder (model.json beside model.xml or model.onnx), "
                f"e.g. {store.dir / 'export' / 'openvino'}"
            )
        return ExportedModel(path, threads=threads)
    missing = [a for a in BACKEND if not hasattr(model, a)]
    if missing:
        raise ConfigError(
            f"model: a {type(model).__name__} has no {', '.join(missing)}; give the path of an `adapt export` folder "
            "or a backend with transform, describe and checkpoint_sha1"
        )
    return model


@contextlib.contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """torch on ``threads`` intra-op threads for the block, then the caller's count again."""
    before = torch.get_num_threads()
    if before == threads:
        yield
        return
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)
