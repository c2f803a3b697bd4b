"""The road surface: asphalt, markings, kerbs, pavements, crossings, manholes.

The ground is stored in world x/y as square tiles covering only the street corridor (a
dense grid of a curving route would be mostly unseen). Markings are painted from each
texel's route coordinates (s, lat), found by projecting it onto the centre line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adapt.synth.canvas import Material
from adapt.synth.noise import fbm, hash01

TILE_PX = 128  # texels per tile side at mip 0; a power of two so lookups are shifts and masks
LEVELS = 3


@dataclass
class GroundLayout:
    x0: float
    y0: float
    ppm: int
    ntx: int
    nty: int
    tiles: np.ndarray  # (n, 2) tile column and row of every stored tile
    tilemap: np.ndarray  # (nty * ntx,) int64 stored tile index; n (the blank tile) elsewhere

    @property
    def tile_m(self) -> float:
        return TILE_PX / self.ppm


def ground_layout(world) -> GroundLayout:
    p, r = world.params, world.route
    ppm = p.ground_texels_per_m
    tile_m = TILE_PX / ppm
    reach = p.facade_offset_m[1] + 1.0
    s = np.arange(r.s[0], r.s[-1], 1.0)[:, None]
    x, y, _ = r.pose(s, np.arange(-reach, reach + 0.5, 1.0)[None, :])
    x0, y0 = x.min() - tile_m, y.min() - tile_m
    ntx, nty = int((x.max() - x0) / tile_m) + 2, int((y.max() - y0) / tile_m) + 2
    ids = np.unique((np.floor((y - y0) / tile_m) * ntx + np.floor((x - x0) / tile_m)).astype(np.int64))
    tilemap = np.full(nty * ntx, len(ids), dtype=np.int64)
    tilemap[ids] = np.arange(len(ids))
    return GroundLayout(float(x0), float(y0), ppm, ntx, nty, np.stack([ids % ntx, ids // ntx], 1), tilemap)


def _route_coords(world, lay: GroundLayout, tx: int, ty: int):
    """World x, y and route s, lat of every texel of one tile (each (P, P))."""
    r = world.route
    k = np.arange(TILE_PX, dtype=np.float64)
    gx = lay.x0 + (tx * TILE_PX + k[None, :] + 0.5) / lay.ppm
    gy = lay.y0 + (ty * TILE_PX + k[:, None] + 0.5) / lay.ppm
    gx, gy = np.broadcast_arrays(gx, gy)
    step = 8  # centre-line samples 2 m apart are enough once refined by projection
    cx, cy, th, cs = r.x[::step], r.y[::step], r.heading[::step], r.s[::step]
    mx, my = gx.mean(), gy.mean()
    near = np.nonzero(np.hypot(cx - mx, cy - my) < 0.71 * lay.tile_m + world.params.facade_offset_m[1] + 3)[0]
    if near.size == 0:
        return gx, gy, np.zeros(gx.shape), np.full(gx.shape, 99.0)
    dx = (gx[..., None] - cx[near]).astype(np.float32)
    dy = (gy[..., None] - cy[near]).astype(np.float32)
    best = np.argmin(dx * dx + dy * dy, axis=-1)
    j = near[best]
    ex, ey = gx - cx[j], gy - cy[j]
    s = cs[j] + ex * np.cos(th[j]) + ey * np.sin(th[j])
    lat = -ex * np.sin(th[j]) + ey * np.cos(th[j])
    return gx, gy, s, lat


def _paint(world, gx, gy, s, lat, rng_seed: int):
    """Albedo and snow cover of texels at route coordinates (s, lat)."""
    p = world.params
    kerb = p.half_road_m
    a = np.abs(lat)
    f = fbm(gx / 1.7, gy / 1.7, rng_seed, octaves=3)
    grain = hash01(np.floor(gx * p.ground_texels_per_m), np.floor(gy * p.ground_texels_per_m), rng_seed + 1)
    asphalt = 0.2 + 0.12 * f + 0.05 * grain
    asphalt *= np.where(np.abs(np.abs(lat) - 1.6) < 0.35, 0.88, 1.0)  # tyre-polished tracks
    slab_s, slab_l = np.floor(s / 0.8), np.floor((a - kerb) / 0.8)
    slab = 0.5 + 0.08 * hash01(slab_s, slab_l + 50 * np.sign(lat), rng_seed + 2) + 0.04 * grain
    joint = ((s % 0.8) < 0.07) | (((a - kerb) % 0.8) < 0.07)
    slab = np.where(joint, slab * 0.75, slab)
    grey = np.where(a < kerb, asphalt, np.where(a < kerb + 0.22, 0.62 + 0.05 * grain, slab))
    ppm = p.ground_texels_per_m

    def band(d, half):  # anti-aliased coverage of |d| < half, so close-up markings are not jagged
        return np.clip((half - np.abs(d)) * ppm + 0.5, 0, 1)

    def periodic(x, period, centre):
        return (x - centre + period / 2) % period - period / 2

    paint = band(lat, 0.07) * band(periodic(s, 6.0, 1.5), 1.5)
    paint = np.maximum(paint, band(a - (kerb - 2.0), 0.06) * band(periodic(s, 5.5, 2.875), 2.625))
    s_lo, s_hi = s.min() - 6, s.max() + 6

    def here(feature_s: float) -> bool:  # features away from this tile cannot touch it
        return s_lo < feature_s < s_hi

    for sc in filter(here, world.crossings):
        ds = s - sc
        zebra = band(periodic(lat, 1.0, 0.25), 0.25) * band(ds - 1.75, 1.75) * band(a, kerb - 0.3)
        stop = band(ds + 1.8, 0.2) * band(lat + kerb / 2, kerb / 2 - 1) + band(ds - 5.3, 0.2) * band(lat - kerb / 2, kerb / 2 - 1)
        paint = np.maximum(paint, np.maximum(zebra, stop))
    rng = np.random.default_rng([world.seed, 77])
    for _ in range(max(1, int(world.route.s[-1] / 25))):
        ms, ml = rng.uniform(world.route.s[0], world.route.s[-1]), rng.uniform(-kerb + 0.8, kerb - 0.8)
        if not here(ms):
            continue
        d = np.hypot(s - ms, lat - ml)
        lid = (d < 0.32) & ((np.floor((s - ms) / 0.08) + np.floor((lat - ml) / 0.08)) % 2 == 0)
        grey = np.where(d < 0.36, np.where(lid, 0.38, 0.14), grey)
        paint = np.where(d < 0.36, 0.0, paint)
    for _ in range(max(1, int(world.route.s[-1] / 40))):
        ps, pl = rng.uniform(world.route.s[0], world.route.s[-1]), rng.uniform(-kerb, kerb)
        ls, ll, tone = rng.uniform(0.5, 2.5), rng.uniform(0.5, 1.5), rng.uniform(0.7, 1.3)
        if here(ps):
            patch = (np.abs(s - ps) < ls) & (np.abs(lat - pl) < ll) & (a < kerb)
            grey = np.where(patch, grey * tone, grey)
    albedo = np.repeat(grey[..., None], 3, -1).astype(np.float32)
    albedo += (np.array([0.85, 0.85, 0.82], np.float32) - albedo) * paint[..., None].astype(np.float32)
    for ts, side in zip(world.trees["s"], world.trees["side"]):
        if not here(ts):
            continue
        pit = (np.abs(s - ts) < 0.6) & (np.abs(lat - side * (kerb + 1.1)) < 0.6)
        albedo[pit] = (0.2, 0.15, 0.1)
    drift = fbm(gx / 2.5, gy / 2.5, rng_seed + 5, octaves=2)
    snow = np.clip((drift - 0.3) * 3.0, 0, 1) * np.where(a > kerb, 1.0, np.clip((a - kerb + 1.2) / 1.2, 0, 0.8))
    return albedo, snow.astype(np.float32)


def ground_materials(world, lay: GroundLayout):
    """Yield (gx, gy, Material) per stored tile, then the blank tile outside the corridor."""
    for tx, ty in lay.tiles:
        gx, gy, s, lat = _route_coords(world, lay, int(tx), int(ty))
        albedo, snow = _paint(world, gx, gy, s, lat, world.seed * 31 + 9)
        n = albedo.shape[:2]
        yield gx, gy, Material(albedo, np.zeros_like(albedo), np.full(n, 2.0, np.float32), np.zeros(n, bool), snow=snow)
    blank = np.full((TILE_PX, TILE_PX, 3), 0.22, np.float32)
    n = blank.shape[:2]
    far = np.full(n, 1e4)
    yield far, far, Material(blank, np.zeros_like(blank), np.full(n, 2.0, np.float32), np.zeros(n, bool), snow=np.zeros(n, np.float32))
