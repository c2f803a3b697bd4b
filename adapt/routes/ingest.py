"""``adapt route ingest``: each recording becomes one traversal of the route.

A traversal is written in the generic traversal format (``frames/``, ``poses.csv`` when the
recording has positions, else ``timestamps.csv``, and ``meta.json``), built under the route's
``.staging/`` folder and renamed into ``traversals/`` when complete. Frames are renamed in
order (``000000.jpg`` ...); the table's ``source`` column keeps each one's name in the
recording (its file name in a folder, ``drive.mp4#12`` in a video or a bag), which maps and
localisation show. Its meta.json records a fingerprint of the source (path, size, mtime,
topics, sampling): ingesting the same recording the same way again changes nothing, and
``frames_sha1`` (of the frames written) catches a copy of an ingested recording under another
path. meta.json also records the image size and, where the recording says it (a bag's
CameraInfo, the first frame's EXIF), the horizontal field of view (``hfov_deg``, else null).
A traversal whose image size differs from the route's first one, or whose field of view
differs from it by more than ``FOV_TOLERANCE_DEG`` where both are known, is ingested with a
warning naming both sizes and both fields of view: another camera or field of view sees the
places differently.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image

from adapt.errors import ConfigError, DataError
from adapt.routes.sampling import Sampler, Sampling, Track
from adapt.routes.sources import BAG_KINDS, CorruptFrame, Source, open_source, source_kind
from adapt.routes.store import RouteStore
from adapt.utils.confine import check_name
from adapt.utils.console import notice, progress_bar

log = logging.getLogger(__name__)

JPEG_QUALITY = 95
FOV_TOLERANCE_DEG = 1.0  # fields of view further apart than this are another camera or zoom


def fingerprint(source: Source, sampling: Sampling) -> str:
    """What makes an ingest repeatable: the files (path, size, mtime), topics and sampling."""
    path = source.path.resolve()
    files = sorted(f for f in path.rglob("*") if f.is_file()) if path.is_dir() else [path]
    stats = [f.stat() for f in files]
    key = {
        "path": str(path),
        "size": sum(s.st_size for s in stats),
        "mtime_ns": max((s.st_mtime_ns for s in stats), default=0),
        "files": len(files),
        "topic": source.topic,
        "pose_topic": source.pose_topic,
        "sampling": sampling.describe(),
    }
    return hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()


def _save(path: Path, image: np.ndarray, copy_from: Path | None) -> None:
    if copy_from is not None:
        shutil.copyfile(copy_from, path)  # the recorded JPEG, not a second lossy encoding
    else:
        Image.fromarray(image).save(path, format="JPEG", quality=JPEG_QUALITY)


def write_traversal(source: Source, folder: Path, sampling: Sampling, zone: int | None = None, desc: str = "ingest") -> dict:
    """Sample, decode and write ``source`` into ``folder``; returns the meta.json fields."""
    samples = source.poses()
    track = Track.from_samples(samples, source.path, zone) if samples is not None else None
    if sampling.every_metres is not None and track is None:
        raise ConfigError(f"--every-metres needs positions; {source.path} has no GPS (NavSatFix) or odometry topic")
    if sampling.fps is not None and not source.clock:
        raise ConfigError(f"--fps needs timestamps; the file names in {source.path} carry none")
    frames_dir = folder / "frames"
    frames_dir.mkdir(parents=True)
    sampler = Sampler(sampling, track)
    times: list[float] = []
    sources: list[str] = []
    size = None
    outside = 0
    first_corrupt = ""
    with progress_bar(total=source.image_count, desc=desc, unit="img", leave=False) as bar:
        for item in source.images():
            bar.update(1)
            if track is not None and not track.covers(item.t):
                outside += 1
                continue
            if not sampler.due(item.t):
                continue
            try:
                image = item.decode()
            except CorruptFrame as e:
                source.count("corrupt_frames")
                first_corrupt = first_corrupt or str(e)
                continue
            if size is None:
                size = image.shape[:2]
            elif image.shape[:2] != size:
                raise DataError(
                    f"{source.path}: the image at t={item.t:.3f} s is {image.shape[1]}x{image.shape[0]}, earlier ones are "
                    f"{size[1]}x{size[0]}; a traversal needs one image size (split or resize the recording)"
                )
            _save(frames_dir / f"{len(times):06d}.jpg", image, item.copy_from)
            sampler.take(item.t)
            times.append(item.t)
            sources.append(item.name)
    skipped = {k: v for k, v in {**source.stats, "outside_positions": outside}.items() if v}
    if not times:
        why = f" ({', '.join(f'{k} {v}' for k, v in skipped.items())})" if skipped else ""
        raise DataError(f"{source.path}: no frame could be read{why}{'; first: ' + first_corrupt if first_corrupt else ''}")
    if skipped:
        log.warning(
            "%s: kept %d frames; skipped %s%s",
            source.path,
            len(times),
            ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in skipped.items()),
            f" (first corrupt: {first_corrupt})" if first_corrupt else "",
        )
    t = np.asarray(times)
    table = pd.DataFrame({"frame": [f"{i:06d}.jpg" for i in range(len(t))], "t": [f"{ti:.6f}" for ti in t]})
    if track is not None:
        xy = track.at(t)
        table["x"], table["y"] = [f"{x:.4f}" for x in xy[:, 0]], [f"{y:.4f}" for y in xy[:, 1]]
    # pandas quotes a source name that holds a comma or a quote
    table["source"] = sources
    table.to_csv(folder / ("poses.csv" if track is not None else "timestamps.csv"), index=False)
    steps = np.diff(t)
    rate = 1.0 / float(np.median(steps)) if source.clock and len(t) > 1 and np.median(steps) > 0 else None
    hfov = source.field_of_view()
    return {
        "source": str(source.path.resolve()),
        "kind": source.kind,
        "topic": source.topic,
        "positions": track.describe() if track is not None else None,
        "clock": "source" if source.clock else "frame index",
        "time_range": [float(t[0]), float(t[-1])],
        "sampling": sampling.describe(),
        "frames": len(t),
        "image_size": [int(size[0]), int(size[1])],
        "hfov_deg": round(hfov, 1) if hfov is not None else None,
        "frame_rate_hz": rate,
        "skipped": skipped,
    }


def frames_sha1(folder: Path) -> str:
    """One sha1 over the frame files in order: equal for the same frames however they were named."""
    h = hashlib.sha1()
    for f in sorted(folder.iterdir()):
        h.update(f.read_bytes())
    return h.hexdigest()


def _fov(hfov) -> str:
    return f"a {hfov:.1f}° field of view" if hfov is not None else "an unknown field of view"


def warn_other_camera(store: RouteStore, name: str, size: list[int], hfov: float | None = None) -> None:
    """One warning when traversal ``name`` (``size`` (height, width), ``hfov`` degrees) has
    another image size than the route's first traversal, or a field of view more than
    FOV_TOLERANCE_DEG away where both are known (a meta.json from before hfov_deg: unknown)."""
    first = next(iter(store.traversal_names()), None)
    if first is None:
        return
    meta = store.meta(first)
    theirs, their_fov = meta.get("image_size"), meta.get("hfov_deg")
    their_fov = float(their_fov) if isinstance(their_fov, (int, float)) else None
    other_size = bool(theirs) and list(theirs) != list(size)
    other_fov = hfov is not None and their_fov is not None and abs(hfov - their_fov) > FOV_TOLERANCE_DEG
    if not (other_size or other_fov):
        return
    their_size = f"{theirs[1]}x{theirs[0]}" if theirs else "of unknown size"
    log.warning(
        "traversal '%s' is %dx%d with %s, '%s' is %s with %s: another camera or field of view (both are resized and centre-cropped to "
        "data.image_size, so the same place looks different); check that it is the route's camera",
        name,
        size[1],
        size[0],
        _fov(hfov),
        first,
        their_size,
        _fov(their_fov),
    )


def ingest(
    store: RouteStore,
    paths: list[Path],
    *,
    topic: str | None = None,
    pose_topic: str | None = None,
    sampling: Sampling = Sampling(),
    name: str | None = None,
) -> list[tuple[str, bool]]:
    """Ingest each source as a traversal; returns (traversal name, newly written) per source."""
    if name is not None:
        check_name(name, "--name")
        if len(paths) > 1:
            raise ConfigError("--name names one traversal; give a single SOURCE with it")
    for p in paths:  # every source must at least exist before the first one is written
        source_kind(Path(p))
    with store.writer():
        return [_ingest_one(store, Path(p), topic, pose_topic, sampling, name) for p in paths]


def _ingest_one(store: RouteStore, p: Path, topic: str | None, pose_topic: str | None, sampling: Sampling, name: str | None) -> tuple[str, bool]:
    source = open_source(p, topic, pose_topic)
    if topic is not None and source.kind not in BAG_KINDS:
        log.info("%s is a %s: --topic does not apply", p, source.kind)
    fp = fingerprint(source, sampling)
    done = store.find_fingerprint(fp)
    if done is not None:
        return done, False
    if name is not None and name in store.traversal_names():
        raise DataError(f"route '{store.name}' already has a traversal '{name}' from another source or sampling; choose another --name")
    tname = name or store.free_name(p.stem if p.is_file() else p.name)
    staged = store.staging()
    try:
        meta = write_traversal(source, staged, sampling, zone=store.utm_zone(), desc=f"ingest {tname}")
        meta["frames_sha1"] = frames_sha1(staged / "frames")
        same = next((n for n in store.traversal_names() if store.meta(n).get("frames_sha1") == meta["frames_sha1"]), None)
        if same is not None:
            notice(f"{p}: the same frames as traversal '{same}' (a copy of that recording): not ingested again")
            return same, False
        warn_other_camera(store, tname, meta["image_size"], meta["hfov_deg"])
        meta = {"name": tname, "condition": "", **meta, "fingerprint": fp, "ingested": datetime.now(UTC).isoformat()}
        (staged / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
        store.publish(staged, store.traversals_dir / tname)
    finally:
        store.discard(staged)
    return tname, True
