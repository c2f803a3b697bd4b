"""The issue's acceptance commands on the real data in ../shared/data (skipped when absent)."""

import json

import pytest

from adapt.cli import main
from adapt.utils.paths import REPO_ROOT

pytestmark = pytest.mark.shared_data


def run(tmp_path, config, root, *extra):
    return main(
        ["eval", str(REPO_ROOT / config), f"data.root={root}", "model.weights=none", f"out_dir={tmp_path}", "cache.descriptors_dir=", "name=it", *extra]
    )


def test_gardens_point_day_pair_random_vit(gardens_point_root, tmp_path, capsys):
    assert run(tmp_path, "configs/datasets/gardens_point.yaml", gardens_point_root, "data.queries=day_right", "data.database=day_left") == 0
    out = capsys.readouterr().out
    assert "day_right -> day_left: R@1" in out and "R@10" in out
    m = json.loads((tmp_path / "it" / "metrics.json").read_text())["queries"]["day_right"]
    assert m["queries"] == 37 and m["database_size"] == 37  # the 20 % test block after a 3-frame guard
    # random-init features still carry low-level image statistics; chance R@1 would be ~7/37
    assert m["R@10"] > m["R@1"] > 0.19


def test_gardens_point_paper_pair_names_missing_night(gardens_point_root, tmp_path, capsys):
    assert run(tmp_path, "configs/datasets/gardens_point.yaml", gardens_point_root) == 2
    assert "no traversal 'night_right'; available: day_left, day_right" in capsys.readouterr().err


def test_corridor_vprbench_random_vit(corridor_root, tmp_path, capsys):
    assert run(tmp_path, "configs/datasets/corridor.yaml", corridor_root, "eval.split=all") == 0
    m = json.loads((tmp_path / "it" / "metrics.json").read_text())["queries"]["query"]
    assert m["queries"] == 111
    assert 0 < m["R@1"] <= m["R@5"] <= m["R@10"] <= 1
    assert "query -> ref: R@1" in capsys.readouterr().out
