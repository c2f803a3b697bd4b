"""The procedural route world: file format, determinism and that it is a real VPR testbed."""

from __future__ import annotations

import csv
import hashlib
import json

import numpy as np
import pytest
from PIL import Image

from adapt.errors import ConfigError
from adapt.synth import TRAVERSALS, build_world, montage, render_frame, render_route

FRAMES, SIZE, SEED = 60, (64, 64), 3
NAMES = ("day", "day_offset", "night")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    dirs = render_route(out, seed=SEED, frames=FRAMES, traversals=NAMES, image_size=SIZE, progress=False)
    return out, dirs


def _frames(d):
    return [np.asarray(Image.open(d / "frames" / f"{i:06d}.jpg")) for i in range(FRAMES)]


def _descriptor(img):
    g = np.asarray(Image.fromarray(img).convert("L").resize((16, 16), Image.BILINEAR), np.float32).ravel()
    g -= g.mean()
    return g / (np.linalg.norm(g) + 1e-8)


def test_output_format(rendered):
    out, dirs = rendered
    assert [d.name for d in dirs] == list(NAMES)
    for d in dirs:
        assert sorted(p.name for p in (d / "frames").iterdir()) == [f"{i:06d}.jpg" for i in range(FRAMES)]
        with Image.open(d / "frames" / "000000.jpg") as im:
            assert im.format == "JPEG" and im.size == (SIZE[1], SIZE[0])
        with open(d / "poses.csv", newline="") as f:
            rows = list(csv.reader(f))
        assert rows[0] == ["frame", "t", "x", "y", "yaw"]
        assert len(rows) == FRAMES + 1 and rows[1][0] == "000000.jpg" and rows[-1][0] == f"{FRAMES - 1:06d}.jpg"
        t = np.array([float(r[1]) for r in rows[1:]])
        assert np.allclose(np.diff(t), 0.1)
        yaw = np.array([float(r[4]) for r in rows[1:]])
        assert np.all(np.abs(yaw) <= np.pi)
        meta = json.loads((d / "meta.json").read_text())
        assert meta["name"] == d.name and meta["condition"] == TRAVERSALS[d.name].condition
        assert meta["source"] == "adapt synth" and meta["seed"] == SEED and meta["frames"] == FRAMES
        assert meta["image_size"] == list(SIZE) and meta["fps"] == 10 and meta["frame_spacing_m"] == 1.0
    world = json.loads((out / "world.json").read_text())
    assert world["seed"] == SEED and world["traversals"] == list(NAMES) and world["frames"] == FRAMES
    assert "params" in world["world"] and world["world"]["facades"]
    assert not list(out.rglob("*.tmp"))


def test_same_arc_length_positions(rendered):
    """Frame i of every traversal is at the same place; day_offset is ~1.5 m to the side."""
    _, dirs = rendered
    xy = {d.name: np.loadtxt(d / "poses.csv", delimiter=",", skiprows=1, usecols=(2, 3)) for d in dirs}
    step = np.linalg.norm(np.diff(xy["day"], axis=0), axis=1)
    assert np.allclose(step, 1.0, atol=0.05)
    side = np.linalg.norm(xy["day_offset"] - xy["day"], axis=1)
    assert np.all(np.abs(side - 1.5) < 0.35)


def test_deterministic(rendered, tmp_path):
    out, _ = rendered
    render_route(tmp_path, seed=SEED, frames=FRAMES, traversals=NAMES, image_size=SIZE, progress=False)
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    for rel in files:
        assert (out / rel).read_bytes() == (tmp_path / rel).read_bytes(), rel


def test_same_place_looks_alike(rendered):
    """Frame i of day vs day_offset is more similar than frame i vs frame i + 30."""
    _, dirs = rendered
    day, off = ([_descriptor(f) for f in _frames(d)] for d in dirs[:2])
    same = np.mean([day[i] @ off[i] for i in range(FRAMES - 30)])
    other = np.mean([day[i] @ off[i + 30] for i in range(FRAMES - 30)])
    assert same > other + 0.1, (same, other)


def test_night_is_darker(rendered):
    _, dirs = rendered
    day, night = (np.mean([f.mean() for f in _frames(d)]) for d in (dirs[0], dirs[2]))
    assert night < 0.6 * day, (day, night)


def test_aliasing_repeats_facades(rendered):
    out, _ = rendered
    tex = [f["texture"] for f in json.loads((out / "world.json").read_text())["world"]["facades"]]
    assert len(set(tex)) < len(tex)
    world = build_world(SEED, 300)
    _, counts = np.unique(world.walls["tex"], return_counts=True)
    assert (counts > 1).sum() >= 3


def test_render_frame_in_memory():
    world = build_world(SEED, 40)
    img = render_frame(world, "day", 5, (48, 80))
    assert img.shape == (48, 80, 3) and img.dtype == np.uint8
    assert img.std() > 10  # a structured scene, not a flat colour
    with pytest.raises(IndexError):
        render_frame(world, "day", 40, (48, 80))


