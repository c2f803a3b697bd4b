"""The pretraining corpus: reserved seeds, draws, determinism, corpus.json and the generic reader;
and the world variety it is built from (families, skylines, weather)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from adapt.data.formats.generic import load
from adapt.errors import ConfigError, DataError
from adapt.synth import CONDITIONS, Variety, WorldParams, build_world, corpus_montage, draw_route, render_corpus, render_frame
from adapt.synth.corpus import CONDITION_WEIGHTS, parse_seeds
from adapt.synth.families import FAMILIES
from adapt.synth.sky import SKYLINES

SEEDS, FRAMES, SIZE = (1000, 1001), 4, (32, 32)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    out = tmp_path_factory.mktemp("corpus")
    return out, render_corpus(out, SEEDS, FRAMES, SIZE, progress=False)


def _files(root):
    return {str(f.relative_to(root)): f.read_bytes() for f in sorted(root.rglob("*")) if f.is_file()}


def test_deterministic(corpus, tmp_path):
    out, _ = corpus
    render_corpus(tmp_path, SEEDS, FRAMES, SIZE, progress=False)
    assert _files(out) == _files(tmp_path)


def test_folders_and_corpus_json(corpus):
    out, dirs = corpus
    info = json.loads((out / "corpus.json").read_text())
    on_disk = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert sorted(info["traversals"]) == on_disk == sorted(d.name for d in dirs)
    assert all(name.startswith(("r01000_", "r01001_")) for name in on_disk)
    t = info["totals"]
    assert t["routes"] == len(SEEDS) and t["traversals"] == len(dirs)
    assert t["frames"] == len(dirs) * FRAMES == sum(t["frames_per_condition"].values())
    frames = sum(len(list((d / "frames").glob("*.jpg"))) for d in dirs)
    assert frames == t["frames"]
    for d in dirs:
        meta = json.loads((d / "meta.json").read_text())
        seed = int(d.name[1:6])
        assert meta["seed"] == seed and meta["route"]["seed"] == seed and meta["condition"] == d.name[7:]
        assert meta["route"] == next(r for r in info["routes"] if r["seed"] == seed)


def test_generic_reader_reads_one_traversal_per_folder(corpus):
    out, dirs = corpus
    route = load(out, "index", 0, 25.0)
    assert sorted(route.traversals) == sorted(d.name for d in dirs)
    assert all(len(t.frames) == FRAMES and t.positions is not None for t in route.traversals.values())


def test_montage(corpus, tmp_path):
    from PIL import Image

    out, dirs = corpus
    png = corpus_montage(out, tmp_path / "m.png", routes=10, columns=2)
    with Image.open(png) as im:
        assert im.width == 2 * (SIZE[1] + 3)
        assert im.height > SIZE[0] * -(-len(dirs) // 2)


@pytest.mark.parametrize("seeds", [[0], [500, 1000], [999]])
def test_reserved_seeds_refused(seeds, tmp_path):
    with pytest.raises(ConfigError, match="target worlds"):
        render_corpus(tmp_path, seeds, FRAMES, SIZE, progress=False)
    assert not any(tmp_path.iterdir())


def test_parse_seeds():
    assert parse_seeds("1000-1003") == [1000, 1001, 1002, 1003]
    assert parse_seeds("1000,1005-1006") == [1000, 1005, 1006]
    for bad in ("1003-1000", "abc", "1000-"):
        with pytest.raises(ConfigError, match="corpus seeds"):
            parse_seeds(bad)


def test_repeated_seeds_refused(tmp_path):
    with pytest.raises(ConfigError, match="repeat"):
        render_corpus(tmp_path, [1000, 1000], FRAMES, SIZE, progress=False)


def test_stale_corpus_folders_dropped_foreign_refused(tmp_path):
    render_corpus(tmp_path, [1000, 1001], FRAMES, SIZE, progress=False)
    render_corpus(tmp_path, [1001], FRAMES, SIZE, progress=False)
    assert all(p.name.startswith("r01001_") for p in tmp_path.iterdir() if p.is_dir())
    (tmp_path / "day" / "frames").mkdir(parents=True)
    with pytest.raises(DataError, match="not a corpus traversal"):
        render_corpus(tmp_path, [1001], FRAMES, SIZE, progress=False)


def test_draws_vary_and_stay_in_range():
    draws = [draw_route(s) for s in range(1000, 1040)]
    p = [d.params for d in draws]
    for q in p:
        assert 3.5 <= q.half_road_m <= 7.0
        assert q.facade_offset_m[0] >= q.half_road_m + 2.5 and q.facade_offset_m[1] >= q.facade_offset_m[0]
        assert 0.5 <= q.camera_height_m <= 2.5 and 60 <= q.hfov_deg <= 110
        assert 0 <= q.max_curvature <= 1 / 45 + 1e-9
        assert -q.half_road_m < q.lane_offset_m < 0
    for name in ("half_road_m", "camera_height_m", "hfov_deg", "lamp_spacing_m", "max_curvature"):
        vals = [getattr(q, name) for q in p]
        assert len(set(vals)) == len(vals), name
    cams = [q.camera_height_m for q in p]
    assert min(cams) < 0.9 and max(cams) > 2.1  # robot to van, not a narrow band
    skylines = {d.variety.skyline for d in draws}
    assert skylines == set(SKYLINES)
    conditions = [t.condition for d in draws for t in d.traversals]
    assert set(conditions) <= set(CONDITION_WEIGHTS) <= set(CONDITIONS)
    assert len(set(conditions)) >= 8
    assert all(len({t.condition for t in d.traversals}) == len(d.traversals) in (1, 2) for d in draws)
    assert {len(d.traversals) for d in draws} == {1, 2}
    dominant = {max(d.variety.families, key=lambda fw: fw[1])[0] for d in draws}
    assert len(dominant) >= 5 and dominant <= set(FAMILIES)
    assert draw_route(1234) == draw_route(1234)


def test_variety_rejects_unknown_names():
    with pytest.raises(ConfigError, match="families"):
        Variety(families=(("castle", 1.0),))
    with pytest.raises(ConfigError, match="skyline"):
        Variety(skyline="mountains")


def test_families_shape_the_street():
    houses = build_world(1000, 30, variety=Variety(families=(("house", 1.0),)))
    towers = build_world(1000, 30, variety=Variety(families=(("office", 1.0),)))
    sheds = build_world(1000, 30, variety=Variety(families=(("shed", 1.0),)))
    assert (houses.walls["roof_h"] > 0).all() and (houses.walls["roof_n"] == 1).all()
    assert np.median(towers.walls["height"]) > 2 * np.median(houses.walls["height"])
    assert (sheds.walls["roof_n"] >= 1).all() and (sheds.walls["roof_n"] > 1).any()
    assert (build_world(1000, 30).walls["roof_h"] == 0).all()  # the classic street stays flat-roofed


def test_weather_and_skyline_render():
    world = build_world(1002, 12, WorldParams(camera_height_m=0.5, hfov_deg=110), Variety(skyline="hills+city"))
    imgs = {c: render_frame(world, c, 6, (48, 48)).astype(np.float32) for c in ("overcast", "golden", "rain", "night_rain", "snow")}
    for c, img in imgs.items():
        assert img.std() > 5, c  # not a flat frame
    assert imgs["night_rain"].mean() < 0.5 * imgs["overcast"].mean()
    golden = imgs["golden"].reshape(-1, 3).mean(0)
    assert golden[0] > golden[2] * 1.2  # warm light
    dry = build_world(1002, 12, WorldParams(camera_height_m=0.5, hfov_deg=110), Variety(skyline="hills+city"))
    assert np.abs(render_frame(dry, "rain", 6, (48, 48)).astype(np.float32) - imgs["rain"]).max() == 0  # deterministic


def test_skyline_shows_beyond_the_street_and_only_above_it():
    d = draw_route(1000, 64)
    with_sky = build_world(1000, 60, d.params, Variety(skyline="hills+city"))
    open_sky = build_world(1000, 60, d.params, Variety(skyline=""))
    changed = np.zeros((64, 64), bool)
    for i in (10, 30, 50):
        a, b = (render_frame(w, "day", i, (64, 64)).astype(np.int32) for w in (with_sky, open_sky))
        changed |= np.abs(a - b).sum(-1) > 10
    assert changed.mean() > 0.005  # distant silhouettes peek over the end of the street
    assert not changed[40:].any()  # and never paint the road


def test_cli_corpus_and_classic_world_side_by_side(tmp_path, capsys):
    from adapt.cli import main

    assert (
        main(["synth", "corpus", "--out", str(tmp_path / "c"), "--seeds", "1001", "--frames", "3", "--size", "24", "--montage", str(tmp_path / "m.png")]) == 0
    )
    info = json.loads((tmp_path / "c" / "corpus.json").read_text())
    assert info["seeds"] == [1001] and info["image_size"] == [24, 24] and info["totals"]["frames"] == 3 * info["totals"]["traversals"]
    assert (tmp_path / "m.png").is_file()
    assert main(["synth", "corpus", "--out", str(tmp_path / "x"), "--seeds", "0-2"]) == 2
    assert "target worlds" in capsys.readouterr().err
    assert main(["synth", "--out", str(tmp_path / "w"), "--frames", "3", "--size", "24", "--traversals", "day"]) == 0  # the old call
    assert json.loads((tmp_path / "w" / "world.json").read_text())["seed"] == 0
