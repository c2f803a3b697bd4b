"""Layout of the procedural street: route, facade segments, lamps, trees, crossings.

Everything is placed in route coordinates (arc length ``s`` along the centre line, signed
lateral offset ``lat``, positive to the left) and converted to a local metric x/y frame
only where geometry is needed, so "the same place" is simply the same ``s``.

``WorldParams`` holds the street's geometry and camera; ``Variety`` what the pretraining
corpus varies beyond them (facade families, skyline, trees). ``variety=None`` is the demo's
classic street, and its worlds are byte-identical to those rendered before Variety existed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from adapt.errors import ConfigError
from adapt.synth.families import FAMILIES, family_style
from adapt.synth.sky import SKYLINES


@dataclass(frozen=True)
class WorldParams:
    frame_spacing_m: float = 1.0  # arc length between consecutive frames
    half_road_m: float = 5.0  # centre line to kerb
    facade_offset_m: tuple[float, float] = (7.0, 8.5)  # range of centre line to facade, per side
    lane_offset_m: float = -1.6  # camera lane centre (right-hand traffic)
    camera_height_m: float = 1.6
    hfov_deg: float = 80.0
    facade_width_m: tuple[float, float] = (4.0, 15.0)
    alias_fraction: float = 0.15  # facades that reuse a texture seen elsewhere on the route
    alias_min_gap_m: float = 40.0  # a repeat must be this far from its original
    max_curvature: float = 1 / 70  # 1/m; keeps the inner facade line free of self-overlap
    margin_before_m: float = 15.0  # street built behind the first frame (visible at the sides)
    margin_after_m: float = 70.0  # street built ahead of the last frame before the end building
    lamp_spacing_m: float = 26.0
    crossing_spacing_m: tuple[float, float] = (55.0, 95.0)
    texels_per_m: int = 20  # facade and prop texture density (mip 0)
    ground_texels_per_m: int = 16


@dataclass(frozen=True)
class Variety:
    families: tuple[tuple[str, float], ...] = (("classic", 1.0),)  # facade family -> weight (families.FAMILIES)
    skyline: str = ""  # distant silhouette in the sky panorama: one of sky.SKYLINES ("" = open sky)
    tree_chance: float = 0.45  # chance that each 25-60 m stretch of pavement is lined with trees
    tree_spacing_m: tuple[float, float] = (8.0, 12.0)  # range of the gap between trees in a line
    autumn: bool = False  # orange and brown canopies instead of green

    def __post_init__(self):
        names = [f for f, _ in self.families]
        bad = [f for f in names if f not in FAMILIES]
        if bad or not names or sum(w for _, w in self.families) <= 0:
            raise ConfigError(f"Variety.families {list(self.families)}: need positive weights over {', '.join(FAMILIES)}")
        if self.skyline not in SKYLINES:
            raise ConfigError(f"Variety.skyline '{self.skyline}'; valid: {', '.join(map(repr, SKYLINES))}")

    def family_of(self, tex_seed: int) -> str:
        """A texture's family, a function of its seed alone so aliased facades keep theirs."""
        if len(self.families) == 1:
            return self.families[0][0]
        w = np.array([w for _, w in self.families], np.float64)
        return self.families[int(np.random.default_rng([tex_seed, 5]).choice(len(w), p=w / w.sum()))][0]


@dataclass
class Route:
    s: np.ndarray  # (n,) arc length samples, 0 = first frame
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray  # radians, unwrapped

    def pose(self, s, lat=0.0):
        """World (x, y, heading) of route coordinates (arrays broadcast)."""
        th = np.interp(s, self.s, self.heading)
        x = np.interp(s, self.s, self.x) - np.sin(th) * lat
        y = np.interp(s, self.s, self.y) + np.cos(th) * lat
        return x, y, th


@dataclass
class World:
    seed: int
    frames: int
    params: WorldParams
    route: Route
    walls: dict[str, np.ndarray]  # column arrays, one row per facade segment
    lamps: dict[str, np.ndarray]  # s, side
    trees: dict[str, np.ndarray]  # s, side, variant
    crossings: np.ndarray  # s of each zebra crossing
    sun_azimuth: float
    variety: Variety | None = None  # None = the demo's classic street
    cache: dict = field(default_factory=dict, repr=False)  # baked atlases and scenes

    @property
    def length_m(self) -> float:
        return (self.frames - 1) * self.params.frame_spacing_m

    def describe(self) -> dict:
        w = self.walls
        out = {
            "params": dataclasses.asdict(self.params),
            "route_length_m": self.length_m,
            "sun_azimuth": self.sun_azimuth,
            "crossings_s": [round(float(s), 2) for s in self.crossings],
            "lamps": len(self.lamps["s"]),
            "trees": len(self.trees["s"]),
            "facades": [
                {"side": int(w["side"][i]), "s0": round(float(w["s0"][i]), 2), "s1": round(float(w["s1"][i]), 2), "texture": int(w["tex"][i])}
                | ({"family": str(w["family"][i])} if self.variety else {})
                for i in range(len(w["tex"]))
            ],
        }
        if self.variety:
            out["variety"] = dataclasses.asdict(self.variety)
        return out


