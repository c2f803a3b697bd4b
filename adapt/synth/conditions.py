"""Appearance conditions (lighting, weather, season) and the named traversal presets.

A condition changes how the same surfaces are lit, never where they are: lighting is baked
into the texture atlas per condition, and only effects that depend on the camera (haze,
headlights, sensor noise) are applied per frame.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from adapt.errors import ConfigError
from adapt.synth.canvas import Material


@dataclass(frozen=True)
class Condition:
    name: str
    ambient: tuple[float, float, float]  # sky light on every surface
    sun: float  # extra light on facades facing the sun, as a fraction of ambient
    lamp: float  # street lamp strength (0 = off)
    lit_fraction: float  # share of windows, signs and lights switched on
    zenith: tuple[float, float, float]
    horizon: tuple[float, float, float]
    cloud_cover: float  # 0 clear .. 1 overcast
    cloud_rgb: tuple[float, float, float]
    haze_m: float  # distance at which 63 % of a surface's colour is replaced by haze
    haze_rgb: tuple[float, float, float]
    noise: float  # sensor noise sigma in 8-bit grey levels
    headlights: float  # the camera car's own low beams on the road ahead
    winter: bool = False  # bare trees and hedges, snow on pavements
    stars: bool = False
    wet: float = 0.0  # 0 dry .. 1 soaked: the road darkens and mirrors facades, lights and sky
    precip: str = ""  # falling "rain" (streaks) or "snow" (flakes) over the image; "" = none
    precip_amount: float = 0.0  # opacity of the falling layer


CONDITIONS = {
    "day": Condition(
        "day", (1.0, 0.99, 0.96), 0.3, 0.0, 0.0, (0.28, 0.48, 0.85), (0.75, 0.84, 0.95), 0.4, (1.0, 1.0, 1.0), 320.0, (0.78, 0.84, 0.92), 1.5, 0.0
    ),
    "dusk": Condition(
        "dusk", (0.52, 0.4, 0.42), 0.1, 0.45, 0.3, (0.16, 0.17, 0.38), (0.98, 0.55, 0.3), 0.35, (0.85, 0.48, 0.42), 200.0, (0.6, 0.42, 0.38), 3.0, 0.4
    ),
    "night": Condition(
        "night",
        (0.05, 0.055, 0.09),
        0.0,
        1.0,
        0.45,
        (0.008, 0.012, 0.035),
        (0.1, 0.07, 0.06),
        0.3,
        (0.07, 0.06, 0.06),
        75.0,
        (0.03, 0.025, 0.03),
        6.0,
        1.0,
        stars=True,
    ),
    "fog": Condition(
        "fog", (0.78, 0.8, 0.82), 0.0, 0.25, 0.08, (0.76, 0.78, 0.8), (0.8, 0.82, 0.83), 1.0, (0.78, 0.8, 0.82), 26.0, (0.78, 0.8, 0.82), 2.5, 0.3
    ),
    "winter": Condition(
        "winter",
        (0.86, 0.9, 0.98),
        0.05,
        0.0,
        0.04,
        (0.6, 0.65, 0.72),
        (0.84, 0.86, 0.9),
        0.9,
        (0.7, 0.72, 0.76),
        160.0,
        (0.82, 0.84, 0.88),
        2.0,
        0.0,
        winter=True,
    ),
    # Weather of the pretraining corpus (adapt.synth.corpus); the demo's traversals use none.
    "overcast": Condition(
        "overcast", (0.8, 0.81, 0.84), 0.0, 0.0, 0.02, (0.6, 0.62, 0.66), (0.78, 0.79, 0.81), 1.0, (0.68, 0.69, 0.72), 220.0, (0.76, 0.77, 0.8), 2.0, 0.0
    ),
    "golden": Condition(
        "golden", (0.95, 0.72, 0.5), 0.9, 0.0, 0.05, (0.35, 0.45, 0.75), (1.0, 0.72, 0.42), 0.25, (1.0, 0.82, 0.62), 260.0, (0.95, 0.75, 0.55), 2.0, 0.0
    ),
    "rain": Condition(
        "rain",
        (0.55, 0.57, 0.62),
        0.0,
        0.3,
        0.15,
        (0.36, 0.38, 0.42),
        (0.55, 0.57, 0.6),
        1.0,
        (0.42, 0.44, 0.48),
        90.0,
        (0.5, 0.52, 0.56),
        3.0,
        0.4,
        wet=0.8,
        precip="rain",
        precip_amount=0.35,
    ),
    "night_rain": Condition(
        "night_rain",
        (0.045, 0.05, 0.075),
        0.0,
        1.0,
        0.5,
        (0.02, 0.02, 0.035),
        (0.09, 0.075, 0.07),
        1.0,
        (0.08, 0.07, 0.07),
        60.0,
        (0.04, 0.035, 0.04),
        6.0,
        1.0,
        wet=1.0,
        precip="rain",
        precip_amount=0.2,
    ),
    "snow": Condition(
        "snow",
        (0.8, 0.84, 0.9),
        0.0,
        0.1,
        0.06,
        (0.66, 0.69, 0.74),
        (0.8, 0.82, 0.85),
        1.0,
        (0.76, 0.78, 0.8),
        70.0,
        (0.82, 0.84, 0.87),
        2.5,
        0.2,
        winter=True,
        precip="snow",
        precip_amount=0.8,
    ),
}


def blend(name: str, start: str, end: str, t: float) -> Condition:
    """The condition ``t`` of the way from ``start`` to ``end``: every light, colour and
    weather amount interpolated linearly, the flags (winter, stars, precipitation) of ``start``."""
    a, b = CONDITIONS[start], CONDITIONS[end]

    def mix(x, y):
        if isinstance(x, (bool, str)):
            return x
        if isinstance(x, tuple):
            return tuple(u + t * (v - u) for u, v in zip(x, y))
        return x + t * (y - x)

    return Condition(name, *(mix(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(Condition)[1:]))


# The study's hard condition above chance: the light of an hour before dusk. Chosen on the
# validation world (seed 501) among day-to-dusk blends, off the shelf with the generic ViT-S/16
# and GeM (`adapt eval configs/study.yaml head.name=gem` on each): R@1 0.54 / 0.33 / 0.15 / 0.07
# at 10 / 15 / 20 / 30 % of the way to dusk (dusk itself 0.06, night 0.10, chance about 0.06),
# and 15 % is the blend inside the 0.2-0.4 band (this preset, with its own traffic: 0.31).
CONDITIONS["late_afternoon"] = blend("late_afternoon", "day", "dusk", 0.15)


@dataclass(frozen=True)
class TraversalSpec:
    name: str
    condition: str  # key of CONDITIONS
    lateral_offset_m: float  # added to the lane offset, + = left
    yaw_jitter_deg: float  # amplitude of slow heading wobble
    start_time_s: float  # timestamp of frame 0 (seconds of a notional calendar)
    lead_cars: bool = False  # cars driving ahead in the camera lane
    parked_density: float = 0.4  # chance that each kerb slot holds a parked car
    pedestrians_per_100m: float = 8.0


TRAVERSALS = {
    "day": TraversalSpec("day", "day", 0.0, 1.0, 10 * 3600.0, parked_density=0.35),
    "day_offset": TraversalSpec("day_offset", "day", 1.5, 4.0, 86400 + 14 * 3600.0, lead_cars=True, parked_density=0.45, pedestrians_per_100m=12.0),
    "night": TraversalSpec("night", "night", 0.3, 2.0, 2 * 86400 + 22 * 3600.0, parked_density=0.55, pedestrians_per_100m=2.0),
    "dusk": TraversalSpec("dusk", "dusk", -0.4, 2.0, 3 * 86400 + 18.5 * 3600.0, lead_cars=True),
    "late_afternoon": TraversalSpec("late_afternoon", "late_afternoon", -0.4, 2.0, 9 * 86400 + 17 * 3600.0, lead_cars=True),
    "fog": TraversalSpec("fog", "fog", 0.6, 2.0, 4 * 86400 + 7 * 3600.0, pedestrians_per_100m=4.0),
    "winter": TraversalSpec("winter", "winter", 0.8, 2.5, 100 * 86400 + 12 * 3600.0, parked_density=0.4, pedestrians_per_100m=5.0),
    "overcast": TraversalSpec("overcast", "overcast", 0.2, 2.0, 5 * 86400 + 11 * 3600.0),
    "golden": TraversalSpec("golden", "golden", -0.2, 2.0, 6 * 86400 + 19 * 3600.0, lead_cars=True),
    "rain": TraversalSpec("rain", "rain", 0.4, 2.0, 7 * 86400 + 16 * 3600.0, lead_cars=True, pedestrians_per_100m=3.0),
    "night_rain": TraversalSpec("night_rain", "night_rain", 0.1, 2.0, 8 * 86400 + 23 * 3600.0, parked_density=0.5, pedestrians_per_100m=1.0),
    "snow": TraversalSpec("snow", "snow", 0.5, 2.5, 101 * 86400 + 9 * 3600.0, parked_density=0.3, pedestrians_per_100m=3.0),
}


def traversal_spec(name: str) -> TraversalSpec:
    """The preset called ``name``, or a ConfigError listing the valid ones."""
    if name not in TRAVERSALS:
        raise ConfigError(f"unknown synth traversal '{name}'; valid: {', '.join(TRAVERSALS)}")
    return TRAVERSALS[name]


def lamp_irradiance(px, py, pz, lamps_xyz: np.ndarray) -> np.ndarray:
    """Light from street lamps at points (px, py, pz), falling off with distance and angle."""
    e = np.zeros(np.broadcast_shapes(np.shape(px), np.shape(py), np.shape(pz)), dtype=np.float32)
    for lx, ly, lz in lamps_xyz:
        d2 = (px - lx) ** 2 + (py - ly) ** 2 + (pz - lz) ** 2
        down = np.clip((lz - pz) / np.sqrt(d2 + 1e-3), 0, 1)  # the head shines downwards
        e += (22.0 / (d2 + 4.0)) * (0.3 + 0.7 * down)
    return e


def shade(mat: Material, cond: Condition, light) -> np.ndarray:
    """Lit (h, w, 3) colour of a material under ``light`` (scalar or per-texel irradiance rgb)."""
    albedo = mat.albedo
    if cond.winter:
        lum = albedo.mean(-1, keepdims=True)
        bare = np.array([0.32, 0.25, 0.19], np.float32) * (0.6 + lum)
        albedo = np.where(mat.leaf[..., None], bare, albedo)
        if mat.snow is not None:
            albedo = albedo + (np.float32(0.93) - albedo) * mat.snow[..., None]
    on = (mat.lit_rank < cond.lit_fraction)[..., None]
    return albedo * light + mat.emissive * on


def pack(rgb: np.ndarray, alpha: np.ndarray | None = None) -> np.ndarray:
    """Flatten lit colour to RGBA8 texels in one uint32 each (alpha 0 = cut out)."""
    q = (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint32)
    a = np.uint32(255) if alpha is None else alpha.astype(np.uint32) * np.uint32(255)
    return (q[..., 0] | (q[..., 1] << 8) | (q[..., 2] << 16) | (a << 24)).ravel()


def cutout(mat: Material, cond: Condition) -> np.ndarray | None:
    """Coverage under ``cond``: winter strips the foliage off cut-out props."""
    if mat.alpha is None or not cond.winter:
        return mat.alpha
    return mat.alpha & ~mat.leaf
