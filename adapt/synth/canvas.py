"""Unlit materials and a metre-based painter for textures of vertical surfaces.

Textures are painted once per condition in physical units (metres on the surface, row 0 at
the bottom) and lit afterwards, so a window keeps the same place on a facade in daylight
and at night and only its lighting changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Material:
    albedo: np.ndarray  # (h, w, 3) float32 reflectance in [0, 1]
    emissive: np.ndarray  # (h, w, 3) float32 light emitted when switched on
    lit_rank: np.ndarray  # (h, w) float32; on when rank < the condition's lit fraction (2 = never)
    leaf: np.ndarray  # (h, w) bool foliage: recoloured (facades) or dropped (trees) in winter
    alpha: np.ndarray | None = None  # (h, w) bool coverage of cut-out props; None = opaque
    snow: np.ndarray | None = None  # (h, w) float32 snow cover used by the winter condition


class Canvas:
    """Rectangles in metres on a (height_m x width_m) surface sampled at ``ppm`` texels/m."""

    def __init__(self, width_m: float, height_m: float, ppm: int, cutout: bool = False):
        self.ppm = ppm
        self.h = max(1, int(round(height_m * ppm)))
        self.w = max(1, int(round(width_m * ppm)))
        self.albedo = np.zeros((self.h, self.w, 3), dtype=np.float32)
        self.emissive = np.zeros((self.h, self.w, 3), dtype=np.float32)
        self.lit_rank = np.full((self.h, self.w), 2.0, dtype=np.float32)
        self.leaf = np.zeros((self.h, self.w), dtype=bool)
        self.alpha = np.zeros((self.h, self.w), dtype=bool) if cutout else None

    def region(self, x0: float, z0: float, x1: float, z1: float) -> tuple[slice, slice]:
        p = self.ppm
        r0, r1 = max(0, int(round(z0 * p))), min(self.h, max(int(round(z1 * p)), int(round(z0 * p)) + 1))
        c0, c1 = max(0, int(round(x0 * p))), min(self.w, max(int(round(x1 * p)), int(round(x0 * p)) + 1))
        return slice(r0, r1), slice(c0, c1)

    def fill(self, x0, z0, x1, z1, rgb, *, glow=None, rank: float | None = None, leaf: bool = False) -> tuple[slice, slice]:
        """Paint a rectangle; ``glow``/``rank`` make it a light source, ``leaf`` marks foliage."""
        r = self.region(x0, z0, x1, z1)
        self.albedo[r] = rgb
        if glow is not None:
            self.emissive[r] = glow
            self.lit_rank[r] = rank
        else:
            self.emissive[r] = 0.0
            self.lit_rank[r] = 2.0
        self.leaf[r] = leaf
        if self.alpha is not None:
            self.alpha[r] = True
        return r

    def z_grid(self) -> np.ndarray:
        """(h, 1) height in metres of each texel row."""
        return ((np.arange(self.h, dtype=np.float32) + 0.5) / self.ppm)[:, None]

    def x_grid(self) -> np.ndarray:
        return ((np.arange(self.w, dtype=np.float32) + 0.5) / self.ppm)[None, :]

    def material(self) -> Material:
        return Material(self.albedo, self.emissive, self.lit_rank, self.leaf, self.alpha)


def stamp_bitmap(canvas: Canvas, bitmap: np.ndarray, x0: float, z0: float, height_m: float, rgb) -> None:
    """Paint the True cells of a bottom-first bitmap, scaled to ``height_m``, nearest-texel."""
    rows, cols = bitmap.shape
    ph = max(rows, int(round(height_m * canvas.ppm)))
    pw = max(cols, int(round(ph * cols / rows)))
    r0, c0 = int(round(z0 * canvas.ppm)), int(round(x0 * canvas.ppm))
    r1, c1 = min(canvas.h, r0 + ph), min(canvas.w, c0 + pw)
    if r1 <= r0 or c1 <= c0:
        return
    ys = np.arange(r1 - r0) * rows // ph
    xs = np.arange(c1 - c0) * cols // pw
    on = bitmap[ys][:, xs]
    canvas.albedo[r0:r1, c0:c1][on] = rgb
