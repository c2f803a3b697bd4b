"""How ``adapt route adapt`` resolves its config: route defaults under the user's settings."""

from __future__ import annotations

import pytest
from PIL import Image

from adapt.errors import ConfigError, DataError
from adapt.routes.adaptation import route_config
from adapt.routes.ingest import ingest
from adapt.routes.store import RouteStore


@pytest.fixture
def store(tmp_path, recordings) -> RouteStore:
    s = RouteStore(tmp_path / "routes", "r")
    ingest(s, [recordings["mcap"], recordings["ros1"]])
    return s


def test_route_defaults(store):
    cfg, info, _ = route_config(store, None, [])
    assert (cfg.train.regime, cfg.head.name, cfg.infonce.pos_window, cfg.data.window) == ("joint", "salad", 2, 2)
    assert cfg.train.traversals == ("drive_ros2", "drive_ros1") and cfg.data.database == "drive_ros2"
    assert cfg.data.queries == ("drive_ros1",) and cfg.data.format == "route" and cfg.name == info["key"]
    assert route_config(store, None, [])[1]["key"] == info["key"]  # same route, same config: same run
    assert route_config(store, None, ["train.epochs=3"])[1]["key"] != info["key"]


def test_user_settings_win(store, tmp_path):
    base = tmp_path / "base.yaml"
    base.write_text("infonce:\n  pos_window: 5\n")
    cfg_file = tmp_path / "mine.yaml"
    cfg_file.write_text("_base_: base.yaml\nhead:\n  name: gem\n")
    cfg, _, _ = route_config(store, str(cfg_file), ["train.regime=head"])
    assert (cfg.infonce.pos_window, cfg.head.name, cfg.train.regime) == (5, "gem", "head")
    assert cfg.data.window == 2  # the frame-rate window still sets what the user left alone
    with pytest.raises(ConfigError, match="train.traversals: set by `adapt route adapt`"):
        route_config(store, None, ["train.traversals=[drive_ros1]"])


def test_clockless_route_keeps_the_configured_window(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(6):
        Image.new("RGB", (16, 16), (i * 40, 0, 0)).save(folder / f"frame_{i:04d}.png")
    s = RouteStore(tmp_path / "routes", "r")
    ingest(s, [folder])
    assert s.meta("frames")["clock"] == "frame index" and s.meta("frames")["frame_rate_hz"] is None
    cfg, info, _ = route_config(s, None, [])
    assert cfg.infonce.pos_window == 3 and cfg.data.database == "frames.even" and "self-check" in info["evaluation"]
    with pytest.raises(DataError, match="no route 'other'"):
        route_config(RouteStore(tmp_path / "routes", "other"), None, [])


def _short_route(tmp_path, frames: int = 20) -> RouteStore:
    """Three short recordings (image folders of ``frames`` frames): far fewer frames than the
    default batches of a step."""
    from tests.conftest import place_image, write_image

    store = RouteStore(tmp_path / "routes", "short")
    sources = []
    for seed in range(3):
        folder = tmp_path / f"rec{seed}"
        for i in range(frames):
            write_image(folder / f"{i:06d}.jpg", place_image(i, size=(16, 16), seed=seed))
        sources.append(folder)
    ingest(store, sources)
    return store


def test_a_short_route_fits_its_batches_with_a_notice(tmp_path, capsys):
    from adapt.commands.build import build_plan_maker, train_traversals
    from adapt.training.distributed import World
    from adapt.training.plan import TrainFrames

    store = _short_route(tmp_path)
    cfg, _, _ = route_config(store, None, ["train.steps_per_epoch=1"])
    err = capsys.readouterr().out.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("route 'short' is short: train.batch_ret 64 -> ")
    assert "train.batch_dist 16 -> " in err[0]
    assert 2 <= cfg.train.batch_ret < 64 and 1 <= cfg.train.batch_dist < 16
    data = TrainFrames(train_traversals(build_route_of(cfg), cfg))
    plan = build_plan_maker(cfg, data, World()).plan(0, 0, retrieval=True, distill=True)
    assert len(plan.retrieval[0]) == cfg.train.batch_ret
    # a batch the user set is theirs: it stays, and fails naming the key
    cfg, _, _ = route_config(store, None, ["train.batch_ret=64"])
    assert cfg.train.batch_ret == 64
    with pytest.raises(ConfigError, match="train.batch_ret"):
        build_plan_maker(cfg, TrainFrames(train_traversals(build_route_of(cfg), cfg)), World())


def build_route_of(cfg):
    from adapt.commands.build import build_route

    return build_route(cfg.data)


def test_offline_default_weights_name_the_release_and_the_checkpoint_made_here(tmp_path, hub_cache, monkeypatch, capsys):
    from adapt.cli import main
    from adapt.models.aliases import DINO_URL
    from adapt.utils.paths import REPO_ROOT
    from tests.routes.conftest import TINY_ROUTE

    store = _short_route(tmp_path)
    monkeypatch.chdir(REPO_ROOT)
    # the default backbone (DINO ViT-S/16, model.weights=auto), the hub offline and its cache empty
    tiny = [o for o in TINY_ROUTE if not o.startswith(("model.backbone=", "model.weights="))]
    assert main(["route", "adapt", "--root", str(tmp_path / "routes"), "short", *tiny]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("adapt: error: ")]
    assert len(err) == 1 and "no pretrained weights for 'vit_small_patch16_224.dino'" in err[0] and DINO_URL in err[0]
    hint = "; or start from the generic ViT-S/16 made here: "
    assert hint in err[0]
    # what it names is what `adapt route adapt NAME [overrides]` takes, and it names the checkpoint made here
    overrides = err[0].split(hint)[1].split()
    assert overrides == ["model.backbone=vit_small_patch16_224", "model.weights=experiments/pretrain/generic_vits16.safetensors"]
    cfg, _, _ = route_config(store, None, [*tiny, *overrides])
    assert (REPO_ROOT / cfg.model.weights).is_file() and cfg.model.backbone == "vit_small_patch16_224"
