"""Shipped presets: every spelling of a name resolves to its file, every preset loads with its
``_base_`` chain, and an unknown name fails in one line that lists them."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from adapt.cli import main
from adapt.commands.grid import load_grid
from adapt.config import load_config, presets
from adapt.errors import ConfigError
from adapt.utils.paths import REPO_ROOT

CONFIGS = REPO_ROOT / "configs"


@pytest.fixture
def elsewhere(tmp_path, monkeypatch) -> Path:
    """A working directory outside the clone, as after installing the wheel."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_names_are_every_yaml_split_by_kind():
    files = sorted(p.relative_to(CONFIGS).with_suffix("").as_posix() for p in CONFIGS.rglob("*.yaml"))
    configs, grids = presets.preset_names("config"), presets.preset_names("grid")
    assert sorted(configs + grids) == files
    assert grids and all(n.startswith("grids/") for n in grids)
    assert "datasets/corridor" in configs and "demo" in configs


@pytest.mark.parametrize(
    "spelling, expected",
    [
        ("corridor", "datasets/corridor"),
        ("datasets/corridor", "datasets/corridor"),
        ("datasets/corridor.yaml", "datasets/corridor"),
        ("configs/datasets/corridor.yaml", "datasets/corridor"),
        ("./configs/datasets/corridor.yml", "datasets/corridor"),
        ("demo", "demo"),
        ("configs/demo.yaml", "demo"),
        ("generic", "pretrain/generic"),
        ("dora_vits16", "backbones/dora_vits16"),
    ],
)
def test_config_spellings(elsewhere, spelling, expected):
    assert presets.resolve(spelling, "config") == CONFIGS / f"{expected}.yaml"


@pytest.mark.parametrize(
    "spelling, expected",
    [
        ("demo", "grids/demo"),
        ("grids/demo", "grids/demo"),
        ("configs/grids/table1.yaml", "grids/table1"),
        ("study_val", "grids/study_val"),
    ],
)
def test_grid_spellings(elsewhere, spelling, expected):
    assert presets.resolve(spelling, "grid") == CONFIGS / f"{expected}.yaml"


def test_an_existing_file_wins_over_a_preset(elsewhere):
    (elsewhere / "corridor").write_text("seed: 3\n")
    assert presets.resolve("corridor", "config") == Path("corridor")
    assert load_config("corridor").seed == 3
    assert presets.resolve(elsewhere / "absent.yaml", "config") == elsewhere / "absent.yaml"  # absolute: never a preset


@pytest.mark.parametrize(
    "spelling, kind, message",
    [
        ("nosuch", "config", r"config file not found: nosuch, and no preset of that name \(presets: backbones/dino_vits16, .*datasets/corridor"),
        ("grids/demo", "config", "the preset of that name is a grid, not a config"),
        ("study_val", "config", "the preset of that name is a grid, not a config"),
        ("corridor", "grid", "the preset of that name is a config, not a grid"),
        ("nosuch", "grid", r"grid file not found: nosuch, and no preset of that name \(presets: grids/demo, "),
    ],
)
def test_unknown_names_fail_in_one_line(elsewhere, spelling, kind, message):
    with pytest.raises(ConfigError, match=message) as e:
        presets.resolve(spelling, kind)
    assert "\n" not in str(e.value)


def test_an_ambiguous_last_part_names_the_candidates(tmp_path, monkeypatch):
    root = tmp_path / "configs"
    for name in ("datasets/x", "backbones/x"):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / f"{name}.yaml").write_text("{}\n")
    monkeypatch.setattr(presets, "presets_dir", lambda: root)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match="config 'x' is ambiguous: one of backbones/x, datasets/x"):
        presets.resolve("x", "config")


@pytest.mark.parametrize("name", presets.preset_names("config"))
def test_every_config_preset_loads_by_name_outside_a_clone(elsewhere, name):
    assert load_config(name) == load_config(CONFIGS / f"{name}.yaml")


@pytest.mark.parametrize("name", presets.preset_names("grid"))
def test_every_grid_preset_loads_by_name_outside_a_clone(elsewhere, name):
    grid = load_grid(name.removeprefix("grids/"))
    assert grid.cells and grid.path == CONFIGS / f"{name}.yaml"


def test_bases_resolve_inside_a_packaged_copy(tmp_path, monkeypatch):
    """As in a wheel: the presets live in a folder of their own and nothing else is near."""
    packaged = tmp_path / "site-packages" / "adapt" / "configs"
    shutil.copytree(CONFIGS, packaged)
    monkeypatch.setattr(presets, "presets_dir", lambda: packaged)
    monkeypatch.chdir(tmp_path)
    assert presets.resolve("paper", "config") == packaged / "paper.yaml"
    assert load_config("paper") == load_config(CONFIGS / "paper.yaml")  # its _base_ is backbones/dora_vits16
    assert [c.cfg for c in load_grid("demo").cells] == [c.cfg for c in load_grid(CONFIGS / "grids" / "demo.yaml").cells]


def test_cli_takes_a_preset_name(elsewhere, capsys):
    assert main(["config", "show", "corridor", "seed=4"]) == 0
    out = capsys.readouterr().out
    assert "format: vprbench" in out and "seed: 4" in out
    assert main(["config", "show", "nosuch"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("adapt: error: config file not found: nosuch") and "\n" not in err
