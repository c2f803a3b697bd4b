"""Things in the street: trees and lamps (part of the place) and vehicles and pedestrians
(per-traversal occluders). All are sets of textured vertical quads, the one primitive the
renderer intersects, given in object-local coordinates (forward, left) so that moving an
object is a change of pose only.
"""

from __future__ import annotations

import numpy as np

from adapt.synth.canvas import Canvas, Material
from adapt.synth.noise import grid_noise

CAR_RGB = np.array(
    [
        (0.75, 0.75, 0.78),
        (0.1, 0.1, 0.12),
        (0.85, 0.85, 0.85),
        (0.55, 0.05, 0.05),
        (0.1, 0.2, 0.45),
        (0.3, 0.32, 0.35),
        (0.85, 0.7, 0.1),
        (0.15, 0.35, 0.2),
        (0.9, 0.9, 0.92),
        (0.45, 0.45, 0.48),
    ],
    dtype=np.float32,
)
CLOTH_RGB = np.array(
    [
        (0.1, 0.1, 0.15),
        (0.2, 0.25, 0.45),
        (0.6, 0.1, 0.1),
        (0.85, 0.85, 0.8),
        (0.3, 0.4, 0.25),
        (0.9, 0.6, 0.1),
        (0.4, 0.3, 0.25),
        (0.15, 0.15, 0.15),
    ],
    dtype=np.float32,
)


AUTUMN_RGB = np.array([[0.55, 0.3, 0.08], [0.62, 0.45, 0.1], [0.45, 0.18, 0.08], [0.5, 0.4, 0.15]], np.float32)


def tree_material(variant: int, ppm: int, autumn: bool = False) -> Material:
    """A 4 m wide cut-out: trunk and branches always, canopy marked as leaf (gone in winter)."""
    rng = np.random.default_rng([variant, 11])
    width, height = 4.0, float(rng.uniform(5.5, 7.5))
    c = Canvas(width, height, ppm, cutout=True)
    bark = np.array([0.28, 0.2, 0.14], np.float32) * rng.uniform(0.8, 1.2)
    c.fill(width / 2 - 0.13, 0, width / 2 + 0.13, height * 0.5, bark)
    t = np.linspace(0, 1, 80, dtype=np.float32)[:, None]
    for _ in range(9):  # branches fan out from the upper trunk
        z0, ang, length = rng.uniform(0.35, 0.6) * height, rng.uniform(-1.2, 1.2), rng.uniform(1.0, 2.2)
        px = np.clip(((width / 2 + np.sin(ang) * length * t) * ppm).astype(int), 0, c.w - 1)
        pz = np.clip(((z0 + np.cos(ang) * length * t) * ppm).astype(int), 0, c.h - 1)
        for d in (0, 1):
            pxd = np.minimum(px + d, c.w - 1)
            c.albedo[pz, pxd] = bark
            c.alpha[pz, pxd] = True
    x, z = c.x_grid(), c.z_grid()
    n = grid_noise(c.h, c.w, 0.3 * ppm, variant * 7 + 1)
    ell = ((x - width / 2) / (width * 0.46)) ** 2 + ((z - height * 0.68) / (height * 0.3)) ** 2
    canopy = (ell < 0.7 + 0.5 * n) & ~c.alpha
    green = (AUTUMN_RGB if autumn else np.array([[0.16, 0.36, 0.1], [0.22, 0.42, 0.12], [0.12, 0.3, 0.12], [0.3, 0.4, 0.12]], np.float32))[variant % 4]
    shade = 0.5 + 0.9 * grid_noise(c.h, c.w, 0.08 * ppm, variant * 7 + 2, octaves=2)
    c.albedo[canopy] = (green * shade[..., None])[canopy]
    c.leaf |= canopy
    c.alpha |= canopy
    return c.material()


def lamp_material(ppm: int) -> Material:
    """Pole at x = 0.2 m, arm and head reaching 1.4 m towards the road; the head is a light."""
    c = Canvas(1.6, 6.4, ppm, cutout=True)
    c.fill(0.13, 0, 0.27, 6.2, (0.22, 0.23, 0.25))
    c.fill(0.2, 6.05, 1.3, 6.15, (0.25, 0.26, 0.28))
    c.fill(0.95, 5.9, 1.5, 6.15, (0.2, 0.2, 0.22))
    c.fill(1.0, 5.85, 1.45, 5.95, (0.85, 0.85, 0.8), glow=(3.0, 2.4, 1.5), rank=0.0)
    return c.material()