def test_unknown_traversal_lists_valid_names(tmp_path):
    with pytest.raises(ConfigError) as e:
        render_route(tmp_path, frames=10, traversals=("day", "sunset"), image_size=SIZE, progress=False)
    assert "sunset" in str(e.value)
    assert all(name in str(e.value) for name in TRAVERSALS)
    assert not any(tmp_path.iterdir())


def test_montage(rendered, tmp_path):
    out, _ = rendered
    png = montage(out, tmp_path / "sheet.png", places=4)
    with Image.open(png) as im:
        assert im.format == "PNG"
        assert im.width >= 4 * SIZE[1] and im.height >= len(NAMES) * SIZE[0]


def test_rerender_shorter_drops_stale_frames(tmp_path):
    render_route(tmp_path, frames=12, traversals=("day",), image_size=(16, 16), progress=False)
    render_route(tmp_path, frames=10, traversals=("day",), image_size=(16, 16), progress=False)
    assert len(list((tmp_path / "day" / "frames").iterdir())) == 10
    assert len((tmp_path / "day" / "poses.csv").read_text().splitlines()) == 11


# Recorded on the code before the corpus variety (facade families, skylines, weather) existed:
# the demo's target world and every classic world must never change under it. Frames are
# pinned by their quadrant means (a frame's 2 x 2 x RGB block means, at 32 px) within 0.15 grey
# levels, so a world change of a few dozen pixels fails while a newer numpy or CPU whose
# exp/sin differ in the last bit (a few pixels one level off) does not.
PINNED_QUADRANTS = np.array(
    [
        [121.4, 137.7, 161.4, 94.8, 108.6, 102.5, 69.7, 69.1, 67.8, 78.1, 80.5, 76.2],
        [118.7, 110.1, 120.7, 106.6, 112.6, 126.3, 68.9, 69.9, 72.8, 73.8, 72.8, 72.0],
        [125.2, 145.2, 178.9, 96.5, 101.8, 91.8, 100.5, 99.8, 96.1, 109.4, 108.6, 107.1],
        [118.5, 133.4, 152.1, 95.5, 109.0, 109.4, 74.5, 73.8, 72.2, 59.3, 59.0, 58.2],
        [117.4, 106.9, 114.4, 109.8, 118.1, 137.1, 76.1, 75.1, 68.9, 79.2, 75.6, 56.8],
        [126.4, 146.6, 173.5, 111.8, 116.1, 121.9, 113.3, 112.5, 107.5, 100.9, 100.1, 98.4],
        [27.2, 24.2, 19.2, 48.8, 44.6, 40.8, 50.3, 39.4, 31.4, 53.9, 44.9, 38.7],
        [49.7, 37.6, 30.8, 43.2, 32.4, 27.6, 66.8, 52.7, 39.2, 48.0, 36.5, 28.8],
        [30.1, 23.9, 21.3, 22.4, 18.7, 17.3, 94.4, 72.6, 49.8, 130.7, 102.7, 71.2],
    ]
)
# sha256 of poses.csv, meta.json and world.json (the JPEG bytes depend on the encoder's version)
PINNED_ROUTES = {0: "ab1c6cd8090ef8413cfdbaa905ac55589902da961442594a6aa38373e059ec2b", 7: "ea1125ab541c819f2735a987feeac8677c0c2039844450270ea1eda48e875dd4"}


def quadrant_means(frame: np.ndarray) -> np.ndarray:
    h, w, _ = frame.shape
    return frame.astype(np.float64).reshape(2, h // 2, 2, w // 2, 3).mean((1, 3)).reshape(-1)


def test_target_world_frames_pinned():
    world = build_world(0, 300)
    got = np.stack([quadrant_means(render_frame(world, name, i, (32, 32))) for name in NAMES for i in (0, 150, 299)])
    np.testing.assert_allclose(got, PINNED_QUADRANTS, atol=0.15)


@pytest.mark.parametrize("seed", sorted(PINNED_ROUTES))
def test_classic_route_files_pinned(seed, tmp_path):
    render_route(tmp_path, seed=seed, frames=8, traversals=("day", "night"), image_size=(32, 32), progress=False)
    h = hashlib.sha256()
    for f in sorted(tmp_path.rglob("*")):
        if f.is_file() and f.suffix != ".jpg":
            h.update(str(f.relative_to(tmp_path)).encode())
            h.update(f.read_bytes())
    assert h.hexdigest() == PINNED_ROUTES[seed]
    assert len(list(tmp_path.rglob("*.jpg"))) == 16


def test_blended_condition_lies_between_its_ends():
    from adapt.synth.conditions import CONDITIONS, blend

    assert blend("x", "day", "dusk", 0.0).ambient == CONDITIONS["day"].ambient
    assert blend("x", "day", "dusk", 1.0).lamp == pytest.approx(CONDITIONS["dusk"].lamp)
    half = blend("x", "day", "night", 0.5)
    assert half.noise == pytest.approx((CONDITIONS["day"].noise + CONDITIONS["night"].noise) / 2)
    assert half.stars is CONDITIONS["day"].stars and half.name == "x"
    late = CONDITIONS["late_afternoon"]
    assert CONDITIONS["dusk"].ambient[0] < late.ambient[0] < CONDITIONS["day"].ambient[0]
