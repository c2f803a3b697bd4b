"""Ray casting of a pinhole camera into the baked world, vectorised in numpy.

The camera is level (no pitch or roll), so every pixel of an image column shares the
column's horizontal ray direction, and a vertical wall is hit at one depth per column:
ray-wall intersection is a (columns x walls) problem, after which each pixel's hit height,
ground point or sky direction is a broadcast of a per-row by a per-column array. Objects
are vertical quads too and are composited as the nearest few hits per column.

A wet road mirrors the same column: the ray reflected at a ground pixel meets the wall at
depth t at the height that the unreflected ray reaches below the ground, so the mirror image
is one more gather with the sign of z flipped (objects are not mirrored).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageFilter

from adapt.synth.conditions import TraversalSpec, traversal_spec
from adapt.synth.families import roof_profile
from adapt.synth.ground import LEVELS, TILE_PX
from adapt.synth.scene import FPS, Scene, build_scene
from adapt.synth.sky import EL_MIN, N_AZ, N_EL

VIEW_M = 120.0  # objects and walls beyond this are not intersected (haze hides them)
LAYERS = 4  # object hits kept per column: enough for a tree's crossed quads in front of a car
ALPHA = np.uint32(1 << 24)  # texel >= ALPHA <=> alpha byte set (RGBA8 packed little-endian)
_TILE_SHIFT = TILE_PX.bit_length() - 1


@dataclass
class Rig:
    """Everything about the camera that does not change from frame to frame."""

    f: float
    xc: np.ndarray  # (W,) x / z of each column's ray in the camera frame
    yc: np.ndarray  # (H,) y / z of each row's ray (up positive)
    hz: int  # rows above the horizon
    az_off: np.ndarray  # (W,) azimuth of each column relative to the yaw
    sky_row: np.ndarray  # (hz, W) first texel of the sky panorama row each pixel looks at
    tg: np.ndarray  # (H - hz,) forward distance at which each lower row meets the ground
    g_lvl: np.ndarray  # (H - hz,) ground mip level of each lower row
    vignette: np.ndarray  # (H, W)
    beam: np.ndarray  # (H, W) headlight pattern on the ground, 0 above the horizon
    noise: np.ndarray  # (H + 32, W + 32, 3) unit Gaussian noise, cropped at random per frame


def _rig(world, size: tuple[int, int]) -> Rig:
    key = ("rig", size)
    if key in world.cache:
        return world.cache[key]
    h, w = size
    p = world.params
    f = (w / 2) / np.tan(np.deg2rad(p.hfov_deg) / 2)
    xc = ((np.arange(w) + 0.5 - w / 2) / f).astype(np.float32)
    yc = ((h / 2 - np.arange(h) - 0.5) / f).astype(np.float32)
    hz = int((yc > 0).sum())
    el = np.arctan2(yc[:hz, None], np.sqrt(1 + xc[None, :] ** 2))
    sky_row = np.rint((el - EL_MIN) / (np.pi / 2 - EL_MIN) * (N_EL - 1)).astype(np.int64) * N_AZ
    tg = (p.camera_height_m / -yc[hz:]).astype(np.float32)
    g_lvl = np.clip(np.log2(np.maximum(tg * p.ground_texels_per_m / f, 1.0)).astype(np.int64), 0, LEVELS - 1)
    r2 = (xc[None, :] ** 2 + yc[:, None] ** 2) / (xc[-1] ** 2 + yc[0] ** 2)
    a, b = tg[:, None], tg[:, None] * xc[None, :]
    beam = np.zeros((h, w), np.float32)
    beam[hz:] = np.exp(-(((b - 0.3) / (0.8 + 0.3 * a)) ** 2)) * np.clip((a - 2) / 2, 0, 1) * 40 / (a * a + 30)
    noise = np.random.default_rng([world.seed, h, w]).standard_normal((h + 32, w + 32, 3)).astype(np.float32)
    rig = Rig(float(f), xc, yc, hz, -np.arctan(xc.astype(np.float64)), sky_row, tg, g_lvl, (1 - 0.22 * r2).astype(np.float32), beam, noise)
    world.cache[key] = rig
    return rig


def scene(world, spec: TraversalSpec | str) -> Scene:
    spec = traversal_spec(spec) if isinstance(spec, str) else spec
    key = ("scene", spec)
    if key not in world.cache:
        world.cache[key] = build_scene(world, spec)
    return world.cache[key]


def _hits(x, y, dx, dy, ax, ay, bx, by):
    """(W, M) forward depth and segment parameter of each column ray on each segment; inf = miss."""
    ex, ey = bx - ax, by - ay
    qx, qy = ax - x, ay - y
    denom = dx[:, None] * ey - dy[:, None] * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qx * ey - qy * ex) / denom
        u = (qx * dy[:, None] - qy * dx[:, None]) / denom
    t = np.where((t > 0.05) & (u >= 0) & (u < 1), t, np.inf)
    return t, u


def _ground(rg: Rig, at, x: float, y: float, dx, dy) -> np.ndarray:
    """Atlas index of the ground texel under each pixel below the horizon."""
    lay = at.ground
    lvl = rg.g_lvl[:, None]
    shift = _TILE_SHIFT - lvl
    mask = (1 << shift) - 1
    scale = (lay.ppm / 2.0**lvl).astype(np.float32)
    gx = np.float32(x - lay.x0) + rg.tg[:, None] * dx.astype(np.float32)
    gy = np.float32(y - lay.y0) + rg.tg[:, None] * dy.astype(np.float32)
    px = np.clip((gx * scale).astype(np.int64), 0, (lay.ntx << shift) - 1)
    py = np.clip((gy * scale).astype(np.int64), 0, (lay.nty << shift) - 1)
    tile = lay.tilemap[(py >> shift) * lay.ntx + (px >> shift)]
    return at.ground_base[lvl] + (tile << (2 * shift)) + ((py & mask) << shift) + (px & mask)


def _objects(world, sc: Scene, rg: Rig, pose, tw, px, depth, gmask) -> None:
    """Composite the nearest object quads in front of the walls into px/depth/gmask."""
    x, y, dx, dy, s_cam, lat_cam, tau = pose
    ob, fc = sc.objects, sc.faces
    s_obj = ob["s0"] + ob["speed"] * tau
    rel = s_obj - s_cam
    collide = (np.abs(rel) < ob["half_len"] + 1.5) & (np.abs(ob["lat"] - lat_cam) < ob["half_wid"] + 0.6)
    keep = (rel > -8) & (rel < VIEW_M) & (tau >= ob["t_from"]) & ~collide
    fi = np.nonzero(keep[fc["obj"]])[0]
    if fi.size == 0:
        return
    o = fc["obj"][fi]
    ox, oy, oh = world.route.pose(s_obj[o], ob["lat"][o])
    ch, sh = np.cos(oh + ob["flip"][o]), np.sin(oh + ob["flip"][o])
    fa, la, fb, lb = fc["fa"][fi], fc["la"][fi], fc["fb"][fi], fc["lb"][fi]
    t, u = _hits(x, y, dx, dy, ox + fa * ch - la * sh, oy + fa * sh + la * ch, ox + fb * ch - lb * sh, oy + fb * sh + lb * ch)
    t[t >= tw[:, None]] = np.inf
    k = min(LAYERS, fi.size)
    order = np.argpartition(t, k - 1, axis=1)[:, :k] if fi.size > k else np.broadcast_to(np.arange(k), t.shape).copy()
    tk = np.take_along_axis(t, order, 1)
    near_first = np.argsort(tk, 1)
    order, tk = np.take_along_axis(order, near_first, 1), np.take_along_axis(tk, near_first, 1)
    uk = np.take_along_axis(u, order, 1)
    ppm, camh = world.params.texels_per_m, np.float32(world.params.camera_height_m)
    for layer in reversed(range(k)):  # far to near, so nearer hits overwrite
        cols = np.nonzero(np.isfinite(tk[:, layer]))[0]
        if cols.size == 0:
            continue
        tex = fc["tex"][fi[order[cols, layer]]]
        w, h = sc.tex_w[tex], sc.tex_h[tex]
        tcol = tk[cols, layer].astype(np.float32)
        uc = np.minimum((uk[cols, layer] * w).astype(np.int64), w - 1)
        z = camh + tcol[None, :] * rg.yc[:, None]
        v = (z * ppm).astype(np.int64)
        texel = sc.obj_pixels.take(sc.tex_base[tex] + np.clip(v, 0, h - 1) * w + uc)
        hit = (z >= 0) & (v < h) & (texel >= ALPHA)
        px[:, cols] = np.where(hit, texel, px[:, cols])
        depth[:, cols] = np.where(hit, tcol, depth[:, cols])
        gmask[:, cols] &= ~hit


def render_frame(world, traversal: TraversalSpec | str, index: int, image_size: tuple[int, int] = (224, 224)) -> np.ndarray:
    """Frame ``index`` of ``traversal`` as an (H, W, 3) uint8 RGB image."""
    sc = scene(world, traversal)
    rg = _rig(world, (int(image_size[0]), int(image_size[1])))
    at, p, wl = sc.atlas, world.params, world.walls
    if not 0 <= index < world.frames:
        raise IndexError(f"frame {index} outside 0..{world.frames - 1}")
    x, y, yaw, s_cam = (float(sc.poses[k][index]) for k in ("x", "y", "yaw", "s"))
    dx = np.cos(yaw) + rg.xc.astype(np.float64) * np.sin(yaw)
    dy = np.sin(yaw) - rg.xc.astype(np.float64) * np.cos(yaw)
    m = np.nonzero(((wl["s1"] > s_cam - 10) & (wl["s0"] < s_cam + VIEW_M)) | (wl["side"] == 0))[0]
    t, u = _hits(x, y, dx, dy, wl["ax"][m], wl["ay"][m], wl["bx"][m], wl["by"][m])
    j = np.argmin(t, 1)
    cols = np.arange(len(j))
    tw, uw, wall = t[cols, j], u[cols, j], m[j]
    miss = ~np.isfinite(tw)
    tw = np.where(miss, 1e4, tw).astype(np.float32)
    lvl = np.clip(np.log2(np.maximum(tw * p.texels_per_m / rg.f, 1.0)).astype(np.int64), 0, LEVELS - 1)
    ww, wh = at.wall_w[wall, lvl], at.wall_h[wall, lvl]
    ucol = np.minimum((uw * ww).astype(np.int64), ww - 1)
    top = np.where(miss, -1.0, roof_profile(uw, wl["height"][wall], wl["roof_h"][wall], wl["roof_n"][wall])).astype(np.float32)
    z = np.float32(p.camera_height_m) + tw[None, :] * rg.yc[:, None]
    v = np.clip((z * (p.texels_per_m / 2.0**lvl).astype(np.float32)).astype(np.int64), 0, wh - 1)
    idx = at.wall_base[wall, lvl] + v * ww + ucol
    depth = np.repeat(tw[None, :], len(rg.yc), 0)
    hz = rg.hz
    sky = z[:hz] > top
    az = ((yaw + rg.az_off) * (N_AZ / (2 * np.pi))).astype(np.int64) % N_AZ
    idx[:hz] = np.where(sky, at.sky_base + rg.sky_row + az, idx[:hz])
    depth[:hz][sky] = 0.0
    gmask = np.zeros(idx.shape, bool)
    gmask[hz:] = z[hz:] < 0
    idx[hz:] = np.where(gmask[hz:], _ground(rg, at, x, y, dx, dy), idx[hz:])
    depth[hz:] = np.where(gmask[hz:], rg.tg[:, None], depth[hz:])
    px = at.pixels.take(idx)
    refl = None
    if sc.cond.wet > 0:
        zr = -z[hz:]
        vr = np.clip((zr * (p.texels_per_m / 2.0**lvl).astype(np.float32)).astype(np.int64), 0, wh - 1)
        mirror = np.clip(hz - 1 - np.arange(len(zr)), 0, None)
        sky_r = at.sky_base + rg.sky_row[mirror] + az
        refl = at.pixels.take(np.where(zr > top, sky_r, at.wall_base[wall, lvl] + vr * ww + ucol))
    pose = (x, y, dx, dy, s_cam, float(sc.poses["lat"][index]), index / FPS)
    _objects(world, sc, rg, pose, tw, px, depth, gmask)
    return _finish(world, sc, rg, index, px, depth, gmask, refl)


def _precip_layer(world, size: tuple[int, int], kind: str) -> np.ndarray:
    """(H + 32, W + 32) opacity of falling rain streaks or snow flakes, cropped at random per frame."""
    key = ("precip", size, kind)
    if key not in world.cache:
        h, w = size[0] + 32, size[1] + 32
        rng = np.random.default_rng([world.seed, h, w, 2])
        drops = (rng.random((h, w)) < (0.004 if kind == "rain" else 0.006)).astype(np.float32)
        layer = np.zeros_like(drops)
        if kind == "rain":  # slanted streaks about a twelfth of the image long
            for k in range(max(3, size[0] // 12)):
                layer += np.roll(drops, (k, k // 4), (0, 1)) * np.float32(0.6)
        else:  # flakes of a few pixels
            for dy, dx in ((0, 0), (0, 1), (1, 0), (1, 1)):
                layer += np.roll(drops, (dy, dx), (0, 1)) * np.float32(0.25 if size[0] < 96 else 0.4)
        world.cache[key] = np.clip(layer, 0, 1)
    return world.cache[key]


def _finish(world, sc: Scene, rg: Rig, index: int, px, depth, gmask, refl=None) -> np.ndarray:
    """Camera-side effects: wet road, headlights, haze/fog, glare, rain/snow, vignetting, noise, quantisation."""
    cond = sc.cond
    h, w = px.shape
    rgb = px.view(np.uint8).reshape(h, w, 4)[..., :3].astype(np.float32)
    if refl is not None:  # darker asphalt, mirroring more at grazing angles (near the horizon)
        hz = rg.hz
        k = np.float32(cond.wet) * (0.15 + 0.6 * np.exp(-np.abs(rg.yc[hz:]) / 0.12))[:, None, None]
        mirrored = refl.view(np.uint8).reshape(h - hz, w, 4)[..., :3].astype(np.float32)
        wet = rgb[hz:] * (1 - 0.45 * np.float32(cond.wet)) * (1 - k) + mirrored * k * np.float32(0.9)
        rgb[hz:] = np.where(gmask[hz:, :, None], wet, rgb[hz:])
    gain = rg.vignette
    if cond.headlights > 0:
        amp = 0.6 * cond.headlights / (float(np.mean(cond.ambient)) + 0.05)
        gain = gain * (1 + amp * np.where(gmask, rg.beam, 0))
    rgb *= gain[..., None]
    haze = 1 - np.exp(-depth / np.float32(cond.haze_m))
    rgb += (np.array(cond.haze_rgb, np.float32) * 255 - rgb) * haze[..., None]
    if cond.lamp > 0:  # glare around lamps, lit windows and headlights, blurred at 1/4 size
        bright = Image.fromarray(np.clip((rgb - 200) * 4, 0, 255).astype(np.uint8))
        small = bright.resize((max(1, w // 4), max(1, h // 4)), Image.BOX).filter(ImageFilter.GaussianBlur(1.5))
        rgb += np.asarray(small.resize((w, h), Image.BILINEAR), np.float32) * np.float32(0.9 * cond.lamp)
    if cond.precip:
        oy, ox = np.random.default_rng([world.seed, index, zlib.crc32(sc.spec.name.encode()), 1]).integers(0, 32, 2)
        a = _precip_layer(world, (h, w), cond.precip)[oy : oy + h, ox : ox + w] * np.float32(cond.precip_amount)
        tone = np.float32(235.0 if cond.precip == "snow" else 190.0)
        rgb += (tone - rgb) * a[..., None]
    if cond.noise > 0:
        oy, ox = np.random.default_rng([world.seed, index, zlib.crc32(sc.spec.name.encode())]).integers(0, 32, 2)
        rgb += rg.noise[oy : oy + h, ox : ox + w] * np.float32(cond.noise)
    rgb += 0.5
    np.clip(rgb, 0, 255, out=rgb)
    return rgb.astype(np.uint8)
