"""Writers of small datasets in each reader's on-disk layout, for the order and summary tests.

``l_route`` is the geometry they share: 30 frames heading west for 15 frames, then north, so
that sorting by UTM easting (what file names of the utm layout sort by) is not temporal order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.conftest import place_image, write_generic_traversal, write_image

HZ = 16.0


def l_route(n: int = 30, step: float = 20.0, offset: float = 0.0) -> np.ndarray:
    """(n, 2) easting/northing of an L: west along the first half, then north."""
    half = n // 2
    pts = [(500000.0 + step * (half - 1 - i), 6960000.0 + offset) for i in range(half)]
    pts += [(500000.0 + offset, 6960000.0 + step * (i - half + 1)) for i in range(half, n)]
    return np.array(pts)


def utm_name(east: float, north: float, pano: str = "", stamp: str = "") -> str:
    fields = ["", f"{east:.2f}", f"{north:.2f}", "56", "J", "-27.47", "153.02", pano, "", "", "", "", "", stamp, ""]
    return "@".join(fields) + ".jpg"


def write_utm(root: Path, timestamps: bool, n: int = 30, database: str = "database") -> Path:
    """Database and queries along ``l_route``; without timestamps the frame number is only in
    pano_id (``<sequence>_<frame:05d>``), as the St Lucia downloaders write it."""
    for folder, seq, seed, offset in ((database, "100909_0845", 0, 0.0), ("queries", "180809_1545", 1, 3.0)):
        for i, (e, nn) in enumerate(l_route(n, offset=offset)):
            if timestamps:  # pano_id deliberately counts backwards: the timestamp must win
                name = utm_name(e, nn, pano=f"{seq}_{n - i:05d}", stamp=f"{1000 + i / HZ:.4f}")
            else:
                name = utm_name(e, nn, pano=f"{seq}_{i:05d}")
            write_image(root / folder / name, place_image(i, seed=seed, size=(16, 16)))
    return root


def write_gardens_point(root: Path, n: int = 30) -> Path:
    for seed, name in enumerate(("day_left", "day_right")):
        for i in range(n):
            write_image(root / name / f"Image{i:03d}.jpg", place_image(i, seed=seed, size=(16, 16)))
    return root


def write_vprbench(root: Path, n: int = 30) -> Path:
    """ref/ and query/ with ``ground_truth_new.npy`` (+-1 frame), an object array as VPR-Bench saves it."""
    for seed, name in enumerate(("ref", "query")):
        for i in range(n):
            write_image(root / name / f"{i:07d}.jpg", place_image(i, seed=seed, size=(16, 16)))
    gt = np.empty((n, 2), dtype=object)
    for q in range(n):
        gt[q] = [q, [d for d in (q - 1, q, q + 1) if 0 <= d < n]]
    np.save(root / "ground_truth_new.npy", gt, allow_pickle=True)
    return root


def write_generic(root: Path, n: int = 30) -> Path:
    for seed, name in enumerate(("day", "night")):
        write_generic_traversal(root / name, n, seed, condition=name, spacing=10.0)
    return root


def write_robotcar(root: Path, n: int = 30) -> Path:
    """Two traversals, images every 1/16 s, an INS csv in metres along ``l_route``."""
    for seed, trav in enumerate(("2014-12-09-13-21-02", "2014-12-16-18-44-24")):
        t0 = 1_418_000_000_000_000 + seed * 10**12
        stamps = [t0 + round(i * 1e6 / HZ) for i in range(n)]
        for i, s in enumerate(stamps):
            write_image(root / trav / "stereo" / "centre" / f"{s}.png", place_image(i, seed=seed, size=(16, 16)))
        pos = l_route(n, offset=2.0 * seed)
        rows = ["timestamp,northing,easting"] + [f"{s},{p[1]:.3f},{p[0]:.3f}" for s, p in zip(stamps, pos)]
        (root / trav / "gps").mkdir(parents=True)
        (root / trav / "gps" / "ins.csv").write_text("\n".join(rows) + "\n")
    return root
