"""Run directories: every run records its resolved config, the code version and the packages."""

from __future__ import annotations

import hashlib
import logging
import os
import platform
import random
import shlex
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np
import torch

from adapt.config import Config, read_yaml, to_yaml
from adapt.errors import ConfigError, DataError
from adapt.utils.confine import remove_tree
from adapt.utils.device import cpu_name, native_bf16
from adapt.utils.extras import version
from adapt.utils.io import atomic_write_json, atomic_write_text, remove_orphaned_temps, require_writable
from adapt.utils.paths import cache_dir

log = logging.getLogger(__name__)

PACKAGES = ("torch", "torchvision", "timm", "faiss-cpu", "numpy", "pandas", "rerun-sdk", "pillow")
# what a run wrote under its config; --overwrite by a run of another config moves them aside
RUN_OUTPUTS = (
    "config.yaml",
    "meta.json",
    "metrics.json",
    "per_query.jsonl",
    "per_query.student.jsonl",
    "per_query.teacher.jsonl",
    "model.pt",
    "train_log.jsonl",
    "monitor.jsonl",
    "pretrain.json",
    "checkpoints",
)
SUPERSEDED = "superseded"


def git_sha(repo: Path | None = None) -> str:
    """Commit of the code that ran, with ``-dirty`` when the tree has uncommitted changes."""
    repo = repo or Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=repo, capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return sha + ("-dirty" if dirty else "")


def package_versions() -> dict[str, str]:
    # the index's "adapt" is another project: this package's version is read under its own name
    out = {"python": platform.python_version(), "adapt": version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def config_sha1(config_yaml: str) -> str:
    """The hash metrics.json records of the config.yaml it was written under."""
    return hashlib.sha1(config_yaml.encode()).hexdigest()


def require_output_dirs(cfg: Config) -> None:
    """A read-only out_dir or cache dir fails now, not after the first traversal's extraction."""
    require_writable(cfg.out_dir, "out_dir")
    if descriptors := cache_dir(cfg.cache.descriptors_dir, "descriptors"):
        require_writable(descriptors, "cache.descriptors_dir")
    features = cache_dir(cfg.cache.features_dir, "features")
    if cfg.cache.features == "disk" and features:
        require_writable(features, "cache.features_dir")


def run_dir_of(cfg: Config) -> Path:
    """``<out_dir>/<name>``; a config that did not come through ``load_config`` may still
    lack the name it would have chosen."""
    if not cfg.name:
        raise ConfigError("name: empty; load the config with adapt.config.load_config, which names the run")
    return Path(cfg.out_dir) / cfg.name


def holds_other_config(run_dir: Path, cfg: Config) -> bool:
    """Whether ``run_dir`` holds a run whose config.yaml is not ``cfg``'s."""
    old = Path(run_dir) / "config.yaml"
    return old.is_file() and old.read_text() != to_yaml(cfg)


def claim_run_dir(run_dir: Path, cfg: Config, overwrite: bool, command: str) -> None:
    """The rule of every command that writes a run dir: one that holds another config's run
    is refused, unless ``overwrite`` (``--overwrite``), which moves that run to ``superseded/``
    when the new run starts. A run of the same config reruns, or resumes, in place."""
    if holds_other_config(run_dir, cfg) and not overwrite:
        resume = f" resume it with `adapt {command} --resume {run_dir}`," if command != "eval" else ""
        raise ConfigError(
            f"{run_dir} holds a run of another config;{resume} choose another name=, or add --overwrite to move it to {Path(run_dir) / SUPERSEDED}/"
        )


def supersede(run_dir: Path) -> None:
    """Move the run in ``run_dir`` to ``superseded/`` (replacing an older one), so no result
    is ever read beside a config it was not made with."""
    aside = run_dir / SUPERSEDED
    remove_tree(aside, run_dir)
    aside.mkdir()
    for name in RUN_OUTPUTS:
        if (run_dir / name).exists():
            os.replace(run_dir / name, aside / name)
    log.warning("%s held another run: its config and results moved to %s", run_dir, aside)


def prepare_run_dir(cfg: Config, argv: list[str] | None = None, overwrite: bool = False, command: str = "train") -> Path:
    """Create ``<out_dir>/<name>/`` with config.yaml and meta.json (git sha, versions, command).

    The caller holds the run dir's lock (``adapt.utils.lock.exclusive``) and has already
    checked that a checkpoint there may be resumed: this is the first write of the run. It
    removes the temp files of writes a killed process left; a run of another config there is
    refused, or with ``overwrite`` moved aside first (``claim_run_dir``)."""
    run_dir = run_dir_of(cfg)
    claim_run_dir(run_dir, cfg, overwrite, command)
    run_dir.mkdir(parents=True, exist_ok=True)
    remove_orphaned_temps(run_dir)
    if holds_other_config(run_dir, cfg):
        supersede(run_dir)
    atomic_write_text(run_dir / "config.yaml", to_yaml(cfg))
    argv = sys.argv if argv is None else argv
    atomic_write_json(
        run_dir / "meta.json",
        {
            "command": shlex.join(argv),
            "git_sha": git_sha(),
            "versions": package_versions(),
            "host": platform.node(),
            # the digits of a result hold per machine: oneDNN and the BLAS pick kernels by CPU
            "cpu": cpu_name(),
            "cpu_native_bf16": native_bf16(torch.device("cpu")),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
    )
    return run_dir


# what metrics.json records of its config, by where config.yaml holds it
RECORDED_SETTINGS = {
    "name": "name",
    "backbone": "model.backbone",
    "head": "head.name",
    "database": "data.database",
    "split": "eval.split",
    "regime": "train.regime",
}


def check_results_config(run_dir: Path, metrics: dict) -> None:
    """DataError when ``metrics`` (the run's metrics.json) is not the result of the run dir's
    config.yaml: a table would print one config's results under another's. The error names
    the first recorded setting that differs, else the two hashes. A metrics.json without a
    config sha1 (written before configs were hashed, or edited) passes only where no
    config.yaml lies beside it to contradict."""
    path = Path(run_dir) / "config.yaml"
    recorded = metrics.get("config_sha1")
    if not path.is_file():
        if recorded is not None:
            raise DataError(f"{run_dir}: metrics.json without the config.yaml it was written under")
        return
    tree = read_yaml(path, "config")
    actual = config_sha1(path.read_text())
    if recorded == actual:
        return
    if differs := _recorded_difference(metrics, tree):
        raise DataError(f"{run_dir}: metrics.json is the result of another config than its config.yaml ({differs}); rerun it")
    if recorded is None:
        raise DataError(
            f"{run_dir}: metrics.json records no config_sha1 (written before adapt hashed configs, or edited), so nothing shows it is the result of its config.yaml; rerun it"
        )
    raise DataError(
        f"{run_dir}: metrics.json is the result of another config than its config.yaml (config sha1 {str(recorded)[:12]} in metrics.json, {actual[:12]} of config.yaml); rerun it"
    )


def _recorded_difference(metrics: dict, tree) -> str:
    """The first setting that metrics.json records otherwise than the config tree holds it,
    as "KEY: VALUE in metrics.json, SETTING: VALUE in config.yaml"; "" if none does."""
    for key, setting in RECORDED_SETTINGS.items():
        value = tree
        for part in setting.split("."):
            value = value.get(part) if isinstance(value, dict) else None
        if key in metrics and value is not None and metrics[key] != value:
            return f"{key}: {metrics[key]!r} in metrics.json, {setting}: {value!r} in config.yaml"
    return ""
