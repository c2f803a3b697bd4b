"""Bake a world under one condition into a flat RGBA texel atlas.

Rendering a frame then costs one integer gather per pixel: every facade (three mip
levels, so distant walls do not shimmer), every ground tile (three levels) and the sky
live in one uint32 array, with lighting, lamp pools and lit windows already applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adapt.synth.conditions import Condition, lamp_irradiance, pack, shade
from adapt.synth.families import family_material
from adapt.synth.ground import LEVELS, GroundLayout, ground_layout, ground_materials
from adapt.synth.sky import sky_rgb

LAMP_RGB = np.array([1.0, 0.74, 0.45], np.float32)
LAMP_HEAD_Z = 5.9


@dataclass
class WorldAtlas:
    pixels: np.ndarray  # (n,) uint32 RGBA8 texels
    wall_base: np.ndarray  # (walls, LEVELS) first texel of each facade mip
    wall_w: np.ndarray  # (walls, LEVELS) texels per row
    wall_h: np.ndarray  # (walls, LEVELS) rows
    ground: GroundLayout
    ground_base: np.ndarray  # (LEVELS,) first texel of each ground level's tile block
    sky_base: int


def lamp_heads(world) -> np.ndarray:
    """(n, 3) world position of every lamp head, over the road side of its pole."""
    kerb = world.params.half_road_m
    lat = world.lamps["side"] * (kerb + 0.35 - 1.2)
    x, y, _ = world.route.pose(world.lamps["s"], lat)
    return np.stack([x, y, np.full_like(x, LAMP_HEAD_Z)], 1)


def mips(rgb: np.ndarray) -> list[np.ndarray]:
    """Box-filtered pyramid of LEVELS images (odd edges are cropped)."""
    out = [rgb]
    for _ in range(1, LEVELS):
        h, w = max(1, rgb.shape[0] // 2), max(1, rgb.shape[1] // 2)
        if rgb.shape[0] >= 2 and rgb.shape[1] >= 2:
            rgb = (
                rgb[0 : 2 * h : 2, 0 : 2 * w : 2] + rgb[1 : 2 * h : 2, 0 : 2 * w : 2] + rgb[0 : 2 * h : 2, 1 : 2 * w : 2] + rgb[1 : 2 * h : 2, 1 : 2 * w : 2]
            ) * np.float32(0.25)
        out.append(rgb)
    return out


def _near(lamps: np.ndarray, x: float, y: float, reach: float) -> np.ndarray:
    return lamps[np.hypot(lamps[:, 0] - x, lamps[:, 1] - y) < reach]


def _wall_light(world, i: int, h: int, w: int, cond: Condition, lamps: np.ndarray) -> np.ndarray:
    wl = world.walls
    ax, ay, bx, by = wl["ax"][i], wl["ay"][i], wl["bx"][i], wl["by"][i]
    length = np.hypot(bx - ax, by - ay)
    normal = np.array([by - ay, ax - bx]) / length  # towards the street
    sun = np.array([np.cos(world.sun_azimuth), np.sin(world.sun_azimuth)])
    light = np.array(cond.ambient, np.float32) * np.float32(1.0 + cond.sun * max(0.0, float(normal @ sun)) - 0.5 * cond.sun)
    light = np.broadcast_to(light, (h, w, 3))
    near = _near(lamps, (ax + bx) / 2, (ay + by) / 2, length / 2 + 30)
    if cond.lamp <= 0 or near.size == 0:
        return light
    u = (np.arange(w, dtype=np.float32)[None, :] + 0.5) / w
    z = (np.arange(h, dtype=np.float32)[:, None] + 0.5) / world.params.texels_per_m
    e = lamp_irradiance(ax + u * (bx - ax), ay + u * (by - ay), z, near)
    return light + (cond.lamp * e)[..., None] * LAMP_RGB


def bake_world(world, cond: Condition) -> WorldAtlas:
    chunks: list[np.ndarray] = []
    size = 0

    def add(texels: np.ndarray) -> int:
        nonlocal size
        chunks.append(texels)
        size += texels.size
        return size - texels.size

    ppm = world.params.texels_per_m
    lamps = lamp_heads(world)
    n = len(world.walls["tex"])
    wall_base, wall_w, wall_h = (np.zeros((n, LEVELS), np.int64) for _ in range(3))
    keys = [(int(sd), float(w), str(f)) for sd, w, f in zip(world.walls["seed"], world.walls["width"], world.walls["family"])]
    repeated = {k for k in keys if keys.count(k) > 1}
    kept: dict[tuple, object] = {}  # only aliased facades are painted once and reused
    for i, key in enumerate(keys):
        mat = kept.get(key) or family_material(key[0], key[1], ppm, key[2])
        if key in repeated:
            kept[key] = mat
        h, w = mat.albedo.shape[:2]
        rgb = shade(mat, cond, _wall_light(world, i, h, w, cond, lamps))
        for lvl, img in enumerate(mips(rgb)):
            wall_base[i, lvl] = add(pack(img))
            wall_h[i, lvl], wall_w[i, lvl] = img.shape[:2]

    lay = ground_layout(world)
    ambient = np.array(cond.ambient, np.float32)
    levels: list[list[np.ndarray]] = [[] for _ in range(LEVELS)]
    for gx, gy, mat in ground_materials(world, lay):
        light = np.broadcast_to(ambient, mat.albedo.shape)
        near = _near(lamps, float(gx.mean()), float(gy.mean()), lay.tile_m + 30)
        if cond.lamp > 0 and near.size:
            light = light + (cond.lamp * lamp_irradiance(gx, gy, 0.0, near))[..., None] * LAMP_RGB
        for lvl, img in enumerate(mips(shade(mat, cond, light))):
            levels[lvl].append(pack(img))
    ground_base = np.array([add(np.concatenate(lv)) for lv in levels], np.int64)
    sky_base = add(pack(sky_rgb(cond, world.seed, world.variety.skyline if world.variety else "")))
    return WorldAtlas(np.concatenate(chunks), wall_base, wall_w, wall_h, lay, ground_base, sky_base)
