"""Typed, frozen configuration.

Defaults live in the dataclasses below (one comment per field). YAML files hold overrides only
and may inherit with ``_base_: other.yaml`` (a path or a list, relative to the file); the
command line adds ``a.b=c`` overrides on top. Unknown keys and wrong types fail with the key,
the expected type and the value. ``adapt.build`` is the only place that turns this object
into constructor arguments.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from adapt.errors import ConfigError


@dataclass(frozen=True)
class DataConfig:
    # which reader understands data.root: generic | gardens_point | vprbench | utm | robotcar
    format: str = "generic"
    # dataset folder; relative paths resolve from the working directory
    root: str = "data/synth"
    # traversal that serves as the map (database)
    database: str = "day"
    # traversals localised against the database (comma-separated on the command line)
    queries: tuple[str, ...] = ("day_offset", "night")
    # how traversals correspond: auto (radius when every traversal has positions, else index),
    # index (+-window frames), radius (within radius_m metres), gt (the dataset's ground truth)
    match: Literal["auto", "index", "radius", "gt"] = "auto"
    # +-k frames counted as the same place under index correspondence
    window: int = 3
    # metres within which two frames show the same place under radius correspondence
    radius_m: float = 25.0
    # contiguous temporal blocks (train, val, test) per traversal, as fractions of its length
    splits: tuple[float, float, float] = (0.6, 0.2, 0.2)
    # frames dropped before each block after the first so no positive pair straddles two
    # blocks; -1 means "data.window"
    guard: int = -1
    # network input size (height, width); frames are resized to it
    image_size: tuple[int, int] = (224, 224)
    # what to do with an undecodable image: error (stop, naming it) or skip (drop and count)
    on_bad_image: Literal["error", "skip"] = "error"


@dataclass(frozen=True)
class ModelConfig:
    # timm architecture name (with or without a pretrained tag, e.g. vit_small_patch16_224.dino)
    backbone: str = "vit_small_patch16_224.dino"
    # auto: timm pretrained weights if the hub cache (or network) has them, else random init
    # with a warning; timm: the same but missing weights are an error; none: random init;
    # otherwise a local .pth/.pt/.safetensors file (DINO, DoRA, DINOv2 or timm layout)
    weights: str = "auto"
    # number of transformer blocks; 0 keeps the architecture's own (tests use 2-4)
    depth: int = 0


@dataclass(frozen=True)
class HeadConfig:
    # aggregation head, a name from adapt.models.heads.HEADS
    name: str = "gem"
    # initial GeM exponent
    gem_p: float = 3.0
    # whether the GeM exponent is a trainable parameter
    gem_learn_p: bool = True


@dataclass(frozen=True)
class EvalConfig:
    # which temporal block of every traversal is evaluated: test | val | train | all
    split: Literal["test", "val", "train", "all"] = "test"
    # K values of Recall@K
    recall_ks: tuple[int, ...] = (1, 5, 10)
    # images per forward pass during descriptor extraction
    batch_size: int = 32
    # FAISS index: flat (exact inner product), ivf, hnsw or ivfpq for large maps
    index: Literal["flat", "ivf", "hnsw", "ivfpq"] = "flat"
    # inverted lists for ivf/ivfpq (capped by the database size)
    ivf_lists: int = 64
    # cells probed per query for ivf/ivfpq
    ivf_probe: int = 8
    # sub-quantisers of ivfpq (must divide the descriptor size)
    pq_m: int = 32
    # descriptor cache folder; empty disables caching
    cache_dir: str = "cache/descriptors"
    # auto | cpu | cuda
    device: str = "auto"
    # auto (bf16 on CPU and CUDA), bf16, fp16 (CUDA) or fp32
    precision: Literal["auto", "bf16", "fp16", "fp32"] = "auto"
    # image-decoding worker processes for the data loader
    num_workers: int = 0
    # retrievals kept per query in the saved per-query results
    save_top_k: int = 10


@dataclass(frozen=True)
class Config:
    # run name: results go to <out_dir>/<name>/
    name: str = "run"
    # folder that holds run directories
    out_dir: str = "runs"
    # global seed for python, numpy and torch
    seed: int = 0
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    head: HeadConfig = field(default_factory=HeadConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)


class _CliValue(str):
    """A raw command-line value: parsed as YAML unless the field is a string."""


# ----------------------------------------------------------------------------- loading


def _read_yaml(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    path = path.resolve()
    if path in seen:
        raise ConfigError(f"{path}: _base_ cycle through {' -> '.join(map(str, seen))}")
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: invalid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(raw).__name__}")
    bases = raw.pop("_base_", [])
    bases = [bases] if isinstance(bases, str) else bases
    merged: dict = {}
    for b in bases:
        _deep_merge(merged, _read_yaml(path.parent / b, seen + (path,)))
    _deep_merge(merged, raw)
    return merged


def _deep_merge(dst: dict, src: dict) -> None:
    for k, v in src.items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            _deep_merge(dst[k], v)
        else:
            dst[k] = v


def _apply_override(tree: dict, item: str) -> None:
    key, sep, value = item.partition("=")
    if not sep or not key:
        raise ConfigError(f"override '{item}' is not of the form a.b=value")
    *parents, leaf = key.split(".")
    node = tree
    for p in parents:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override '{item}': '{p}' is not a section")
    node[leaf] = _CliValue(value)


def load_config(path: str | Path | None = None, overrides: list[str] = ()) -> Config:
    """Defaults <- YAML file (with its ``_base_`` chain) <- ``a.b=c`` overrides."""
    tree = _read_yaml(Path(path)) if path else {}
    for item in overrides:
        _apply_override(tree, item)
    return _build(Config, tree, "")


# ----------------------------------------------------------------------------- typing


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " | ".join(map(str, typing.get_args(tp)))
    if origin is tuple:
        args = typing.get_args(tp)
        inner = f"{_type_name(args[0])}, ..." if args[-1] is Ellipsis else ", ".join(map(_type_name, args))
        return f"list[{inner}]"
    return getattr(tp, "__name__", str(tp))


def _coerce(tp, value, key: str):
    def fail():
        raise ConfigError(f"{key}: expected {_type_name(tp)}, got {value!r}")

    if isinstance(value, _CliValue) and tp is not str:
        if typing.get_origin(tp) is tuple and "," in value and not value.lstrip().startswith("["):
            value = [v.strip() for v in value.split(",") if v.strip()]
        else:
            try:
                value = yaml.safe_load(value)
            except yaml.YAMLError:
                fail()
    origin = typing.get_origin(tp)
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{key}: expected one of {_type_name(tp)}, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if isinstance(value, (str, int, float)) and args[-1] is Ellipsis:
            value = [value]
        if not isinstance(value, (list, tuple)):
            fail()
        if args[-1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            fail()
        return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        return _coerce(next(a for a in args if a is not type(None)), value, key)
    if tp is bool:
        if not isinstance(value, bool):
            fail()
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail()
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail()
        return float(value)
    if tp is str:
        if not isinstance(value, (str, int, float)) or isinstance(value, bool):
            fail()
        return str(value)
    fail()


def _build(cls, tree, prefix: str):
    where = prefix.rstrip(".") or "top level"
    if not isinstance(tree, dict):
        raise ConfigError(f"{where}: expected a section (mapping), got {tree!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for k in tree:
        if k not in hints:
            raise ConfigError(f"unknown key '{prefix}{k}'; valid keys of {where}: {', '.join(names)}")
    kwargs = {}
    for name in names:
        if name not in tree:
            continue
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = _build(tp, tree[name], f"{prefix}{name}.")
        else:
            kwargs[name] = _coerce(tp, tree[name], f"{prefix}{name}")
    return cls(**kwargs)


# ----------------------------------------------------------------------------- output


def to_dict(cfg) -> dict[str, Any]:
    """Plain nested dict (tuples as lists) for YAML/JSON output."""

    def plain(v):
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(dataclasses.asdict(cfg))


def to_yaml(cfg) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)
