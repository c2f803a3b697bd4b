"""What ``adapt route localize --rerun`` shows besides the matches: each recorded query frame's
similarity to every map frame (its descriptor computed once more), the sequence matching
replayed over each recording as ``Localizer.step`` ran it (streaming equals offline), the
thresholds the map was calibrated at, and whether each match was right, where the query frame
has a position to check it against."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adapt.config import load_config
from adapt.inspect.along_route import AlongRoute, along_route
from adapt.routes.localizer import map_descriptors, prefetch_batches


@dataclass
class Replay:
    similarity: np.ndarray  # (Q, N) cosine similarity of each query frame to each map frame
    frames: list[str]  # the map frames' files, by map row
    single_top1: np.ndarray  # (Q,) the map frame (row of the map) each query matches alone
    along: AlongRoute | None  # matching along the route; None where every frame was matched alone
    streamed: np.ndarray  # (Q,) bool: the frame was matched along its recording
    # "single_frame" / "sequence" -> the map's calibration there ({threshold, precision, recall}), None: none
    thresholds: dict[str, dict | None]
    radius_m: float  # a match within this of the query frame's position is right
    positives: list[np.ndarray | None]  # per query, the map frames within radius_m; None without a position
    right: dict[str, list[bool | None]]  # "single_frame" / "sequence" -> per query; None where not known


def replay(localizer, result: dict, query_files: list[Path], streams: list[int | None], map_xy: np.ndarray) -> Replay:
    """``streams[i]``: which recording query i is a frame of (None: an image matched alone)."""
    descriptors = np.concatenate(
        [localizer.model.describe(batch) for batch, _ in prefetch_batches(query_files, localizer.model.transform, localizer.batch_size, skip_bad=False)]
    )
    sim = descriptors @ map_descriptors(localizer.map.index).T
    streamed = np.array([s is not None for s in streams]) & (result["matching"]["method"] != "single-frame")
    along = None
    if streamed.any():
        # a new stream at each recording, as route localize resets the matcher there
        starts = [i for i, s in enumerate(streams) if i == 0 or s is None or s != streams[i - 1]]
        along = along_route(sim, starts, localizer.sequence.method, dataclasses.asdict(localizer.sequence.settings))
    calibration = localizer.map.info.get("calibration") or {}
    thresholds = {"single_frame": calibration.get("single-frame"), "sequence": None if along is None else calibration.get(along.method)}
    path = localizer.store.model_dir / "config.yaml"
    radius = load_config(path if path.is_file() else None).data.radius_m
    positives, right = [], {"single_frame": [], "sequence": []}
    single_top1 = sim.argmax(axis=1)
    for i, q in enumerate(result["queries"]):
        if q["position"] is None or not np.isfinite(map_xy).all():
            positives.append(None)
            right["single_frame"].append(None)
            right["sequence"].append(None)
            continue
        near = np.linalg.norm(map_xy - np.asarray(q["position"], dtype=float), axis=1) <= radius
        positives.append(np.flatnonzero(near))
        right["single_frame"].append(bool(near[single_top1[i]]))
        right["sequence"].append(bool(near[along.top1[i]]) if along is not None and streamed[i] else None)
    return Replay(sim, localizer.map.frames["frame"].astype(str).tolist(), single_top1, along, streamed, thresholds, radius, positives, right)
