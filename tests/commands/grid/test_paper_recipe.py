"""Every Table I / Table II cell runs the paper's recipe, except where its row says otherwise."""

import functools

import pytest

from adapt.commands.grid import load_grid
from adapt.config import load_config
from adapt.utils.paths import REPO_ROOT

GRIDS = REPO_ROOT / "configs" / "grids"

# Sec. IV-B "Training details", written out here rather than read from configs/paper.yaml
PAPER = {
    "model.backbone": "vit_small_patch16_224",  # DoRA ViT-S/16
    "model.weights": "checkpoints/dora_vits16_wt_venice.pth",
    "data.image_size": (224, 224),
    "data.crop_ratio": 0.875,  # resize 256, centre crop 224
    "data.splits": (0.6, 0.0, 0.4),  # 40 % test held out
    "eval.split": "test",
    "head.name": "salad",
    "head.salad.clusters": 256,
    "train.regime": "joint",
    "crops.n_global": 1,
    "crops.n_local": 8,
    "crops.global_size": 224,
    "crops.local_size": 112,
    "optim.lr": 5e-4,
    "optim.lr_batch": 16,  # 5e-4 * bs / 256 with one bs for every regime
    "optim.min_lr": 1e-6,
    "train.batch_dist": 16,
    "train.batch_ret": 64,
    "train.epochs": 20,
    "optim.warmup_epochs": 10,
    "train.head_epochs": 20,
    "train.steps_per_epoch": 0,
    "dino.ema_momentum": 0.996,
    "dino.ema_momentum_end": 1.0,
    "optim.weight_decay": 0.04,
    "optim.weight_decay_end": 0.4,
    "train.l_ret": 1.0,
    "train.l_dist": 1.0,
    "infonce.temp": 0.07,
    "infonce.pos_window": 3,
    "lowlight.enabled": False,
    "eval.network": "auto",
}

DINO = {"model.backbone": "vit_small_patch16_224.dino", "model.weights": "auto"}
DINOV2 = {"model.backbone": "vit_small_patch14_dinov2.lvd142m", "model.weights": "auto"}
FROZEN = {"train.regime": "two_stage", "infonce.pos_window": 1}  # Table II's "1st DoRA, 2nd aggregation" at +-1

# what each row of the paper says differs from the recipe, and nothing else
ALLOWED = {
    "table1": {
        "dino_gem": {**DINO, "head.name": "gem", "train.regime": "none"},
        "dinov2_gem": {**DINOV2, "head.name": "gem", "train.regime": "none"},
        "dora_gem": {"head.name": "gem", "train.regime": "none"},
        "dora_gem_video": {"head.name": "gem", "train.regime": "backbone", "infonce.pos_window": 1},
        "dora_salad_frozen": {"train.regime": "head", "infonce.pos_window": 1},
        "dora_salad_joint": {},
    },
    "table2": {
        "gem": {"head.name": "gem", "train.regime": "backbone", "infonce.pos_window": 1},
        "salad_frozen": FROZEN,
        "salad_lowlight": {**FROZEN, "lowlight.enabled": True},
        "crisalad_frozen": {**FROZEN, "head.name": "crisalad"},
        "crisalad_lowlight": {**FROZEN, "head.name": "crisalad", "lowlight.enabled": True},
        "salad_window3": {"train.regime": "two_stage"},
        "salad_joint": {},
        "salad_joint_320": {"data.image_size": (320, 320)},
    },
}


def value(cfg, key: str):
    return functools.reduce(getattr, key.split("."), cfg)


@pytest.mark.parametrize("name", ["table1", "table2"])
def test_every_cell_carries_the_paper_recipe(name):
    grid = load_grid(GRIDS / f"{name}.yaml")
    seen = set()
    for cell in grid.cells:
        setting = cell.id.split("__")[1]
        seen.add(setting)
        expected = {**PAPER, **ALLOWED[name][setting]}
        wrong = {k: value(cell.cfg, k) for k, v in expected.items() if value(cell.cfg, k) != v}
        assert not wrong, f"{cell.id}: {wrong}"
    assert seen == set(ALLOWED[name])
    # every row distils as paper.yaml says (the paper's distillation is DoRA's, whichever name it has)
    assert {c.cfg.train.distill for c in grid.cells} == {load_config(GRIDS.parent / "paper.yaml").train.distill}


def test_every_dataset_and_seed_is_there():
    t2 = load_grid(GRIDS / "table2.yaml")
    assert {c.id.split("__")[0] for c in t2.cells} == {"st_lucia", "gardens", "oxford", "places17"}
    assert {c.cfg.seed for c in t2.cells} == {0, 1, 2}


def test_the_320_row_has_more_patches_than_clusters():
    for name in ("table2", "gardens_point_day"):
        cells = [c for c in load_grid(GRIDS / f"{name}.yaml").cells if "salad_joint_320" in c.id]
        assert cells and all(c.cfg.data.image_size == (320, 320) and c.cfg.head.salad.clusters == 256 for c in cells)
        assert (320 // 16) ** 2 == 400 > 256
        assert all(c.labels["aggregation"] == "SALAD (joint, 320 px)" for c in cells)


def test_gardens_point_day_runs_the_table2_rows():
    t2 = load_grid(GRIDS / "table2.yaml")
    day = load_grid(GRIDS / "gardens_point_day.yaml")
    for cell in day.cells:
        twin = next(c for c in t2.cells if c.id == cell.id.replace("gardens_day__", "gardens__"))
        # the same recipe; only where the data is and which traversals differ
        assert cell.cfg.train == twin.cfg.train and cell.cfg.head == twin.cfg.head and cell.cfg.model == twin.cfg.model
        assert cell.cfg.data.image_size == twin.cfg.data.image_size and cell.cfg.data.crop_ratio == twin.cfg.data.crop_ratio
