"""One traversal of the world: camera poses, the objects in the street and their textures.

Lamps and trees are the same in every traversal; vehicles and pedestrians are drawn from a
generator seeded by the world seed and the traversal name, so they differ between
traversals but not between two renders of the same traversal.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from adapt.synth.atlas import WorldAtlas, bake_world
from adapt.synth.conditions import CONDITIONS, Condition, TraversalSpec, cutout, pack, shade
from adapt.synth.noise import fbm
from adapt.synth.props import box_faces, car_materials, lamp_material, pedestrian_materials, tree_material

FPS = 10.0


@dataclass
class Scene:
    spec: TraversalSpec
    cond: Condition
    atlas: WorldAtlas
    poses: dict[str, np.ndarray]  # x, y, yaw, s, lat, t per frame
    objects: dict[str, np.ndarray]  # s0, lat, speed, flip, half_len, half_wid, t_from per object
    faces: dict[str, np.ndarray]  # obj, fa, la, fb, lb, tex per quad (object-local metres)
    tex_base: np.ndarray
    tex_w: np.ndarray
    tex_h: np.ndarray
    obj_pixels: np.ndarray  # uint32 RGBA8 texels of every object face texture


def _poses(world, spec: TraversalSpec) -> dict[str, np.ndarray]:
    p = world.params
    i = np.arange(world.frames, dtype=np.float64)
    salt = zlib.crc32(spec.name.encode())
    s = i * p.frame_spacing_m
    wobble = 2 * fbm(i / 45.0, np.zeros_like(i), world.seed * 7 + salt, octaves=2) - 1
    lat = p.lane_offset_m + spec.lateral_offset_m + 0.15 * wobble
    x, y, heading = world.route.pose(s, lat)
    jitter = 2 * fbm(i / 25.0, np.ones_like(i), world.seed * 13 + salt, octaves=2) - 1
    yaw = heading + np.deg2rad(spec.yaw_jitter_deg) * jitter
    return {"x": x, "y": y, "yaw": yaw, "s": s, "lat": lat, "t": spec.start_time_s + i / FPS}


class _Builder:
    """Accumulates objects, their quads and their lit textures."""

    def __init__(self, cond: Condition):
        self.cond = cond
        self.obj: list[tuple] = []
        self.faces: list[tuple] = []
        self.tex: list[np.ndarray] = []
        self.tex_shape: list[tuple[int, int]] = []

    def texture(self, mat, light: float) -> int:
        self.tex.append(pack(shade(mat, self.cond, np.array(self.cond.ambient, np.float32) * light), cutout(mat, self.cond)))
        self.tex_shape.append(mat.albedo.shape[:2])
        return len(self.tex) - 1

    def add(self, s0, lat, speed, flip, half_len, half_wid, faces, t_from=-np.inf) -> None:
        k = len(self.obj)
        self.obj.append((s0, lat, speed, flip, half_len, half_wid, t_from))
        self.faces.extend((k, *f) for f in faces)


def _occluders(b: _Builder, world, spec: TraversalSpec, rng: np.random.Generator, ppm: int) -> None:
    p, r = world.params, world.route
    kerb, lights = p.half_road_m, b.cond.lit_fraction > 0
    s_lo, s_hi, duration = r.s[0], r.s[-1], world.frames / FPS
    cam_speed = p.frame_spacing_m * FPS

    def vehicle(s0, lat, speed, flip, on, t_from=-np.inf):
        (length, width, _), mats = car_materials(rng, ppm, on)
        ids = [b.texture(m, 1.0 + 0.6 * b.cond.lamp) for m in mats]
        faces = [(fa, la, fb, lb, ids[slot]) for fa, la, fb, lb, slot in box_faces(length, width)]
        b.add(s0, lat, speed, flip, length / 2, width / 2, faces, t_from)

    for side in (1, -1):  # parked cars: left-side ones face against the traffic
        s = s_lo
        while s < s_hi:
            if rng.random() < spec.parked_density and np.all(np.abs(world.crossings + 1.75 - s) > 7):
                vehicle(s + 2.4, side * (kerb - 1.0), 0.0, np.pi if side > 0 else 0.0, False)
                s += 4.8 + rng.uniform(0.6, 2.5)
            else:
                s += rng.uniform(4, 12)
    for _ in range(int(rng.poisson(duration / 4 + 1))):  # oncoming traffic, met at time tm
        speed, tm = rng.uniform(6, 12), rng.uniform(-5, duration + 5)
        vehicle((cam_speed + speed) * tm, 1.6, -speed, np.pi, lights)
    if spec.lead_cars:  # cars pulling out ahead of the camera and slowly drawing away
        for tm in np.sort(rng.uniform(0, duration, max(1, int(duration / 12)))):
            speed = cam_speed + rng.uniform(0.5, 2.0)
            vehicle(cam_speed * tm + 9.0 - speed * tm, p.lane_offset_m, speed, 0.0, lights, tm)
    for _ in range(int(rng.poisson(spec.pedestrians_per_100m * (s_hi - s_lo) / 100))):
        (depth, width, _), mats = pedestrian_materials(rng, ppm)
        ids = [b.texture(m, 1.0 + 0.6 * b.cond.lamp) for m in mats]
        speed = 0.0 if rng.random() < 0.3 else rng.uniform(-1.4, 1.4)
        faces = [(fa, la, fb, lb, ids[slot]) for fa, la, fb, lb, slot in box_faces(depth, width)]
        side = rng.choice([-1, 1])
        b.add(rng.uniform(s_lo, s_hi), side * (kerb + rng.uniform(0.6, 2.2)), speed, np.pi if speed < 0 else 0.0, depth / 2, width / 2, faces)


def build_scene(world, spec: TraversalSpec) -> Scene:
    cond = CONDITIONS[spec.condition]
    key = ("atlas", cond.name)
    if key not in world.cache:
        world.cache[key] = bake_world(world, cond)
    ppm = world.params.texels_per_m
    kerb = world.params.half_road_m
    b = _Builder(cond)
    lamp = b.texture(lamp_material(ppm), 1.0)
    autumn = bool(world.variety and world.variety.autumn)
    trees = [b.texture(tree_material(v, ppm, autumn), 1.0 + 0.8 * cond.lamp) for v in range(4)]
    for s, side in zip(world.lamps["s"], world.lamps["side"]):
        b.add(s, side * (kerb + 0.35), 0.0, 0.0, 0.3, 1.0, [(0.0, side * 0.2, 0.0, side * (0.2 - 1.6), lamp)])
    for s, side, v in zip(world.trees["s"], world.trees["side"], world.trees["variant"]):
        b.add(s, side * (kerb + 1.1), 0.0, 0.0, 2.0, 2.0, [(-2.0, 0.0, 2.0, 0.0, trees[v]), (0.0, 2.0, 0.0, -2.0, trees[v])])
    _occluders(b, world, spec, np.random.default_rng([world.seed, zlib.crc32(spec.name.encode())]), ppm)
    objects = dict(zip(["s0", "lat", "speed", "flip", "half_len", "half_wid", "t_from"], map(np.array, zip(*b.obj))))
    faces = dict(zip(["obj", "fa", "la", "fb", "lb", "tex"], map(np.array, zip(*b.faces))))
    sizes = np.array([t.size for t in b.tex])
    shapes = np.array(b.tex_shape)
    return Scene(
        spec,
        cond,
        world.cache[key],
        _poses(world, spec),
        objects,
        faces,
        np.concatenate([[0], np.cumsum(sizes)[:-1]]),
        shapes[:, 1],
        shapes[:, 0],
        np.concatenate(b.tex),
    )
