"""Sky panorama: gradient, clouds, stars and an optional distant skyline over azimuth x elevation.

The sky is indexed by world azimuth, so it turns with the camera instead of being glued
to the image, and clouds wrap around 360 degrees without a seam. A skyline (hills, a far
city, or both) is painted into the same panorama: it is far enough to show no parallax
along a short route, so a silhouette at a fixed azimuth is exact enough.
"""

from __future__ import annotations

import numpy as np

from adapt.synth.conditions import Condition
from adapt.synth.noise import fbm, hash01

EL_MIN = -0.2  # radians; a little below the horizon covers gaps at the end of the street
N_AZ, N_EL = 1024, 192
SKYLINES = ("", "hills", "city", "hills+city")  # "" = open sky, the classic street's


def _silhouette(rgb, el, az, cond: Condition, seed: int, skyline: str) -> np.ndarray:
    """Paint far hills and/or city blocks, both fading into the haze colour."""
    haze = np.array(cond.haze_rgb, np.float32)
    if "hills" in skyline:
        top = 0.03 + 0.3 * fbm(az * 5, np.zeros_like(az), seed + 41, octaves=3, period_x=5) ** 2
        tone = np.array([0.26, 0.34, 0.27], np.float32) * np.array(cond.ambient, np.float32)
        rgb = np.where((el < top)[..., None], haze + (tone - haze) * 0.45, rgb)
    if "city" in skyline:
        n = 180  # blocks around the horizon, about 2 degrees each
        k = np.floor(az * n + 0.5 * hash01(np.floor(az * n), np.zeros(az.shape), seed + 43))
        r = hash01(k, np.ones(k.shape), seed + 47)
        top = np.where(hash01(k, np.full(k.shape, 2), seed + 53) < 0.25, 0.02, 0.04 + 0.12 * r + 0.3 * r**6)
        tone = np.array([0.3, 0.32, 0.38], np.float32) * np.array(cond.ambient, np.float32)
        body = haze + (tone - haze) * 0.6
        win = hash01(np.floor(az * N_AZ * 0.75), np.floor(el * 400), seed + 59) < 0.6 * cond.lit_fraction
        body = body + win[..., None] * np.array([0.55, 0.42, 0.25], np.float32) * (el < top - 0.004)[..., None]
        rgb = np.where((el < top)[..., None], body, rgb)
    return rgb


def sky_rgb(cond: Condition, seed: int, skyline: str = "") -> np.ndarray:
    """(N_EL, N_AZ, 3) float32 sky colour, row 0 at elevation EL_MIN; ``skyline`` one of SKYLINES."""
    el = np.linspace(EL_MIN, np.pi / 2, N_EL, dtype=np.float32)[:, None]
    az = (np.arange(N_AZ, dtype=np.float32)[None, :] + 0.5) / N_AZ
    g = (np.clip(el, 0, None) / (np.pi / 2)) ** 0.45
    zen, hor = np.array(cond.zenith, np.float32), np.array(cond.horizon, np.float32)
    rgb = hor + (zen - hor) * g[..., None]
    period = 24
    n = fbm(az * period, el * 9.0, seed + 17, octaves=4, period_x=period)
    cover = np.clip((n - (1.0 - cond.cloud_cover)) * 3.5, 0, 1) * np.clip(el / 0.04, 0, 1)
    tone = 0.72 + 0.35 * fbm(az * period * 2, el * 18.0, seed + 23, octaves=2, period_x=period * 2)
    cloud = np.array(cond.cloud_rgb, np.float32) * tone[..., None]
    rgb = rgb + (cloud - rgb) * cover[..., None]
    if cond.stars:
        star = (hash01(np.arange(N_AZ)[None, :], np.arange(N_EL)[:, None], seed + 29) > 0.9975) & (el > 0.08)
        rgb = rgb + (0.55 * star * (1 - cover))[..., None]
    if skyline:
        rgb = _silhouette(rgb, el, az, cond, seed, skyline)
    return rgb.astype(np.float32)
