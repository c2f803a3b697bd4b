"""Loading a ``Config``: defaults <- YAML file (with its ``_base_`` chain) <- ``a.b=c`` overrides.

YAML files hold overrides only and may inherit with ``_base_: other.yaml`` (a path or a list,
relative to the file); the command line adds ``a.b=c`` overrides on top. Unknown keys and wrong
types fail with the key, the expected type and the value; a key that moved names its new
place (``MOVED``). Each field's rules (``adapt.utils.fields``) are checked once here, with the
rules that tie fields together, the distillation method's among them, which it states on the
plain values ``distill_settings`` makes (the same that ``adapt.commands.build`` builds it
with). Limits that only the built backbone knows (its patch size) are checked in
``adapt.commands.build``, the only place that turns a Config into constructor arguments.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import math
import re
import types
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import yaml

from adapt.config import presets
from adapt.config.moved import MOVED
from adapt.config.schema import MAX_TOTAL_STEPS, Config
from adapt.errors import ConfigError
from adapt.utils.fields import validate

if TYPE_CHECKING:
    from adapt.training.distill import MethodSettings


class _CliValue(str):
    """A raw command-line value: parsed as YAML unless the field is a string."""


# ----------------------------------------------------------------------------- loading


def read_yaml(path: Path, kind: str) -> Any:
    """``yaml.safe_load`` of a config or grid file, with one-line errors naming the file."""
    try:
        if path.is_dir():
            raise ConfigError(f"{kind} file {path} is a folder, not a YAML file")
        if not path.is_file():
            raise ConfigError(f"{kind} file not found: {path}")
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not a YAML file (not UTF-8 text: byte {e.object[e.start]:#04x} at offset {e.start})") from None
    except OSError as e:
        raise ConfigError(f"{kind} file {path}: unreadable ({e.strerror or e})") from None
    try:
        return yaml.safe_load(text) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: invalid YAML ({str(e).splitlines()[0]})") from None
    except RecursionError:
        raise ConfigError(f"{path}: invalid YAML (nested too deeply)") from None


def read_overrides(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """The nested override tree of a YAML file with its ``_base_`` chain merged in (not yet
    validated against the dataclasses: ``load_config`` does that). ``path`` may name a shipped
    preset (``corridor``, ``datasets/corridor``: ``adapt.config.presets``); bases are relative to it."""
    path = presets.resolve(path, "config").resolve()
    if path in seen:
        raise ConfigError(f"{path}: _base_ cycle through {' -> '.join(map(str, seen))}")
    raw = read_yaml(path, "config")
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(raw).__name__}")
    merged: dict = {}
    for b in _base_names(path, raw.pop("_base_", [])):
        _deep_merge(merged, read_overrides(path.parent / b, seen + (path,)))
    _deep_merge(merged, raw)
    return merged


def _base_names(path: Path, bases) -> list[str]:
    """``_base_``'s file names: one string or a list of them, each a file name (relative to
    ``path``'s folder); anything else is refused naming ``path`` and the value."""
    names = [bases] if isinstance(bases, str) else bases
    if not isinstance(names, list):
        raise ConfigError(f"{path}: _base_ must be a file name or a list of file names, got {bases!r}")
    for i, b in enumerate(names):
        # a NUL byte is no path the OS takes (ValueError deep in pathlib), blank names the folder
        if not isinstance(b, str) or not b.strip() or "\0" in b:
            where = "_base_" if isinstance(bases, str) else f"_base_[{i}]"
            raise ConfigError(f"{path}: {where} must be a file name, got {b!r}")
    return names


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
    tree = read_overrides(Path(path)) if path else {}
    for item in overrides:
        _apply_override(tree, item)
    cfg = _build(Config, tree, "")
    validate(cfg)
    _check_names(cfg)
    _check_consistent(cfg)
    if not cfg.name:
        cfg = dataclasses.replace(cfg, name=default_name(cfg, path))
    return cfg


def default_name(cfg: Config, path: str | Path | None = None) -> str:
    """``<readable>-<hash6>``: the config file's stem (else data.root's folder), the head and
    a regime that trains, then a hash of the resolved config without its name and out_dir
    (where a run goes is no part of what it is)."""
    stem = Path(path).stem if path else Path(cfg.data.root).resolve().name
    parts = [stem, cfg.head.name] + ([cfg.train.regime] if cfg.train.regime != "none" else [])
    readable = re.sub(r"[^A-Za-z0-9._-]+", "_", "-".join(parts)).lstrip("._-")[:80] or "run"
    digest = hashlib.sha1(to_yaml(dataclasses.replace(cfg, name="", out_dir="")).encode()).hexdigest()[:6]
    return f"{readable}-{digest}"


def unknown_name(key: str, value, valid) -> ConfigError:
    """The error of a name that is not one of ``valid``: the closest valid name first, then all."""
    valid = sorted(valid)
    near = difflib.get_close_matches(str(value), valid, n=1)
    hint = f" (did you mean '{near[0]}'?)" if near else ""
    return ConfigError(f"{key}: unknown name {value!r}{hint}; valid: {', '.join(valid)}")


