"""Facade families of the pretraining corpus: brick rows, office towers, stucco houses with
pitched roofs, shopfronts and industrial sheds, each with its own palette and proportions.

``classic`` is the demo street's mixed facade (``facades.facade_style``), unchanged; the
others reuse its painters with their own draws. Like a classic facade, a family facade is a
pure function of (texture seed, width, family), so aliased segments stay pixel-identical.
"""

from __future__ import annotations

import numpy as np

from adapt.errors import ConfigError
from adapt.synth.canvas import Canvas, Material
from adapt.synth.facades import FacadeStyle, facade_material, facade_style, ground_floor, shop_sign, upper_floors, wall_pattern

BRICK_RGB = np.array([(0.56, 0.26, 0.18), (0.66, 0.34, 0.22), (0.45, 0.22, 0.17), (0.78, 0.66, 0.45), (0.6, 0.45, 0.35)], np.float32)
OFFICE_RGB = np.array([(0.7, 0.7, 0.68), (0.42, 0.44, 0.47), (0.82, 0.78, 0.7), (0.22, 0.24, 0.27), (0.55, 0.6, 0.62)], np.float32)
STUCCO_RGB = np.array([(0.95, 0.9, 0.78), (0.93, 0.8, 0.7), (0.85, 0.9, 0.86), (0.96, 0.94, 0.9), (0.9, 0.78, 0.55), (0.8, 0.85, 0.93)], np.float32)
SHOP_RGB = np.array([(0.9, 0.88, 0.82), (0.35, 0.15, 0.12), (0.15, 0.3, 0.25), (0.85, 0.75, 0.6), (0.2, 0.22, 0.3)], np.float32)
SHED_RGB = np.array([(0.6, 0.62, 0.63), (0.3, 0.42, 0.55), (0.35, 0.5, 0.38), (0.55, 0.3, 0.2), (0.85, 0.83, 0.76), (0.45, 0.45, 0.47)], np.float32)
ROOF_RGB = np.array([(0.45, 0.2, 0.15), (0.25, 0.25, 0.28), (0.35, 0.3, 0.27)], np.float32)


def _pick(rng, palette: np.ndarray) -> np.ndarray:
    return palette[rng.integers(len(palette))] * rng.uniform(0.9, 1.08, 3).astype(np.float32)


def _style(*, ground, floors, floor_h, pattern, kind, wall, trim, pitch, win_w, win_h, top=0.6, roof_h=0.0, roof_n=1) -> FacadeStyle:
    return FacadeStyle(
        height=float(ground + floors * floor_h + top),
        ground_floor=float(ground),
        floors=int(floors),
        floor_h=float(floor_h),
        pattern=pattern,
        ground_kind=kind,
        wall=wall,
        trim=np.float32(trim) * np.ones(3, np.float32),
        win_pitch=float(pitch),
        win_w=float(win_w),
        win_h=float(win_h),
        roof_h=float(roof_h),
        roof_n=int(roof_n),
    )


def _brick_row(rng, width):
    pitch, fh = rng.uniform(1.6, 2.4), rng.uniform(2.8, 3.2)
    return _style(
        ground=rng.uniform(3.2, 3.8),
        floors=rng.integers(2, 4),
        floor_h=fh,
        pattern="brick",
        kind=str(rng.choice(["home", "shop"], p=[0.8, 0.2])),
        wall=_pick(rng, BRICK_RGB),
        trim=rng.choice([0.95, 0.9]),
        pitch=pitch,
        win_w=pitch * rng.uniform(0.4, 0.5),
        win_h=fh * rng.uniform(0.55, 0.65),
    )


def _office(rng, width):
    pitch, fh = rng.uniform(1.4, 2.2), rng.uniform(3.4, 3.9)
    floors = min(int(rng.integers(5, 13)), 2 + int(width))  # no 40 m tower on a 3 m plot
    return _style(
        ground=rng.uniform(4.5, 5.5),
        floors=floors,
        floor_h=fh,
        pattern=str(rng.choice(["glass", "plain", "blocks"], p=[0.5, 0.3, 0.2])),
        kind="shop",
        wall=_pick(rng, OFFICE_RGB),
        trim=rng.choice([0.3, 0.6, 0.85]),
        pitch=pitch,
        win_w=pitch * rng.uniform(0.65, 0.85),
        win_h=fh * rng.uniform(0.5, 0.7),
        top=1.0,
    )


def _house(rng, width):
    pitch, fh = rng.uniform(2.0, 3.2), rng.uniform(2.6, 3.0)
    return _style(
        ground=rng.uniform(2.9, 3.3),
        floors=rng.integers(0, 2),
        floor_h=fh,
        pattern="stucco",
        kind="home",
        wall=_pick(rng, STUCCO_RGB),
        trim=rng.choice([0.95, 0.3, 0.55]),
        pitch=pitch,
        win_w=pitch * rng.uniform(0.35, 0.5),
        win_h=fh * rng.uniform(0.45, 0.6),
        top=0.3,
        roof_h=min(0.45 * width, rng.uniform(2.0, 4.0)),
        roof_n=1,
    )


