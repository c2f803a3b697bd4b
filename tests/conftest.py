"""Fixtures that write small real-format datasets into tmp folders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from adapt.utils.paths import shared_data

# a 2-block ViT-S at 32 px: the real architecture, fast enough for unit tests
TINY_MODEL = ["model.backbone=vit_small_patch16_224", "model.depth=2", "model.weights=none", "data.image_size=[32,32]", "eval.batch_size=8"]


def place_image(index: int, size=(40, 48), seed: int = 0, noise: float = 8.0) -> np.ndarray:
    """A smooth pattern unique to place ``index``; other seeds add pixel noise (another pass)."""
    h, w = size
    yy, xx = np.mgrid[0:h, 0:w] / max(h, w)
    rng = np.random.default_rng(1000 + index)
    f = rng.uniform(1, 4, size=(3, 2))
    ph = rng.uniform(0, 6.3, size=3)
    img = np.stack([np.sin(6.3 * (f[c, 0] * xx + f[c, 1] * yy) + ph[c]) for c in range(3)], -1)
    img = (img * 0.5 + 0.5) * 255
    img += np.random.default_rng(seed * 7919 + index).normal(0, noise, img.shape) * (seed > 0)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_image(path: Path, array: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(array).save(path)
    return path


def write_generic_traversal(folder: Path, n: int, seed: int, condition: str = "day", poses: bool = True, spacing: float = 1.0):
    for i in range(n):
        write_image(folder / "frames" / f"{i:06d}.jpg", place_image(i, seed=seed))
    if poses:
        rows = ["frame,t,x,y,yaw"] + [f"{i:06d}.jpg,{i * 0.1:.3f},{i * spacing:.3f},{0.5 * seed:.3f},0.0" for i in range(n)]
        (folder / "poses.csv").write_text("\n".join(rows) + "\n")
    (folder / "meta.json").write_text(json.dumps({"name": folder.name, "condition": condition}))


@pytest.fixture
def generic_route(tmp_path) -> Path:
    """Three 30-frame traversals of one route in the generic format, 10 m between frames: the
    default 25 m radius matches +-2 frames and its metric guard leaves a 3-frame test block."""
    root = tmp_path / "route"
    for seed, name in enumerate(["day", "day_offset", "night"]):
        write_generic_traversal(root / name, 30, seed, condition="night" if name == "night" else "day", spacing=10.0)
    return root


@pytest.fixture
def train_route(tmp_path) -> Path:
    """Three 40-frame traversals 10 m apart: 24-frame train blocks, enough for tiny training runs."""
    root = tmp_path / "route"
    for seed, name in enumerate(["day", "day_offset", "night"]):
        write_generic_traversal(root / name, 40, seed, spacing=10.0)
    return root


def _shared(name: str) -> Path:
    root = shared_data(name)
    if root is None:
        pytest.skip(f"../shared/data/{name} not present (set ADAPT_SHARED_DATA)")
    return root


@pytest.fixture
def gardens_point_root() -> Path:
    return _shared("gardens_point_walking")


@pytest.fixture
def corridor_root() -> Path:
    return _shared("corridor")


@pytest.fixture(autouse=True)
def _offline(monkeypatch, tmp_path):
    """No test may touch the network: the hub is 'unreachable' unless a test fakes its cache;
    nor the user's home: caches (adapt.utils.paths.user_cache) go to the test's tmp folder."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("ADAPT_CACHE", str(tmp_path / "adapt-cache"))


def write_hub_checkpoint(hub: Path, repo: str, state: dict, revision: str = "0123abc") -> Path:
    """``state`` as huggingface_hub lays out a downloaded ``repo`` in the cache ``hub``:
    ``models--<org>--<name>/snapshots/<revision>/model.safetensors`` and ``refs/main``."""
    from safetensors.torch import save_file

    folder = hub / f"models--{repo.replace('/', '--')}"
    snapshot = folder / "snapshots" / revision
    snapshot.mkdir(parents=True)
    save_file({k: v.contiguous() for k, v in state.items()}, snapshot / "model.safetensors")
    (folder / "refs").mkdir()
    (folder / "refs" / "main").write_text(revision)
    return snapshot / "model.safetensors"


@pytest.fixture
def hub_cache(tmp_path, monkeypatch) -> Path:
    """An empty Hugging Face hub cache of the test's own, for this process and those it starts
    (``HF_HUB_CACHE``); the hub stays offline (``_offline``), so nothing is ever fetched."""
    import huggingface_hub.constants as hub_constants

    hub = tmp_path / "hub"
    hub.mkdir()
    monkeypatch.setenv("HF_HUB_CACHE", str(hub))
    # huggingface_hub read HF_HUB_CACHE when it was imported: this process sees it through the constant
    monkeypatch.setattr(hub_constants, "HF_HUB_CACHE", str(hub))
    return hub


@pytest.fixture
def dino_in_hub_cache(hub_cache) -> dict:
    """A 2-block ViT-S state dict cached as timm's DINO ViT-S/16 (vit_small_patch16_224.dino);
    returns the state dict written."""
    import timm
    import torch

    with torch.random.fork_rng():
        torch.manual_seed(5)
        state = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, depth=2).state_dict()
    write_hub_checkpoint(hub_cache, "timm/vit_small_patch16_224.dino", state)
    return state


# the end-to-end modules (they train, export, render, launch processes or open a browser):
# `pytest -m "not slow"` (make test-fast) leaves them out; make test runs them too
SLOW_MODULES = (
    "tests/commands/grid/",
    "tests/commands/test_export.py",
    "tests/commands/test_fit.py",
    "tests/commands/test_loading.py",
    "tests/commands/test_pretrain.py",
    "tests/commands/test_start.py",
    "tests/data/test_splits.py",
    "tests/evaluation/test_evaluate.py",
    "tests/evaluation/test_evaluate_sequence.py",
    "tests/hardening/",
    "tests/inspect/",
    "tests/integration/",
    "tests/reports/test_study.py",
    "tests/routes/",
    "tests/synth/",
    "tests/test_readme.py",
    "tests/training/",
    "tests/utils/test_extras.py",
)


def pytest_collection_modifyitems(config, items):
    root = Path(__file__).resolve().parent.parent
    for item in items:
        path = Path(item.fspath).resolve().relative_to(root).as_posix()
        if path.startswith(SLOW_MODULES):
            item.add_marker(pytest.mark.slow)