def _check_names(cfg: Config) -> None:
    """Names that pick a class from a registry, checked before anything is built (a typo in
    head.name must not cost a backbone load first)."""
    from adapt.data.formats import FORMATS
    from adapt.models.heads import HEADS
    from adapt.training.distill import METHODS
    from adapt.training.monitor import monitor_heads

    if cfg.head.name not in HEADS:
        raise unknown_name("head.name", cfg.head.name, HEADS)
    if cfg.train.distill not in METHODS:
        raise unknown_name("train.distill", cfg.train.distill, METHODS)
    if cfg.data.format not in FORMATS:
        raise unknown_name("data.format", cfg.data.format, FORMATS)
    offered = monitor_heads()
    for name in cfg.pretrain.monitor_heads:
        if name not in offered:
            raise unknown_name("pretrain.monitor_heads", name, offered)


def _check_consistent(cfg: Config) -> None:
    """The rules that tie fields of several sections together (each field's own range is its
    ``rule``; a section's own cross-field rule is its ``cross_check``; the distillation
    method's, its ``check``)."""
    from adapt.training.distill import METHODS

    t, d = cfg.train, cfg.dino
    if t.regime == "none":
        return
    if t.regime in ("backbone", "two_stage", "joint") and (problem := METHODS[t.distill].check(distill_settings(cfg))):
        raise ConfigError(problem)
    stages = {"train.epochs": t.epochs} | ({"train.head_epochs": t.head_epochs} if t.regime == "two_stage" else {})
    for key, epochs in stages.items():
        if d.warmup_teacher_temp_epochs > epochs:
            raise ConfigError(f"dino.warmup_teacher_temp_epochs={d.warmup_teacher_temp_epochs}: must be <= {key} ({epochs})")
    if t.steps_per_epoch * sum(stages.values()) > MAX_TOTAL_STEPS:
        raise ConfigError(
            f"train.steps_per_epoch={t.steps_per_epoch}: {' + '.join(stages)} = {sum(stages.values())} epochs of it exceed "
            f"{MAX_TOTAL_STEPS} optimiser steps (every schedule holds one value per step)"
        )


def distill_settings(cfg: Config) -> MethodSettings:
    """The plain values that ``train.distill``'s method reads (``MethodSettings``), for its
    check here and for ``adapt.commands.build`` to build it with."""
    from adapt.training.distill import MethodSettings

    c, v = cfg.crops, cfg.video
    return MethodSettings(
        n_global=c.n_global,
        n_local=c.n_local,
        global_size=c.global_size,
        local_size=c.local_size,
        global_scale=c.global_scale,
        local_scale=c.local_scale,
        clip_len=v.clip_len,
        student_temp=cfg.dino.student_temp,
        dora_objects=v.dora_objects,
        dora_sinkhorn_iters=v.dora_sinkhorn_iters,
        dora_sinkhorn_eps=v.dora_sinkhorn_eps,
        dora_precrop_scale=v.dora_precrop_scale,
    )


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

    origin = typing.get_origin(tp)
    if isinstance(value, _CliValue) and origin is Literal and all(isinstance(a, str) for a in typing.get_args(tp)):
        value = str(value)
    elif isinstance(value, _CliValue) and tp is not str:
        if origin is tuple and "," in value and not value.lstrip().startswith("["):
            # each item is parsed as the element type says, as a YAML list's would be
            value = [_CliValue(v.strip()) for v in value.split(",") if v.strip()]
        else:
            try:
                value = yaml.safe_load(value)
            except yaml.YAMLError:
                fail()
    if origin is Literal:
        # by type as well as value: 1 == True, but norm_last_layer=1 is not a boolean
        if not any(value == a and type(value) is type(a) for a in typing.get_args(tp)):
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
        if isinstance(value, str):
            # YAML 1.1 reads 1e-4 (no dot, unsigned exponent) as a string: take what float() takes
            try:
                value = float(value)
            except ValueError:
                fail()
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail()
        if not math.isfinite(value):
            raise ConfigError(f"{key}={value!r}: must be a finite number")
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
        if f"{prefix}{k}" in MOVED:
            new = MOVED[f"{prefix}{k}"]
            also = " (and the other heads' sections that have it)" if new.startswith("head.") else ""
            raise ConfigError(f"'{prefix}{k}' has moved to '{new}'{also}: the config's sections were split (docs/configuration.md)")
        if k not in hints:
            # a misspelt key of the old layout (head.clustrs) points at its new place
            moved = {key[len(prefix) :]: new for key, new in MOVED.items() if key.startswith(prefix) and "." not in key[len(prefix) :]}
            near = difflib.get_close_matches(str(k), names + list(moved), n=1)
            hint = f" (did you mean '{moved.get(near[0]) or prefix + near[0]}'?)" if near else ""
            raise ConfigError(f"unknown key '{prefix}{k}'{hint}; valid keys of {where}: {', '.join(names)}")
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
