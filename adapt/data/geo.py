"""WGS84 latitude/longitude to UTM metres (Snyder's transverse Mercator series, as in the
``utm`` package), so GPS-tagged traversals can be compared with a metric radius."""

from __future__ import annotations

import numpy as np

_A = 6378137.0  # WGS84 semi-major axis
_F = 1 / 298.257223563
_E2 = _F * (2 - _F)
_EP2 = _E2 / (1 - _E2)
_K0 = 0.9996


def utm_zone(lat: float, lon: float) -> int:
    """Zone number, with the Norway and Svalbard exceptions."""
    if 56 <= lat < 64 and 3 <= lon < 12:
        return 32
    if 72 <= lat <= 84 and lon >= 0:
        for upper, zone in ((9, 31), (21, 33), (33, 35), (42, 37)):
            if lon < upper:
                return zone
    return int((lon + 180) // 6) % 60 + 1


def latlon_to_utm(lat, lon, zone: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """(easting, northing, zone) in metres; every point is projected into one zone (the first
    point's unless given) so distances along a route stay consistent across a zone border."""
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    if zone is None:
        zone = utm_zone(float(lat.flat[0]), float(lon.flat[0]))
    phi = np.radians(lat)
    lam = np.radians(lon - ((zone - 1) * 6 - 180 + 3))  # offset from the central meridian
    n = _A / np.sqrt(1 - _E2 * np.sin(phi) ** 2)
    t = np.tan(phi) ** 2
    c = _EP2 * np.cos(phi) ** 2
    a = np.cos(phi) * lam
    e4, e6 = _E2**2, _E2**3
    m = _A * (
        (1 - _E2 / 4 - 3 * e4 / 64 - 5 * e6 / 256) * phi
        - (3 * _E2 / 8 + 3 * e4 / 32 + 45 * e6 / 1024) * np.sin(2 * phi)
        + (15 * e4 / 256 + 45 * e6 / 1024) * np.sin(4 * phi)
        - (35 * e6 / 3072) * np.sin(6 * phi)
    )
    easting = _K0 * n * (a + (1 - t + c) * a**3 / 6 + (5 - 18 * t + t**2 + 72 * c - 58 * _EP2) * a**5 / 120) + 500000.0
    northing = _K0 * (m + n * np.tan(phi) * (a**2 / 2 + (5 - t + 9 * c + 4 * c**2) * a**4 / 24 + (61 - 58 * t + t**2 + 600 * c - 330 * _EP2) * a**6 / 720))
    northing = np.where(lat < 0, northing + 10000000.0, northing)
    return easting, northing, zone
