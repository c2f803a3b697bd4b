"""Write rendered traversals in the generic traversal format, and a montage to look at them.

Layout (read by ``adapt.data.formats``): ``<out>/<traversal>/frames/000000.jpg ...``,
``poses.csv`` (frame,t,x,y,yaw), ``meta.json``, plus ``<out>/world.json`` for the whole
world. Every file is written through a temporary name, so an interrupted render never
leaves a truncated JPEG or CSV that a loader would trust.
"""

from __future__ import annotations

import contextlib
import json
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from adapt.errors import ConfigError, DataError
from adapt.synth.conditions import traversal_spec
from adapt.synth.render import render_frame, scene
from adapt.synth.scene import FPS
from adapt.synth.world import build_world
from adapt.utils.console import progress_bar
from adapt.utils.io import atomic_path, atomic_write_json, atomic_write_text, read_json_object

SOURCE = "adapt synth"
JPEG_QUALITY = 90
_FRAME_RE = re.compile(r"^(\d{6})\.jpg$")


def _write_jpeg(path: Path, img: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        Image.fromarray(img).save(tmp, format="JPEG", quality=JPEG_QUALITY)


def _drop_stale_frames(frames_dir: Path, frames: int) -> None:
    """Remove frames beyond ``frames`` left by an earlier, longer render into the same folder."""
    for f in frames_dir.glob("*.jpg"):
        m = _FRAME_RE.match(f.name)
        if m and int(m.group(1)) >= frames:
            f.unlink()


def write_traversals(out: Path, world, specs, folders, size: tuple[int, int], progress: bool, source: str = SOURCE, extra_meta=None) -> list[Path]:
    """Render and write each spec of ``world`` into ``out/<folder>``; ``extra_meta`` is appended to meta.json."""
    h, w = size
    frames, dirs = world.frames, []
    for n, (spec, folder) in enumerate(zip(specs, folders)):
        d = out / folder
        (d / "frames").mkdir(parents=True, exist_ok=True)
        _drop_stale_frames(d / "frames", frames)
        for i in progress_bar(range(frames), desc=f"synth {spec.name}", disable=not progress, unit="frame"):
            _write_jpeg(d / "frames" / f"{i:06d}.jpg", render_frame(world, spec, i, (h, w)))
        poses = scene(world, spec).poses
        yaw = (poses["yaw"] + np.pi) % (2 * np.pi) - np.pi
        rows = [f"{i:06d}.jpg,{poses['t'][i]:.3f},{poses['x'][i]:.4f},{poses['y'][i]:.4f},{yaw[i]:.6f}" for i in range(frames)]
        atomic_write_text(d / "poses.csv", "frame,t,x,y,yaw\n" + "\n".join(rows) + "\n")
        atomic_write_json(
            d / "meta.json",
            {
                "name": spec.name,
                "condition": spec.condition,
                "source": source,
                "seed": world.seed,
                "frames": frames,
                "image_size": [h, w],
                "fps": int(FPS),
                "frame_spacing_m": world.params.frame_spacing_m,
                "lateral_offset_m": spec.lateral_offset_m,
                "yaw_jitter_deg": spec.yaw_jitter_deg,
                **(extra_meta or {}),
            },
        )
        dirs.append(d)
        world.cache.pop(("scene", spec))  # keep one baked atlas in memory, not one per condition
        if all(later.condition != spec.condition for later in specs[n + 1 :]):
            world.cache.pop(("atlas", spec.condition))
    return dirs


def render_route(
    out_dir,
    seed: int = 0,
    frames: int = 300,
    traversals: Sequence[str] = ("day", "day_offset", "night"),
    image_size: tuple[int, int] = (224, 224),
    progress: bool = True,
) -> list[Path]:
    """Render ``traversals`` of the world ``seed`` into ``out_dir``; returns the traversal folders.

    Frame i of every traversal is taken at the same arc length (i * frame_spacing_m), so
    index and metric correspondence agree. Same arguments give byte-identical files.
    """
    if isinstance(traversals, str):
        traversals = (traversals,)
    specs = [traversal_spec(n) for n in traversals]
    if len(set(traversals)) != len(traversals):
        raise ConfigError(f"synth traversals repeat a name: {list(traversals)}")
    h, w = (int(v) for v in image_size)
    if h < 8 or w < 8:
        raise ConfigError(f"synth image_size must be at least 8x8, got {list(image_size)}")
    world = build_world(seed, frames)
    out = Path(out_dir)
    dirs = write_traversals(out, world, specs, [s.name for s in specs], (h, w), progress)
    atomic_write_json(
        out / "world.json",
        {
            "source": SOURCE,
            "seed": seed,
            "frames": frames,
            "traversals": list(traversals),
            "image_size": [h, w],
            "fps": int(FPS),
            "frame_spacing_m": world.params.frame_spacing_m,
            "world": world.describe(),
        },
    )
    return dirs


def _written_by_synth(folder: Path) -> bool:
    """A traversal folder (not a link) whose meta.json names ``adapt synth`` as its source."""
    if folder.is_symlink() or (folder / "frames").is_symlink():
        return False
    try:
        return read_json_object(folder / "meta.json").get("source") == SOURCE
    except DataError:
        return False


def _remove_synth_traversal(folder: Path) -> None:
    """Delete what ``write_traversals`` writes in ``folder``, nothing else; the folders go
    only when that leaves them empty."""
    frames = folder / "frames"
    if frames.is_dir():
        for f in frames.iterdir():
            if _FRAME_RE.match(f.name) and f.is_file():
                f.unlink()
    for name in ("poses.csv", "meta.json"):
        (folder / name).unlink(missing_ok=True)
    for d in (frames, folder):
        with contextlib.suppress(OSError):  # something else is in it: it stays
            d.rmdir()


def claim_world_dir(out_dir, seed: int, frames: int, traversals: Sequence[str], image_size: tuple[int, int], overwrite: bool = False) -> None:
    """Make ``out_dir`` ready for ``render_route``, never mixing two worlds in one folder.

    An absent or empty folder, or one holding exactly the world these arguments render
    (rendering it again writes the same bytes), is used as it is. Any other content is
    refused unless ``overwrite``, which removes only what ``adapt synth`` wrote there (its
    world.json and traversal folders) and refuses, before deleting anything, when a traversal
    folder it did not write would stay beside the new world."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} is a file, not a folder")
    entries = sorted(out.iterdir()) if out.is_dir() else []
    if not entries:
        return
    try:
        info = read_json_object(out / "world.json")
    except DataError:
        info = {}
    wanted = {"source": SOURCE, "seed": seed, "frames": frames, "traversals": list(traversals), "image_size": list(image_size)}
    if all(info.get(k) == v for k, v in wanted.items()) and all(e.name == "world.json" or e.name in traversals for e in entries):
        return
    listed = ", ".join(e.name for e in entries[:5]) + (", ..." if len(entries) > 5 else "")
    if not overwrite:
        raise ConfigError(
            f"--out: {out} is not empty ({listed}) and does not hold this world; give --overwrite to replace what adapt synth wrote there, or choose an empty folder"
        )
    foreign = [e for e in entries if (e / "frames").is_dir() and not _written_by_synth(e)]
    if foreign:
        raise ConfigError(
            f"--out: {foreign[0]} holds frames adapt synth did not write; --overwrite would leave them in the new world: move them, or choose an empty folder"
        )
    for e in entries:
        if e.is_dir() and _written_by_synth(e):
            _remove_synth_traversal(e)
    (out / "world.json").unlink(missing_ok=True)


def montage_tile(path: Path) -> Image.Image:
    """One rendered frame for a montage sheet, or a DataError naming the missing file."""
    if not path.is_file():
        raise DataError(f"{path}: frame missing for the montage")
    with Image.open(path) as im:
        return im.convert("RGB")


def montage(world_dir, png_path, places: int = 6) -> Path:
    """PNG grid: one row per traversal, one column per place (the same frame index in each row)."""
    world_dir = Path(world_dir)
    try:
        info = json.loads((world_dir / "world.json").read_text())
        names, frames = list(info["traversals"]), int(info["frames"])
    except (OSError, ValueError, KeyError) as e:
        raise DataError(f"{world_dir}: not a rendered synth world ({e})") from None
    places = max(1, min(int(places), frames))
    cols = np.linspace(0, frames - 1, places + 2)[1:-1].round().astype(int) if frames > places + 1 else np.arange(places)
    tiles = [[montage_tile(world_dir / name / "frames" / f"{i:06d}.jpg") for i in cols] for name in names]
    tw, th = tiles[0][0].size
    font = ImageFont.load_default(size=max(10, th // 14))
    left, top, gap = max(90, tw // 2), max(22, th // 9), 4
    sheet = Image.new("RGB", (left + places * (tw + gap), top + len(names) * (th + gap)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for c, i in enumerate(cols):
        draw.text((left + c * (tw + gap) + 4, 4), f"frame {i}", fill=(0, 0, 0), font=font)
    for r, name in enumerate(names):
        y = top + r * (th + gap)
        draw.text((6, y + th // 2 - 8), name, fill=(0, 0, 0), font=font)
        for c, im in enumerate(tiles[r]):
            sheet.paste(im, (left + c * (tw + gap), y))
    png_path = Path(png_path)
    with atomic_path(png_path) as tmp:
        sheet.save(tmp, format="PNG")
    return png_path
