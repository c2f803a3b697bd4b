"""Sky panorama: gradient, clouds and stars over azimuth x elevation.

The sky is indexed by world azimuth, so it turns with the camera instead of being glued
to the image, and clouds wrap around 360 degrees without a seam.
"""

from __future__ import annotations

import numpy as np

from adapt.data.synth.conditions import Condition
from adapt.data.synth.noise import fbm, hash01

EL_MIN = -0.2  # radians; a little below the horizon covers gaps at the end of the street
N_AZ, N_EL = 1024, 192


def sky_rgb(cond: Condition, seed: int) -> np.ndarray:
    """(N_EL, N_AZ, 3) float32 sky colour, row 0 at elevation EL_MIN."""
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
    return rgb.astype(np.float32)