def _route(rng: np.random.Generator, p: WorldParams, length: float) -> Route:
    s = np.arange(-p.margin_before_m, length + p.margin_after_m + 0.25, 0.25)
    lam = np.array([rng.uniform(180, 320), rng.uniform(70, 120)])
    share = rng.dirichlet([2.0, 2.0])
    amp = share * p.max_curvature * lam / (2 * np.pi)  # each term's peak curvature is amp * 2 pi / lam
    phase = rng.uniform(0, 2 * np.pi, 2)
    heading = rng.uniform(0, 2 * np.pi) + (amp * np.sin(2 * np.pi * s[:, None] / lam + phase)).sum(1)
    x = np.concatenate([[0.0], np.cumsum(np.cos(heading[:-1]) * 0.25)])
    y = np.concatenate([[0.0], np.cumsum(np.sin(heading[:-1]) * 0.25)])
    i0 = int(np.argmin(np.abs(s)))
    return Route(s, x - x[i0], y - y[i0], heading)


def _facades(rng: np.random.Generator, p: WorldParams, v: Variety, route: Route, seed: int) -> dict[str, np.ndarray]:
    """Facade segments on both sides; some reuse an earlier (width, texture) for aliasing."""
    s_lo, s_hi = route.s[0], route.s[-1]
    rows: list[tuple] = []  # side, s0, s1, offset, tex, width
    next_tex = 0
    for side in (1, -1):
        offset = rng.uniform(*p.facade_offset_m)
        s0 = s_lo - 2.0
        while s0 < s_hi:
            done = [r for r in rows if abs(r[1] - s0) >= p.alias_min_gap_m]
            if done and rng.random() < p.alias_fraction:
                src = done[rng.integers(len(done))]
                tex, width = src[4], src[5]
            else:
                tex, width = next_tex, float(rng.uniform(*p.facade_width_m))
                next_tex += 1
            rows.append((side, s0, s0 + width, offset, tex, width))
            s0 += width
    side, s0, s1, offset, tex, width = (np.array(c) for c in zip(*rows))
    xa, ya, _ = route.pose(s0, side * offset)
    xb, yb, _ = route.pose(s1, side * offset)
    # Textures read left to right for a viewer facing the facade: along +s on the left side
    # of the street, against it on the right.
    left = side > 0
    ax, ay = np.where(left, xa, xb), np.where(left, ya, yb)
    bx, by = np.where(left, xb, xa), np.where(left, yb, ya)
    # The street ends in a building across it so the view never runs out of geometry.
    end_s = s_hi
    exl, eyl, _ = route.pose(end_s, offset[side > 0][0])
    exr, eyr, _ = route.pose(end_s, -offset[side < 0][0])
    cap_tex = next_tex
    walls = {
        "ax": np.append(ax, exl),
        "ay": np.append(ay, eyl),
        "bx": np.append(bx, exr),
        "by": np.append(by, eyr),
        "side": np.append(side, 0),
        "s0": np.append(s0, end_s),
        "s1": np.append(s1, end_s),
        "tex": np.append(tex, cap_tex).astype(np.int64),
        "width": np.append(width, np.hypot(exr - exl, eyr - eyl)),
    }
    walls["seed"] = seed * 100003 + walls["tex"]
    walls["family"] = np.array([v.family_of(int(sd)) for sd in walls["seed"]])
    styles = [family_style(int(sd), float(w), f) for sd, w, f in zip(walls["seed"], walls["width"], walls["family"])]
    walls["height"] = np.array([st.height for st in styles])
    walls["roof_h"] = np.array([st.roof_h for st in styles])
    walls["roof_n"] = np.array([st.roof_n for st in styles], np.float64)
    return walls


def _props(rng: np.random.Generator, p: WorldParams, v: Variety, route: Route):
    s_lo, s_hi = route.s[0], route.s[-1]
    lamp_s = np.arange(s_lo + rng.uniform(0, p.lamp_spacing_m), s_hi, p.lamp_spacing_m / 2)
    lamps = {"s": lamp_s, "side": np.where(np.arange(len(lamp_s)) % 2 == 0, 1, -1)}
    tree_s, tree_side = [], []
    for side in (1, -1):
        s = s_lo
        while s < s_hi:
            run = rng.uniform(25, 60)
            if rng.random() < v.tree_chance:
                for ts in np.arange(s + 4, s + run, rng.uniform(*v.tree_spacing_m)):
                    near_lamp = np.abs(lamp_s[lamps["side"] == side] - ts).min(initial=99) < 3
                    if not near_lamp:
                        tree_s.append(ts)
                        tree_side.append(side)
            s += run
    trees = {"s": np.array(tree_s), "side": np.array(tree_side, dtype=np.int64), "variant": rng.integers(0, 4, len(tree_s))}
    crossings = []
    s = s_lo + rng.uniform(*p.crossing_spacing_m) / 2
    while s < s_hi - 10:
        crossings.append(s)
        s += rng.uniform(*p.crossing_spacing_m)
    return lamps, trees, np.array(crossings)


def build_world(seed: int = 0, frames: int = 300, params: WorldParams | None = None, variety: Variety | None = None) -> World:
    """The street for ``frames`` frames ``params.frame_spacing_m`` apart; pure function of its args."""
    p = params or WorldParams()
    v = variety or Variety()
    if frames < 2:
        raise ValueError(f"frames must be >= 2, got {frames}")
    rng = np.random.default_rng([seed, 0x5717])
    length = (frames - 1) * p.frame_spacing_m
    route = _route(rng, p, length)
    walls = _facades(rng, p, v, route, seed)
    lamps, trees, crossings = _props(rng, p, v, route)
    return World(seed, frames, p, route, walls, lamps, trees, crossings, float(rng.uniform(0, 2 * np.pi)), variety)
