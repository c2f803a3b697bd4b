"""The generic pretraining corpus: many short procedural routes, one world per seed.

Each seed >= ``MIN_SEED`` draws its own street (road width, facade setback, curvature,
crossing and lamp spacing, facade widths, camera height and horizontal FOV), its own
``Variety`` (facade family mix, skyline, tree density, autumn foliage) and one or two
traversals under distinct conditions (weighted towards daylight, with dusk, night, fog,
winter, overcast, golden hour, rain, night rain and snow). The corpus is written in the
generic traversal format, one folder per traversal (``r01000_day``, ``r01000_rain``), so
``data.format=generic`` reads ``ROOT`` as one Route; ``ROOT/corpus.json`` lists every draw
and the totals. Seeds below 1000 are reserved: targets 0-499 (the demo's is 0), validation
worlds 500-999, so the corpus can never contain a world that is evaluated.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from adapt.errors import ConfigError, DataError
from adapt.synth.conditions import TRAVERSALS, TraversalSpec
from adapt.synth.export import montage_tile, write_traversals
from adapt.synth.families import FAMILIES
from adapt.synth.sky import SKYLINES
from adapt.synth.world import Variety, WorldParams, build_world
from adapt.utils.confine import remove_tree
from adapt.utils.console import progress_bar
from adapt.utils.io import atomic_path, atomic_write_json

SOURCE = "adapt synth corpus"
MIN_SEED = 1000
# Relative frequency of each condition: daylight dominates as in the photos a generic
# backbone learns from, but every condition a target route may meet is represented.
CONDITION_WEIGHTS = {
    "day": 3.0,
    "overcast": 2.0,
    "golden": 1.0,
    "dusk": 1.0,
    "night": 1.5,
    "night_rain": 1.0,
    "rain": 1.5,
    "fog": 1.0,
    "winter": 0.7,
    "snow": 0.7,
}
_FOLDER_RE = re.compile(r"^r\d{5,}_\w+$")


@dataclass(frozen=True)
class RouteDraw:
    seed: int
    params: WorldParams
    variety: Variety
    traversals: tuple[TraversalSpec, ...]

    def describe(self) -> dict:
        return {
            "seed": self.seed,
            "params": dataclasses.asdict(self.params),
            "variety": dataclasses.asdict(self.variety),
            "traversals": [dataclasses.asdict(t) for t in self.traversals],
        }


def check_seeds(seeds: Sequence[int]) -> list[int]:
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ConfigError("corpus seeds: none given")
    low = [s for s in seeds if s < MIN_SEED]
    if low:
        raise ConfigError(
            f"corpus seed {low[0]} < {MIN_SEED}: seeds 0-499 are target worlds (the demo's is 0) and 500-999 validation worlds (500), never pretraining data"
        )
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"corpus seeds repeat: {sorted(s for s in set(seeds) if seeds.count(s) > 1)[:5]}")
    return seeds


def parse_seeds(text: str) -> list[int]:
    """'1000-1199' or '1000,1003,1010-1019' -> the listed seeds in order."""
    seeds: list[int] = []
    for part in (p.strip() for p in str(text).split(",")):
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m or (m.group(2) and int(m.group(2)) < int(m.group(1))):
            raise ConfigError(f"corpus seeds '{text}': '{part}' is not N or N-M with M >= N")
        seeds.extend(range(int(m.group(1)), int(m.group(2) or m.group(1)) + 1))
    return seeds


def draw_route(seed: int, image_px: int = 224) -> RouteDraw:
    """The world parameters, variety and traversals of corpus route ``seed`` for frames ``image_px`` wide.

    Texture densities follow the frame size (the demo's 20 and 16 texels/m at 224 px): baking,
    not ray casting, dominates a short route's render time, and small frames cannot show more.
    The pretraining corpus is rendered at 224 px all the same: features learnt on small renders
    follow their statistics, not those of the demo's frames downsampled (configs/pretrain).
    """
    rng = np.random.default_rng([seed, 0xC0A9])

    def r(lo, hi):  # rounded so that meta.json and corpus.json read cleanly
        return round(float(rng.uniform(lo, hi)), 3)

    half_road = r(3.5, 7.0)
    setback = round(half_road + r(2.6, 5.5), 3)
    width_lo, cross_lo = r(3.0, 6.0), r(30.0, 90.0)
    params = WorldParams(
        half_road_m=half_road,
        facade_offset_m=(setback, round(setback + r(0.3, 3.0), 3)),
        lane_offset_m=round(-half_road * r(0.28, 0.42), 3),
        camera_height_m=r(0.5, 2.5),
        hfov_deg=r(60.0, 110.0),
        facade_width_m=(width_lo, round(width_lo + r(4.0, 14.0), 3)),
        alias_fraction=r(0.0, 0.2),
        max_curvature=round(r(0.0, 1.0) / 45.0, 5),
        lamp_spacing_m=r(16.0, 50.0),
        crossing_spacing_m=(cross_lo, round(cross_lo + r(15.0, 60.0), 3)),
        texels_per_m=int(np.clip(round(20 * image_px / 224), 8, 20)),
        ground_texels_per_m=int(np.clip(round(16 * image_px / 224), 6, 16)),
    )
    weights = rng.dirichlet(np.full(len(FAMILIES), 0.6))  # often one or two families dominate a street
    tree_lo = r(6.0, 12.0)
    variety = Variety(
        families=tuple((f, round(float(w), 4)) for f, w in zip(FAMILIES, weights) if w >= 0.01),
        skyline=str(SKYLINES[rng.integers(len(SKYLINES))]),
        tree_chance=r(0.0, 0.8),
        tree_spacing_m=(tree_lo, round(tree_lo + r(1.0, 5.0), 3)),
        autumn=bool(rng.random() < 0.25),
    )
    names, p = list(CONDITION_WEIGHTS), np.array(list(CONDITION_WEIGHTS.values()))
    picked = rng.choice(len(names), size=1 + int(rng.random() < 0.5), replace=False, p=p / p.sum())
    traversals = tuple(
        TraversalSpec(
            names[k],
            names[k],
            r(-0.4, 1.2),
            r(0.5, 5.0),
            TRAVERSALS[names[k]].start_time_s,
            lead_cars=bool(rng.random() < 0.4),
            parked_density=r(0.05, 0.7),
            pedestrians_per_100m=r(0.0, 15.0),
        )
        for k in picked
    )
    return RouteDraw(seed, params, variety, traversals)


def _clear_stale(out: Path, keep: set[str]) -> None:
    """Remove corpus folders of seeds no longer asked for; refuse to mix with other traversals."""
    for d in sorted(p for p in out.iterdir() if p.is_dir() and (p / "frames").exists()):
        if d.name in keep:
            continue
        meta = d / "meta.json"
        try:
            ours = _FOLDER_RE.match(d.name) and json.loads(meta.read_text()).get("source") == SOURCE
        except (OSError, ValueError):
            ours = False
        if not ours:
            raise DataError(f"{d}: not a corpus traversal; render the corpus into its own folder (the generic reader would mix them)")
        remove_tree(d, out)


def render_corpus(out_dir, seeds: Sequence[int], frames_per_route: int = 120, image_size: tuple[int, int] = (224, 224), progress: bool = True) -> list[Path]:
    """Render one world per seed into ``out_dir``; returns the traversal folders. Same args, same bytes."""
    seeds = check_seeds(seeds)
    h, w = (int(v) for v in image_size)
    if h < 8 or w < 8:
        raise ConfigError(f"corpus image_size must be at least 8x8, got {list(image_size)}")
    draws = [draw_route(s, max(h, w)) for s in seeds]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _clear_stale(out, {f"r{d.seed:05d}_{t.name}" for d in draws for t in d.traversals})
    dirs = []
    for d in progress_bar(draws, desc="synth corpus", disable=not progress, unit="route"):
        world = build_world(d.seed, frames_per_route, d.params, d.variety)
        folders = [f"r{d.seed:05d}_{t.name}" for t in d.traversals]
        dirs += write_traversals(out, world, d.traversals, folders, (h, w), False, SOURCE, {"route": d.describe()})
    per_condition: dict[str, int] = {}
    for d in draws:
        for t in d.traversals:
            per_condition[t.condition] = per_condition.get(t.condition, 0) + frames_per_route
    atomic_write_json(
        out / "corpus.json",
        {
            "source": SOURCE,
            "seeds": seeds,
            "frames_per_route": frames_per_route,
            "image_size": [h, w],
            "traversals": [p.name for p in dirs],
            "totals": {
                "routes": len(draws),
                "traversals": len(dirs),
                "frames": len(dirs) * frames_per_route,
                "frames_per_condition": dict(sorted(per_condition.items())),
            },
            "routes": [d.describe() for d in draws],
        },
    )
    return dirs


def corpus_montage(corpus_dir, png_path, routes: int = 24, columns: int = 6) -> Path:
    """PNG grid of the middle frame of the first ``routes`` traversals, each labelled with its folder."""
    corpus_dir = Path(corpus_dir)
    try:
        info = json.loads((corpus_dir / "corpus.json").read_text())
        names, frames = list(info["traversals"]), int(info["frames_per_route"])
    except (OSError, ValueError, KeyError) as e:
        raise DataError(f"{corpus_dir}: not a rendered corpus ({e})") from None
    names = names[: max(1, int(routes))]
    tiles = [montage_tile(corpus_dir / name / "frames" / f"{frames // 2:06d}.jpg") for name in names]
    tw, th = tiles[0].size
    cols = max(1, min(int(columns), len(tiles)))
    rows = -(-len(tiles) // cols)
    font = ImageFont.load_default(size=max(9, th // 11))
    label, gap = max(14, th // 8), 3
    sheet = Image.new("RGB", (cols * (tw + gap), rows * (th + label + gap)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for k, (name, im) in enumerate(zip(names, tiles)):
        x, y = (k % cols) * (tw + gap), (k // cols) * (th + label + gap)
        draw.text((x + 2, y), name, fill=(0, 0, 0), font=font)
        sheet.paste(im, (x, y + label))
    png_path = Path(png_path)
    with atomic_path(png_path) as tmp:
        sheet.save(tmp, format="PNG")
    return png_path
