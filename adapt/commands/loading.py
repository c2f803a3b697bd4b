"""``adapt.load``: an adapted model from a run dir, a route folder or a ``model.pt``; the
off-the-shelf model a config starts from (``off_the_shelf``); and the network of a run dir,
whichever it holds (``run_network``). A route's adapted model with its config is
``adapt.routes.adaptation.load_adapted``."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from adapt.commands.build import build_model
from adapt.commands.runs import seed_everything
from adapt.config import Config, load_config
from adapt.errors import DataError
from adapt.models.adapted import AdaptedModel, Preprocess
from adapt.models.vpr import VPRModel
from adapt.utils.confine import NAME
from adapt.utils.io import read_json_object, sha1_file

log = logging.getLogger(__name__)

PRECISIONS = ("auto", "bf16", "fp32", "fp16")


def model_file(path: str | os.PathLike) -> Path:
    """The ``model.pt`` that ``path`` names: the file itself, a run dir's, or a route folder's
    (its active version's ``<route>/models/<version>/model.pt``, or ``<route>/model/model.pt``)."""
    path = Path(path)
    if path.is_file():
        return path
    active = path / "models" / "active.json"
    version = read_json_object(active).get("version") if active.is_file() else None
    versioned = [path / "models" / version / "model.pt"] if isinstance(version, str) and NAME.fullmatch(version) else []
    for candidate in (path / "model.pt", *versioned, path / "model" / "model.pt"):
        if candidate.is_file():
            return candidate
    if not path.exists():
        raise DataError(f"adapt.load: {path} does not exist")
    if (path / "traversals").is_dir():
        raise DataError(f"adapt.load: route {path} has no adapted model yet; run `adapt route adapt {path.name} --root {path.parent}`")
    raise DataError(f"adapt.load: {path} holds no model.pt (a run dir of `adapt train`, a route folder, or a model.pt file)")


def load(path: str | os.PathLike, *, device: str = "cpu", precision: str | None = None, batch_size: int = 32) -> AdaptedModel:
    """The adapted model at ``path`` (a run dir, a route folder or a ``model.pt``) in eval mode
    on ``device`` ("cpu", "cuda", "auto"), with ``.transform`` (the evaluation preprocessing)
    and ``.describe(images)``. ``precision`` is that of ``describe``: the run's
    ``eval.precision`` by default, whose auto is bf16 where ``device`` multiplies bf16
    natively and fp32 elsewhere (``adapt.utils.device.native_bf16``); bf16, fp32, or fp16 on CUDA. A ``model.pt`` rebuilds its network from what it
    holds; one written before model.pt carried its architecture needs the run's
    ``config.yaml`` beside it."""
    from adapt.models.portable import read_model_file, rebuild
    from adapt.utils.device import resolve_device, resolve_precision

    if precision is not None and precision not in PRECISIONS:
        raise DataError(f"adapt.load: precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    file = model_file(path)
    spec, state = read_model_file(file)
    if spec is None:
        spec = legacy_spec(file)
    net = rebuild(spec, state, file)
    pre = spec["preprocess"]
    transform = Preprocess(tuple(pre["size"]), pre["crop_ratio"], pre["mean"], pre["std"])
    dev = resolve_device(device)
    model = AdaptedModel(
        net,
        transform,
        precision=resolve_precision(precision or spec.get("precision", "auto"), dev),
        batch_size=batch_size,
        checkpoint_sha1=sha1_file(file),
        info={"path": str(file), "spec": spec},
    )
    return model.to(dev).eval()


def legacy_spec(file: Path) -> dict:
    """The spec of a bare-state-dict ``model.pt`` from the run's ``config.yaml`` beside it."""
    from adapt.commands.build import model_spec

    config = file.parent / "config.yaml"
    if not config.is_file():
        raise DataError(
            f"{file}: an old model.pt without its architecture and no config.yaml beside it; re-export it with this adapt (rerun its `adapt train` or `adapt route adapt`)"
        )
    return model_spec(load_config(config))


def off_the_shelf(cfg: Config) -> VPRModel:
    """The model ``fit`` starts from: same seed, so the same initial head."""
    return _off_the_shelf(cfg)[0]


def _off_the_shelf(cfg: Config) -> tuple[VPRModel, str]:
    seed_everything(cfg.seed)
    model, weights = build_model(cfg)
    return model.eval(), weights


def run_network(run_dir: str | os.PathLike, cfg: Config, evaluated_weights: str | None):
    """The network whose results a run dir holds: its ``model.pt`` after training (``load``),
    else the off-the-shelf model of its config ``cfg`` as ``run_eval`` built it, with a warning
    where that rebuilds from other backbone weights than the ``evaluated_weights`` it recorded."""
    if (Path(run_dir) / "model.pt").is_file():
        return load(run_dir)
    model, weights = _off_the_shelf(cfg)
    if weights != evaluated_weights:
        log.warning("%s was evaluated with weights '%s' but they rebuild as '%s': maps and similarities may differ", run_dir, evaluated_weights, weights)
    return model