def car_materials(rng: np.random.Generator, ppm: int, lights_on: bool):
    """(length, width, height) and materials for side, front and back of one vehicle."""
    van = rng.random() < 0.15
    length = float(rng.uniform(4.6, 5.4) if van else rng.uniform(3.8, 4.8))
    width, height = 1.8, float(rng.uniform(1.9, 2.2) if van else rng.uniform(1.4, 1.6))
    body = CAR_RGB[rng.integers(len(CAR_RGB))] * rng.uniform(0.9, 1.1)
    glass, dark, rank = (0.08, 0.1, 0.13), (0.06, 0.06, 0.06), (0.0 if lights_on else 2.0)
    hood = 0.68 * height if not van else 0.9 * height
    side = Canvas(length, height, ppm, cutout=True)
    side.fill(0, 0.15, length, hood, body)
    side.fill(0.9 if not van else 0.3, hood, length - 0.8, height, body)
    side.fill(1.0 if not van else 0.4, hood + 0.05, length - 0.9, height - 0.08, glass)
    side.fill(0, 0.15, length, 0.38, dark)
    x, z = side.x_grid(), side.z_grid()
    for wx in (0.8, length - 0.8):
        wheel = (x - wx) ** 2 + (z - 0.33) ** 2
        side.albedo[wheel < 0.33**2] = dark
        side.albedo[wheel < 0.16**2] = (0.5, 0.5, 0.52)
        side.alpha |= wheel < 0.33**2
    ends = []
    for lamp_rgb, glow in (((0.95, 0.95, 0.85), (2.2, 2.1, 1.7)), ((0.7, 0.05, 0.05), (2.0, 0.15, 0.1))):
        e = Canvas(width, height, ppm, cutout=True)
        e.fill(0, 0.15, width, hood, body)
        e.fill(0.12, hood, width - 0.12, height, body)
        e.fill(0.2, hood + 0.03, width - 0.2, height - 0.08, glass)
        e.fill(0.6, 0.3, width - 0.6, 0.42, (0.9, 0.9, 0.85))  # number plate
        for lx in (0.1, width - 0.45):
            e.fill(lx, hood - 0.32, lx + 0.35, hood - 0.15, lamp_rgb, glow=glow, rank=rank)
        ends.append(e.material())
    return (length, width, height), [side.material(), ends[0], ends[1]]


def pedestrian_materials(rng: np.random.Generator, ppm: int):
    """(depth, width, height) and side, front and back materials of a walker."""
    height = float(rng.uniform(1.55, 1.9))
    legs, shirt = CLOTH_RGB[rng.integers(len(CLOTH_RGB))], CLOTH_RGB[rng.integers(len(CLOTH_RGB))]
    skin = np.array([(0.85, 0.65, 0.5), (0.55, 0.38, 0.26), (0.35, 0.22, 0.15)][rng.integers(3)], np.float32)
    mats = []
    for w in (0.3, 0.5):
        c = Canvas(w, height, ppm, cutout=True)
        c.fill(0, 0, w, 0.47 * height, legs)
        if w > 0.4:
            c.alpha[c.region(w / 2 - 0.04, 0, w / 2 + 0.04, 0.42 * height)] = False
        c.fill(0, 0.47 * height, w, 0.83 * height, shirt)
        c.fill(w / 2 - 0.06, 0.83 * height, w / 2 + 0.06, 0.87 * height, skin)
        c.fill(w / 2 - 0.1, 0.87 * height, w / 2 + 0.1, height, skin)
        c.fill(w / 2 - 0.1, 0.96 * height, w / 2 + 0.1, height, (0.1, 0.07, 0.05))
        mats.append(c.material())
    return (0.3, 0.5, height), [mats[0], mats[1], mats[1]]


def box_faces(length: float, width: float):
    """Local (fa, la, fb, lb, material slot) of the four sides of a box centred at the origin.

    Each face runs left to right as seen from outside, so text and headlights are not
    mirrored: slot 0 is the side texture, 1 the front, 2 the back.
    """
    hl, hw = length / 2, width / 2
    return [
        (hl, -hw, hl, hw, 1),
        (-hl, hw, -hl, -hw, 2),
        (hl, hw, -hl, hw, 0),
        (-hl, -hw, hl, -hw, 0),
    ]
