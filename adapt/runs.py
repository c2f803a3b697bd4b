"""Run directories: every run records its resolved config, the code version and the packages."""

from __future__ import annotations

import json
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

from adapt.config import Config, to_yaml
from adapt.utils.io import atomic_write_json, atomic_write_text

PACKAGES = ("adapt", "torch", "torchvision", "timm", "faiss-cpu", "numpy", "pandas", "rerun-sdk", "pillow")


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
    out = {"python": platform.python_version()}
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


def prepare_run_dir(cfg: Config, argv: list[str] | None = None) -> Path:
    """Create ``<out_dir>/<name>/`` with config.yaml and meta.json (git sha, versions, command)."""
    run_dir = Path(cfg.out_dir) / cfg.name
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", to_yaml(cfg))
    argv = sys.argv if argv is None else argv
    atomic_write_json(
        run_dir / "meta.json",
        {
            "command": shlex.join(argv),
            "git_sha": git_sha(),
            "versions": package_versions(),
            "host": platform.node(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
    )
    return run_dir


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())
