"""Deterministic noise and glyphs for the procedural world.

Lattice noise is pure integer hashing rather than a stateful generator, so a texel's value
depends only on its coordinates and the seed: the ground can be evaluated tile by tile in
any order and two renders of the same world agree bit for bit.
"""

from __future__ import annotations

import numpy as np

_M1, _M2, _M3 = np.uint32(0x8DA6B343), np.uint32(0xD8163841), np.uint32(0x85EBCA6B)


def hash01(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Uniform [0, 1) float32 from integer lattice coordinates (any shape, broadcast)."""
    hx = (np.asarray(ix, dtype=np.int64) & 0xFFFFFFFF).astype(np.uint32)
    hy = (np.asarray(iy, dtype=np.int64) & 0xFFFFFFFF).astype(np.uint32)
    h = hx * _M1 ^ hy * _M2 ^ np.uint32((seed * 0x9E3779B1) & 0xFFFFFFFF)
    h ^= h >> np.uint32(15)
    h *= _M3
    h ^= h >> np.uint32(13)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def value_noise(x: np.ndarray, y: np.ndarray, seed: int, period_x: int = 0) -> np.ndarray:
    """Smooth [0, 1) noise with unit lattice spacing; ``period_x`` > 0 wraps x (sky azimuth)."""
    x = np.asarray(x, dtype=np.float32)
    y = np.asarray(y, dtype=np.float32)
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    fx = fx * fx * (3 - 2 * fx)
    fy = fy * fy * (3 - 2 * fy)
    ix, iy = x0.astype(np.int64), y0.astype(np.int64)
    ix1 = ix + 1
    if period_x:
        ix, ix1 = ix % period_x, ix1 % period_x
    v00, v10 = hash01(ix, iy, seed), hash01(ix1, iy, seed)
    v01, v11 = hash01(ix, iy + 1, seed), hash01(ix1, iy + 1, seed)
    top = v00 + (v10 - v00) * fx
    bottom = v01 + (v11 - v01) * fx
    return top + (bottom - top) * fy


def fbm(x: np.ndarray, y: np.ndarray, seed: int, octaves: int = 3, period_x: int = 0) -> np.ndarray:
    """Fractal sum of ``octaves`` value-noise layers, normalised to [0, 1)."""
    total = np.zeros(np.broadcast_shapes(np.shape(x), np.shape(y)), dtype=np.float32)
    norm = 0.0
    for o in range(octaves):
        scale, amp = 2.0**o, 0.5**o
        total += amp * value_noise(np.multiply(x, scale), np.multiply(y, scale), seed + 101 * o, period_x * int(scale))
        norm += amp
    return total / np.float32(norm)


def grid_noise(h: int, w: int, cell_px: float, seed: int, octaves: int = 3) -> np.ndarray:
    """``fbm`` over an (h, w) texel grid with lattice cells of ``cell_px`` texels."""
    y = np.arange(h, dtype=np.float32)[:, None] / cell_px
    x = np.arange(w, dtype=np.float32)[None, :] / cell_px
    return fbm(x, y, seed, octaves)


def glyph_strip(rng: np.random.Generator, n_chars: int) -> np.ndarray:
    """(7, 6 * n_chars) bool bitmap of pseudo-letters, bottom row first like every texture.

    Random 5x7 blocks read as text from a distance while staying unique per sign, which is
    what makes shop signs good place cues.
    """
    glyphs = rng.random((n_chars, 7, 5)) < 0.45
    glyphs[:, :, 2] |= rng.random((n_chars, 1)) < 0.5  # a vertical stroke makes blocks letter-like
    strip = np.zeros((7, 6 * n_chars), dtype=bool)
    for i in range(n_chars):
        strip[:, 6 * i : 6 * i + 5] = glyphs[i]
    return strip[::-1]
