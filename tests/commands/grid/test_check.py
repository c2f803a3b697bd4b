"""``adapt grid --check`` on the shared Gardens Point copy: every paper cell builds its model,
data plan and first batches and runs one forward pass, at toy sizes and without DoRA weights."""

import pytest
import yaml

from adapt.cli import main
from adapt.training.loop import StageRunner
from adapt.utils.paths import REPO_ROOT

GRID = str(REPO_ROOT / "configs" / "grids" / "gardens_point_day.yaml")
# toy sizes for everything but what decides feasibility (batch_ret 64, the +-k windows, splits)
CHEAP = [
    "model.weights=none",
    "model.depth=2",
    "data.image_size=[32,32]",
    "eval.batch_size=16",
    "runtime.precision=fp32",
    "train.batch_dist=2",
    "video.clip_len=2",
    "crops.n_local=2",
    "crops.global_size=32",
    "crops.local_size=16",
    "dino.out_dim=64",
    "dino.hidden=64",
    "dino.bottleneck=32",
    *(f"head.{h}.{k}" for h in ("salad", "crisalad") for k in ("clusters=8", "cluster_dim=8", "token_dim=16", "hidden=32")),
]


@pytest.mark.shared_data
def test_every_gardens_point_day_setting_passes_the_check(gardens_point_root, monkeypatch, capsys):
    forwards = []
    real = StageRunner.losses

    def counted(self, stage, batch, *args):
        forwards.append((yaml.safe_load(self.s.config_yaml)["name"], stage.name, len(batch.get("anchor", ())), len(batch.get("teacher", ()))))
        return real(self, stage, batch, *args)

    monkeypatch.setattr(StageRunner, "losses", counted)
    code = main(["grid", GRID, "--check", "--only", "*__seed0", "--set", f"data.root={gardens_point_root}", *CHEAP])
    out = capsys.readouterr()
    lines = [line for line in out.out.splitlines() if line.startswith("[")]
    assert len(lines) == 8 and "8 of 24 cells checked" in out.out
    # needs the single-traversal InfoNCE batches: before them, a batch of 64 anchors at +-3
    # could not be drawn from the 120-frame train block (salad_window3, salad_joint, salad_joint_320)
    assert code == 0, out.err
    assert all(": ok (" in line for line in lines), lines
    stages = {(cell, stage) for cell, stage, *_ in forwards}
    # the paper's +-3 rows really ran: window3's head stage and the joint stage; their plans at
    # 64 anchors were made, their forward passes at the smallest batches that run each branch
    assert {
        ("gardens_day__salad_window3__seed0", "backbone"),
        ("gardens_day__salad_window3__seed0", "head"),
        ("gardens_day__salad_joint__seed0", "joint"),
    } <= stages
    joint = next(f for f in forwards if f[:2] == ("gardens_day__salad_joint__seed0", "joint"))
    assert joint[2] == 2 and joint[3] == 1
    # at toy sizes the 320 px row is the joint row's setting: checked once
    assert "gardens_day__salad_joint_320__seed0: ok (the setting of gardens_day__salad_joint__seed0)" in out.out
    assert len(forwards) == len(stages)


@pytest.mark.shared_data
def test_a_cell_that_cannot_be_built_fails_the_check_with_one_line(gardens_point_root, tmp_path, capsys):
    missing = tmp_path / "dora_vits16.pth"
    args = ["grid", GRID, "--check", "--only", "gardens_day__gem__seed0", "--set", f"data.root={gardens_point_root}", *CHEAP]
    assert main([*args, f"model.weights={missing}"]) == 1
    err = capsys.readouterr().err.splitlines()
    fail = next(line for line in err if line.startswith("fails: gardens_day__gem__seed0: "))
    assert str(missing) in fail and "1 cell(s) would fail" in err
    assert not (tmp_path / "runs").exists()


def test_seeds_of_one_setting_are_checked_once(tmp_path, capsys):
    from adapt.commands.grid import check_cells, load_grid

    (tmp_path / "base.yaml").write_text("data:\n  queries: [night]\n")
    (tmp_path / "g.yaml").write_text(
        yaml.safe_dump(
            {
                "base": "base.yaml",
                "out_dir": str(tmp_path / "runs"),
                "axes": {
                    "setting": {"a": {"features": "A"}, "b": {"features": "B", "overrides": {"head.name": "salad"}}},
                    "seed": {"key": "seed", "values": [0, 1, 2]},
                },
            }
        )
    )
    grid = load_grid(tmp_path / "g.yaml")
    seen = []
    outcomes = check_cells(list(grid.cells), lambda cfg: seen.append((cfg.head.name, cfg.seed)), progress=True)
    assert seen == [("gem", 0), ("salad", 0)] and [o.status for o in outcomes] == ["ok"] * 6
    assert "seed2__a: ok (the setting of seed0__a)" in capsys.readouterr().out