def _shopfront(rng, width):
    pitch, fh = rng.uniform(1.8, 2.8), rng.uniform(2.8, 3.3)
    return _style(
        ground=rng.uniform(4.0, 4.8),
        floors=rng.integers(1, 4),
        floor_h=fh,
        pattern=str(rng.choice(["plain", "blocks", "siding"])),
        kind="shop",
        wall=_pick(rng, SHOP_RGB),
        trim=rng.choice([0.95, 0.25]),
        pitch=pitch,
        win_w=pitch * rng.uniform(0.45, 0.6),
        win_h=fh * rng.uniform(0.45, 0.6),
    )


def _shed(rng, width):
    height = rng.uniform(5.0, 8.5)
    return _style(
        ground=height,
        floors=0,
        floor_h=3.0,
        pattern="ribs",
        kind="shed",
        wall=_pick(rng, SHED_RGB),
        trim=rng.choice([0.3, 0.6, 0.9]),
        pitch=3.0,
        win_w=1.5,
        win_h=1.0,
        top=0.3,
        roof_h=rng.uniform(0.8, 1.8),
        roof_n=max(1, int(width / rng.uniform(3.0, 5.0))),
    )


FAMILIES = {"classic": None, "brick_row": _brick_row, "office": _office, "house": _house, "shopfront": _shopfront, "shed": _shed}


def family_style(seed: int, width: float, family: str = "classic") -> FacadeStyle:
    """The coarse parameters of a facade of ``family``, or a ConfigError listing the families."""
    if family not in FAMILIES:
        raise ConfigError(f"unknown facade family '{family}'; valid: {', '.join(FAMILIES)}")
    if family == "classic":
        return facade_style(seed, width)
    return FAMILIES[family](np.random.default_rng([seed, 1, 7]), width)


def roof_profile(u, height, roof_h, roof_n):
    """Top edge of a facade at segment parameter ``u`` in [0, 1): gables of ``roof_h`` over ``height``."""
    t = u * roof_n
    return height + roof_h * (1 - np.abs(2 * (t - np.floor(t)) - 1))


def _shed_front(c: Canvas, rng, st: FacadeStyle, width: float) -> None:
    """Roller doors, a personnel door, a strip of high windows and sometimes a company sign."""
    x = rng.uniform(0.5, 1.5)
    while x < width - 3.5:
        dw = rng.uniform(3.0, 5.0)
        if x + dw > width - 0.5:
            break
        r = c.fill(x, 0, x + dw, min(st.height - 1.2, rng.uniform(3.5, 4.8)), _pick(rng, SHED_RGB) * 0.85)
        c.albedo[r] *= np.where((np.arange(r[0].stop - r[0].start) % 4) == 0, 0.7, 1.0)[:, None, None]
        x += dw + rng.uniform(1.0, 4.0)
    if x < width - 1.4:
        c.fill(x, 0, x + 1.0, 2.2, st.trim * 0.7)
    r = c.fill(0.4, st.height - 1.0, width - 0.4, st.height - 0.4, (0.2, 0.24, 0.28), glow=(0.9, 0.95, 1.0), rank=rng.random())
    c.albedo[r] *= np.where((np.arange(r[1].stop - r[1].start) // int(1.2 * c.ppm)) % 2 == 0, 1.0, 0.6)[None, :, None]
    if rng.random() < 0.5 and width > 6:
        w = min(width - 1.0, rng.uniform(3.0, 7.0))
        shop_sign(c, rng, (width - w) / 2, st.height - 2.2, (width + w) / 2, st.height - 1.3)


def family_material(seed: int, width: float, ppm: int, family: str = "classic") -> Material:
    if family == "classic":
        return facade_material(seed, width, ppm)
    st = family_style(seed, width, family)
    rng = np.random.default_rng([seed, 2, 7])
    c = Canvas(width, st.height + st.roof_h, ppm)
    wall_pattern(c, st, seed)
    upper_floors(c, rng, st, width)
    if st.ground_kind == "shed":
        _shed_front(c, rng, st, width)
    else:
        ground_floor(c, rng, st, width)
    if st.roof_h > 0:  # a dark verge along the gables' slopes and above them (never shown past the top)
        top = roof_profile(c.x_grid() / width, st.height, st.roof_h, st.roof_n)
        verge = c.z_grid() > top - 0.3
        c.albedo[verge] = ROOF_RGB[rng.integers(len(ROOF_RGB))]
        c.emissive[verge] = 0.0
        c.lit_rank[verge] = 2.0
        if st.roof_n == 1 and st.roof_h > 1.5:  # attic window in a house's gable end
            c.fill(width / 2 - 0.35, st.height + 0.4, width / 2 + 0.35, st.height + 1.1, (0.16, 0.2, 0.26), glow=(1.0, 0.8, 0.5), rank=rng.random())
    edge = max(1, int(0.15 * ppm))
    c.albedo[:, :edge] *= 0.7
    c.albedo[:, -edge:] *= 0.7
    return c.material()
