"""``adapt export RUN_OR_ROUTE --format FORMAT [--out DIR]``: a run's or a route's model as a
self-contained inference model of a runtime of ``adapt.deploy.runtimes``, whose converter writes it.

The graph is the whole ``VPRModel`` in fp32: input ``images`` (N, 3, H, W) float32, already
ImageNet-normalised, any N; output ``descriptors`` (N, D) float32 with the L2 normalisation
inside the graph (every head returns unit vectors). What happens before the graph (decode as
RGB, resize keeping the aspect ratio, centre crop, scale, mean/std) is described in
``model.json`` and done by ``adapt.deploy.runtime`` exactly as evaluation does it.

The export is written into a temporary sibling folder, checked against the torch model, and
renamed into place: a reader never sees half of one, and a failed export leaves nothing. An
existing export of other weights is replaced only with ``--overwrite``; a folder that is not
an export is never replaced.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

from adapt.commands.loading import load, off_the_shelf
from adapt.config import Config, load_config, to_yaml
from adapt.data.decode import IMAGENET_MEAN, IMAGENET_STD
from adapt.deploy.runtime import EXPORT_VERSION, ExportedModel, read_export
from adapt.deploy.runtimes import INPUT, OUTPUT, RUNTIMES
from adapt.errors import ConfigError, DataError
from adapt.models.vpr import VPRModel
from adapt.utils.confine import remove_tree, replace_folder
from adapt.utils.extras import require
from adapt.utils.io import atomic_write_json, read_json_object, temp_dir
from adapt.version import __version__

MIN_COSINE = 0.9999  # the export must reproduce the torch model's descriptors to this, in fp32


@dataclass(frozen=True)
class Source:
    kind: str  # "run" or "route"
    name: str  # the run dir's or the route's name
    folder: Path  # the run dir, or the route's folder
    cfg: Config
    model: VPRModel
    checkpoint_sha1: str | None  # of model.pt; None for an off-the-shelf run (no model.pt)


def run_source(path: str | Path) -> Source:
    """A run dir: its ``config.yaml`` and, after training, its ``model.pt``."""
    path = Path(path)
    if not (path / "config.yaml").is_file():
        raise DataError(f"{path}: no config.yaml, so not a run directory (a route is given by its name, with --root)")
    cfg = load_config(path / "config.yaml")
    if not (path / "model.pt").is_file():
        return Source("run", path.resolve().name, path, cfg, off_the_shelf(cfg), None)
    # the run's model.pt rebuilds its own network (an older one through config.yaml)
    adapted = load(path)
    return Source("run", path.resolve().name, path, cfg, plain(adapted), adapted.checkpoint_sha1)


def plain(adapted) -> VPRModel:
    """The network alone, as torch.export traces it (not the describe/transform wrapper)."""
    return VPRModel(adapted.backbone, adapted.head).float().eval()


def default_out(source: Source, fmt: str) -> Path:
    return source.folder / "export" / fmt


def _config_sha1(cfg: Config) -> str:
    return hashlib.sha1(to_yaml(cfg).encode()).hexdigest()


def describe_export(source: Source, fmt: str, dim: int, versions: dict) -> dict:
    """model.json, less the check that ``export_model`` adds once the files are written."""
    d = source.cfg.data
    return {
        "adapt_export": EXPORT_VERSION,
        "format": fmt,
        "file": RUNTIMES[fmt].file,
        "input": {
            "name": INPUT,
            "shape": [None, 3, *d.image_size],
            "dtype": "float32",
            "layout": "NCHW",
            "meaning": "RGB frames after the preprocessing below",
        },
        "output": {"name": OUTPUT, "shape": [None, dim], "dtype": "float32"},
        "preprocessing": {
            "color": "RGB",
            "size": list(d.image_size),
            "crop_ratio": d.crop_ratio,
            "resize": "bilinear, aspect ratio kept, to just cover size / crop_ratio (JPEG draft decoding allowed down to that size)",
            "crop": "centre, to size",
            "scale": "1/255",
            "mean": list(IMAGENET_MEAN),
            "std": list(IMAGENET_STD),
        },
        "descriptor": {"dim": dim, "normalisation": "L2, inside the graph", "similarity": "inner product (= cosine)"},
        "precision": RUNTIMES[fmt].stored,
        "source": {
            "kind": source.kind,
            "name": source.name,
            "path": str(source.folder.resolve()),
            "config_sha1": _config_sha1(source.cfg),
            "checkpoint_sha1": source.checkpoint_sha1,
            "fingerprint": source.model.fingerprint(),
            "backbone": source.cfg.model.backbone,
            "weights": source.cfg.model.weights,
            "head": source.cfg.head.name,
        },
        "versions": {"adapt": __version__, "torch": torch.__version__.split("+")[0], **versions},
    }


def _check_out(out: Path, source: Source) -> dict | None:
    """The model.json of the export already at ``out`` (None: nothing there to keep or
    replace); refuses an ``out`` that is not an export or holds the source itself."""
    src, dst = source.folder.resolve(), out.resolve()
    if dst == src or dst in src.parents:
        raise ConfigError(f"--out {out}: would replace the {source.kind} it exports ({source.folder})")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: a file, not a folder")
    if not out.is_dir() or not any(out.iterdir()):
        return None
    if not (out / "model.json").is_file():
        raise ConfigError(f"--out {out}: a folder that is not an adapt export; it is never replaced, choose another --out")
    try:
        return read_export(out)
    except DataError:
        return read_json_object(out / "model.json")


def _same(old: dict, new: dict) -> bool:
    keys = ("adapt_export", "format", "preprocessing", "descriptor")
    return all(old.get(k) == new[k] for k in keys) and old.get("source", {}).get("fingerprint") == new["source"]["fingerprint"]


def export_model(source: Source, fmt: str, out: Path | None = None, overwrite: bool = False) -> tuple[Path, bool]:
    """(export folder, whether it was written): ``False`` when ``out`` already holds this
    export of the same weights."""
    if fmt not in RUNTIMES:
        raise ConfigError(f"--format {fmt!r}; valid: {', '.join(RUNTIMES)}")
    runtime = RUNTIMES[fmt]
    # asked for before any work is done
    for module in runtime.requires:
        require(module, f"adapt export --format {fmt}", runtime.extra)
    out = Path(out) if out is not None else default_out(source, fmt)
    old = _check_out(out, source)
    model = source.model.float().eval()
    h, w = source.cfg.data.image_size
    # batch 2, not 1: an example of size 1 lets torch.export specialise the batch dimension
    example = torch.randn(2, 3, h, w, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        dim = int(model(example).shape[1])
    meta = describe_export(source, fmt, dim, {})
    if old is not None and _same(old, meta):
        return out, False
    if old is not None and not overwrite:
        raise ConfigError(f"--out {out}: holds an export of other weights or settings ({old.get('source', {}).get('name')}); add --overwrite to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_dir(out.parent, prefix=f".{out.name}.", suffix=".tmp")
    try:
        with torch.no_grad():
            # one graph for both formats: torch.export with the batch dimension left free
            program = torch.export.export(model, (example,), dynamic_shapes={"images": {0: torch.export.Dim("batch")}})
            versions = runtime.convert(program, (h, w), tmp)
        meta = describe_export(source, fmt, dim, versions)
        atomic_write_json(tmp / "model.json", meta)  # what the check's runtime reads
        meta["check"] = _check(tmp, model, fmt, (h, w))
        meta["created"] = datetime.now(UTC).isoformat(timespec="seconds")
        atomic_write_json(tmp / "model.json", meta)
        # an export already at ``out`` goes into a sibling temp folder, then away
        aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", suffix=".tmp", dir=out.parent))
        replace_folder(tmp, out, out.parent, aside)
    finally:
        remove_tree(tmp, out.parent)
    return out, True


def _check(folder: Path, model: VPRModel, fmt: str, size: tuple[int, int]) -> dict:
    """Three random inputs (not the conversion's batch of 2: the batch stays dynamic) through
    the export at fp32 against the torch model; an export below MIN_COSINE is an error."""
    x = torch.randn(3, 3, *size, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        ref = model(x).numpy()
    got = ExportedModel(folder, precision="f32").forward(x.numpy())
    cos = float(np.min(np.sum(ref * got, axis=1) / (np.linalg.norm(ref, axis=1) * np.linalg.norm(got, axis=1))))
    if not cos >= MIN_COSINE:
        raise DataError(f"the {fmt} export does not reproduce the torch model: cosine {cos:.6f} < {MIN_COSINE} on random inputs")
    return {"min_cosine_fp32": round(cos, 7), "inputs": "3 random normalised images", "batch_sizes": [2, 3]}
