"""The shipped YAML presets (``configs/``), found from a checkout or an installed wheel.

A CONFIG or GRID argument that is not an existing file is a preset name: its path under
``configs/`` without ``.yaml`` (``demo``, ``datasets/corridor``, ``grids/demo``), or just the last
part when that is unique among presets of its kind (``corridor``). A leading ``configs/`` and the
``.yaml`` suffix are ignored, so docs/configuration.md's ``configs/datasets/corridor.yaml`` also
works outside a clone. Config commands see every preset but the grids; ``adapt grid`` sees the grids.
``_base_`` and grid ``base`` paths are relative to their file, so they resolve among the presets.
"""

from __future__ import annotations

from pathlib import Path

from adapt.errors import ConfigError
from adapt.utils.paths import checkout_root

GRIDS = "grids"


def presets_dir() -> Path:
    """``adapt/configs`` inside a wheel (pyproject.toml maps ``configs/`` there), else the
    checkout's ``configs/``."""
    packaged = Path(__file__).resolve().parent / "configs"
    if packaged.is_dir():
        return packaged
    root = checkout_root()
    if root is None:
        raise ConfigError(f"no presets: neither {packaged} nor a source checkout's configs/ exists (a broken install?)")
    return root / "configs"


def preset_names(kind: str) -> list[str]:
    """Every preset of ``kind`` ("config" or "grid") by its name, sorted."""
    root = presets_dir()
    names = sorted(p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.yaml"))
    return [n for n in names if (n.split("/")[0] == GRIDS) == (kind == "grid")]


def resolve(path: str | Path, kind: str) -> Path:
    """``path`` itself if it exists, is absolute or names no preset shape; else the preset file.
    An unknown name fails in one line listing the presets."""
    path = Path(path)
    if path.exists() or path.is_absolute():
        return path
    name = path.as_posix()
    name = name.removeprefix("./").removeprefix("configs/")
    for suffix in (".yaml", ".yml"):
        name = name.removesuffix(suffix)
    names = preset_names(kind)
    if name in names:
        return presets_dir() / f"{name}.yaml"
    by_last = [n for n in names if n.rsplit("/", 1)[-1] == name]
    if len(by_last) == 1:
        return presets_dir() / f"{by_last[0]}.yaml"
    if len(by_last) > 1:
        raise ConfigError(f"{kind} '{path}' is ambiguous: one of {', '.join(by_last)}")
    other = "grid" if kind == "config" else "config"
    if name in preset_names(other) or any(n.rsplit("/", 1)[-1] == name for n in preset_names(other)):
        raise ConfigError(f"{kind} file not found: {path}; the preset of that name is a {other}, not a {kind}")
    raise ConfigError(f"{kind} file not found: {path}, and no preset of that name (presets: {', '.join(names)})")
