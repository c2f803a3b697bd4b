"""Procedural building facades: storeys, window grids, shop fronts, signs, greenery.

A facade is a pure function of (texture seed, width), which is how aliasing works: a
segment that reuses another's seed and width is pixel-identical to it in daylight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adapt.synth.canvas import Canvas, Material, stamp_bitmap
from adapt.synth.noise import glyph_strip, grid_noise

WALL_RGB = np.array(
    [
        (0.86, 0.80, 0.66),
        (0.80, 0.62, 0.38),
        (0.58, 0.30, 0.22),
        (0.42, 0.24, 0.19),
        (0.62, 0.62, 0.60),
        (0.90, 0.89, 0.85),
        (0.60, 0.70, 0.78),
        (0.84, 0.64, 0.60),
        (0.60, 0.66, 0.50),
        (0.32, 0.32, 0.34),
        (0.74, 0.70, 0.62),
        (0.93, 0.82, 0.52),
    ],
    dtype=np.float32,
)
SIGN_RGB = np.array(
    [
        (0.75, 0.10, 0.10),
        (0.10, 0.30, 0.70),
        (0.10, 0.50, 0.25),
        (0.95, 0.75, 0.10),
        (0.15, 0.15, 0.15),
        (0.55, 0.15, 0.55),
        (0.95, 0.45, 0.10),
        (0.90, 0.90, 0.90),
    ],
    dtype=np.float32,
)
LIGHT_RGB = np.array([(1.0, 0.78, 0.45), (1.0, 0.88, 0.65), (0.75, 0.85, 1.0), (1.0, 0.65, 0.35)], dtype=np.float32)


@dataclass(frozen=True)
class FacadeStyle:
    height: float
    ground_floor: float
    floors: int
    floor_h: float
    pattern: str  # plain | blocks | brick | siding | glass (classic), ribs | stucco (families)
    ground_kind: str  # shop | home | garage (classic), shed (families)
    wall: np.ndarray
    trim: np.ndarray
    win_pitch: float
    win_w: float
    win_h: float
    roof_h: float = 0.0  # height of pitched gables above ``height`` (0 = flat roof line)
    roof_n: int = 1  # gables along the width: 1 = a house's gable end, more = a shed's zigzag


def facade_style(seed: int, width: float) -> FacadeStyle:
    """The coarse parameters, separate so the world layout can know heights without painting."""
    rng = np.random.default_rng([seed, 1])
    floors = int(rng.integers(1, 5))
    ground, floor_h = rng.uniform(3.6, 4.6), rng.uniform(2.8, 3.4)
    pitch = rng.uniform(1.8, 3.2)
    return FacadeStyle(
        height=float(ground + floors * floor_h + rng.uniform(0.4, 1.0)),
        ground_floor=float(ground),
        floors=floors,
        floor_h=float(floor_h),
        pattern=str(rng.choice(["plain", "blocks", "brick", "siding", "glass"], p=[0.35, 0.2, 0.2, 0.13, 0.12])),
        ground_kind=str(rng.choice(["shop", "home", "garage"], p=[0.5, 0.35, 0.15])),
        wall=WALL_RGB[rng.integers(len(WALL_RGB))] * rng.uniform(0.9, 1.08, 3).astype(np.float32),
        trim=np.float32(rng.choice([0.95, 0.25, 0.6])) * np.ones(3, np.float32),
        win_pitch=float(pitch),
        win_w=float(pitch * rng.uniform(0.4, 0.62)),
        win_h=float(floor_h * rng.uniform(0.45, 0.62)),
    )


def wall_pattern(c: Canvas, st: FacadeStyle, seed: int) -> None:
    n = grid_noise(c.h, c.w, 1.5 * c.ppm, seed)
    c.albedo[:] = st.wall * (0.84 + 0.3 * n)[..., None]
    z, x = c.z_grid(), c.x_grid()
    if st.pattern in ("blocks", "brick"):
        row_h, brick_w = (0.5, 1.0) if st.pattern == "blocks" else (0.25, 0.5)
        row = np.floor(z / row_h)
        xs = x + (row % 2) * brick_w / 2
        joint = ((z % row_h) < 1.0 / c.ppm) | ((xs % brick_w) < 1.0 / c.ppm)
        shade = 0.88 + 0.24 * np.random.default_rng([seed, 3]).random(1024)[(row * 37 + np.floor(xs / brick_w)).astype(np.int64) % 1024]
        c.albedo *= np.where(joint, 0.72, shade)[..., None]
    elif st.pattern == "siding":
        c.albedo *= np.where((z % 0.3) < 1.0 / c.ppm, 0.7, 1.0)[..., None]
    elif st.pattern == "ribs":  # corrugated cladding: a soft light/dark wave every 0.25 m
        c.albedo *= (0.8 + 0.2 * np.cos(x * (2 * np.pi / 0.25)))[..., None]
    elif st.pattern == "stucco":  # smooth render with large faint stains
        c.albedo *= (0.9 + 0.14 * grid_noise(c.h, c.w, 4.0 * c.ppm, seed + 5))[..., None]
    c.albedo *= (0.62 + 0.38 * np.clip(z / 0.7, 0, 1))[..., None]  # contact shadow at the base


def _window(c: Canvas, rng, st: FacadeStyle, x0, z0, x1, z1, shop: bool = False) -> None:
    c.fill(x0 - 0.08, z0 - 0.12, x1 + 0.08, z1 + 0.08, st.trim * 0.9)
    glow = LIGHT_RGB[rng.integers(len(LIGHT_RGB))] * rng.uniform(0.6, 1.0)
    rank = rng.uniform(0, 0.25) if shop else rng.random()
    r = c.fill(x0, z0, x1, z1, (0.16, 0.2, 0.26), glow=glow, rank=rank)
    zz = np.linspace(0, 1, r[0].stop - r[0].start, dtype=np.float32)[:, None, None]
    c.albedo[r] = np.array([0.14, 0.18, 0.24], np.float32) + zz * rng.uniform(0.15, 0.45) * np.array([0.8, 0.9, 1.0], np.float32)
    if rng.random() < 0.4:  # a drawn curtain dims the lower half of the light
        lower = (slice(r[0].start, (r[0].start + r[0].stop) // 2), r[1])
        c.emissive[lower] *= 0.5
        c.albedo[lower] = rng.uniform(0.4, 0.8, 3)
    if not shop and (x1 - x0) > 0.9:
        xm = (x0 + x1) / 2
        c.fill(xm - 0.04, z0, xm + 0.04, z1, st.trim)
        c.fill(x0, z0 + 0.62 * (z1 - z0), x1, z0 + 0.62 * (z1 - z0) + 0.07, st.trim)


def upper_floors(c: Canvas, rng, st: FacadeStyle, width: float) -> None:
    cols = max(1, int((width - 0.6) / st.win_pitch))
    pitch = width / cols
    shutters = rng.random() < 0.25
    shutter_rgb = rng.uniform(0.1, 0.6, 3)
    boxes = rng.random() < 0.3
    for f in range(st.floors):
        base = st.ground_floor + f * st.floor_h
        c.fill(0, base - 0.08, width, base + 0.08, st.wall * 1.12)
        if st.pattern == "glass":
            panes = max(1, int(width / 1.5))
            for k in range(panes):
                x0, x1 = k * width / panes, (k + 1) * width / panes
                _window(c, rng, st, x0 + 0.12, base + 0.35, x1 - 0.12, base + st.floor_h - 0.3)
            continue
        z0 = base + st.floor_h * 0.3
        for k in range(cols):
            xc = (k + 0.5) * pitch
            x0, x1 = xc - st.win_w / 2, xc + st.win_w / 2
            _window(c, rng, st, x0, z0, x1, z0 + st.win_h)
            if shutters:
                c.fill(x0 - 0.45, z0, x0 - 0.1, z0 + st.win_h, shutter_rgb)
                c.fill(x1 + 0.1, z0, x1 + 0.45, z0 + st.win_h, shutter_rgb)
            if boxes:
                r = c.fill(x0, z0 - 0.4, x1, z0 - 0.12, (0.18, 0.42, 0.15), leaf=True)
                dots = rng.random((r[0].stop - r[0].start, r[1].stop - r[1].start)) < 0.25
                c.albedo[r][dots] = SIGN_RGB[rng.integers(len(SIGN_RGB))]
    c.fill(0, st.height - 0.35, width, st.height, st.trim * 0.85)


def shop_sign(c: Canvas, rng, x0, z0, x1, z1) -> None:
    board = SIGN_RGB[rng.integers(len(SIGN_RGB))]
    c.fill(x0, z0, x1, z1, board, glow=board * 0.8 + 0.2, rank=rng.uniform(0, 0.3))
    text = np.array([0.05, 0.05, 0.05]) if board.mean() > 0.6 else np.array([0.97, 0.95, 0.85])
    char_h = (z1 - z0) * 0.6
    n = max(1, min(14, int((x1 - x0 - 0.3) / (char_h * 6 / 7))))
    strip = glyph_strip(rng, n)
    width = char_h * strip.shape[1] / 7
    stamp_bitmap(c, strip, (x0 + x1 - width) / 2, z0 + (z1 - z0) * 0.2, char_h, text)
    r = c.region(x0, z0, x1, z1)
    c.emissive[r] = c.albedo[r]


def ground_floor(c: Canvas, rng, st: FacadeStyle, width: float) -> None:
    g = st.ground_floor
    door_x = rng.uniform(0.3, max(0.31, width - 1.5))
    door_rgb = rng.choice([(0.35, 0.2, 0.1), (0.1, 0.25, 0.15), (0.5, 0.1, 0.1), (0.15, 0.15, 0.2)])
    if st.ground_kind == "shop":
        shop_sign(c, rng, 0.3, g - 0.95, width - 0.3, g - 0.25)
        door_x = width - 1.6 if width > 5 else door_x
        lo, hi = (0.4, door_x - 0.3) if door_x > width / 2 else (door_x + 1.4, width - 0.4)
        if hi - lo > 0.8:
            _window(c, rng, st, lo, 0.5, hi, g - 1.25, shop=True)
            r = c.region(lo, 0.5, hi, g - 1.25)
            for _ in range(int(rng.integers(3, 9))):  # goods on display: unique per shop
                sx = rng.uniform(lo, hi - 0.3)
                c.albedo[c.region(sx, 0.55, sx + rng.uniform(0.2, 0.6), rng.uniform(0.8, g - 1.4))] = rng.uniform(0.1, 0.9, 3)
            c.emissive[r] *= 1.4
        if rng.random() < 0.45:
            stripe = rng.uniform(0.2, 0.9, 3)
            r = c.fill(0.2, g - 1.25, width - 0.2, g - 0.95, stripe)
            xs = np.arange(r[1].stop - r[1].start)
            c.albedo[r[0], r[1]][:, ((xs // int(0.25 * c.ppm)) % 2) == 0] = (0.95, 0.95, 0.9)
    elif st.ground_kind == "garage":
        x1 = min(width - 0.4, door_x + rng.uniform(2.4, 3.4))
        r = c.fill(door_x, 0, x1, 2.6, (0.55, 0.56, 0.58))
        c.albedo[r] *= np.where((np.arange(r[0].stop - r[0].start) % 3) == 0, 0.7, 1.0)[:, None, None]
    else:
        for k in range(max(1, int(width / st.win_pitch))):
            xc = (k + 0.5) * width / max(1, int(width / st.win_pitch))
            if abs(xc - door_x - 0.55) > 1.2:
                _window(c, rng, st, xc - st.win_w / 2, 1.1, xc + st.win_w / 2, 1.1 + min(st.win_h, g - 1.8))
        if rng.random() < 0.5:
            hh = rng.uniform(0.6, 1.2)
            top = hh + 0.18 * grid_noise(1, c.w, 0.4 * c.ppm, int(rng.integers(1 << 30)))[0]
            mask = c.z_grid() < top[None, :]
            mask[:, c.region(door_x - 0.3, 0, door_x + 1.4, 1)[1]] = False
            leaf_n = grid_noise(c.h, c.w, 0.12 * c.ppm, int(rng.integers(1 << 30)), octaves=2)
            c.albedo[mask] = (np.array([0.12, 0.34, 0.1], np.float32) * (0.6 + 0.8 * leaf_n[..., None]))[mask]
            c.leaf |= mask
    c.fill(door_x - 0.1, 0, door_x + 1.2, 2.4, st.trim * 0.8)
    c.fill(door_x, 0, door_x + 1.1, 2.3, door_rgb)


def facade_material(seed: int, width: float, ppm: int) -> Material:
    st = facade_style(seed, width)
    rng = np.random.default_rng([seed, 2])
    c = Canvas(width, st.height, ppm)
    wall_pattern(c, st, seed)
    upper_floors(c, rng, st, width)
    ground_floor(c, rng, st, width)
    if rng.random() < 0.15:  # ivy climbing from one corner
        x0 = rng.uniform(0, width)
        n = grid_noise(c.h, c.w, 0.5 * ppm, seed + 7)
        reach = np.exp(-((c.x_grid() - x0) ** 2) / 8.0) * np.exp(-c.z_grid() / rng.uniform(3, 8))
        ivy = n * reach > 0.25
        c.albedo[ivy] = (np.array([0.1, 0.3, 0.08], np.float32) * (0.7 + 0.6 * n[..., None]))[ivy]
        c.leaf |= ivy
    edge = max(1, int(0.15 * ppm))  # downpipe/pilaster so neighbouring buildings separate
    c.albedo[:, :edge] *= 0.7
    c.albedo[:, -edge:] *= 0.7
    return c.material()
