"""``adapt route map``: one traversal's descriptors in a saved FAISS index.

``maps/<version>/<T>/`` holds ``index.faiss`` (row i = frames.csv row i), ``frames.csv`` (id,
frame, source, t, x, y) and ``map.json``, which ties the map to the sha1 of the ``model.pt``
that made it: descriptors of another checkpoint live in another space, so maps belong to a
version, and a map whose checkpoint is not its version's is refused rather than searched.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import faiss
import numpy as np
import pandas as pd

from adapt.commands.build import cut_blocks, extract_options, search_options, sequence_options
from adapt.data.formats import route as dataset
from adapt.data.formats.common import read_csv_table
from adapt.data.formats.route import frame_sources, read_traversal
from adapt.errors import DataError
from adapt.evaluation.evaluate import evaluate
from adapt.evaluation.extract import extract_descriptors
from adapt.evaluation.precision_recall import pr_curve
from adapt.evaluation.search import build_index
from adapt.routes import versions
from adapt.routes.adaptation import load_adapted
from adapt.routes.store import RouteStore
from adapt.utils.confine import check_name
from adapt.utils.io import first_line, read_json_object

log = logging.getLogger(__name__)


@dataclass
class Map:
    traversal: str
    index: faiss.Index
    # id, frame, t, x, y (x, y empty without positions) and, where ingest kept it, source: the
    # frame's name in its recording
    frames: pd.DataFrame
    info: dict
    # what frames' t holds: "source" (seconds on the recording's clock) or "frame index" (its
    # number in the recording); None where neither the map nor its traversal says
    clock: str | None


def build_map(store: RouteStore, traversal: str, version: str | None = None) -> tuple[Path, bool]:
    """Write the map of ``traversal`` for ``version`` (default: the active one); returns (its
    folder, whether it was (re)built now)."""
    check_name(traversal, "--traversal")
    with store.require().writer():
        return _build_map(store, traversal, version)


def _build_map(store: RouteStore, traversal: str, version: str | None = None) -> tuple[Path, bool]:
    folder = store.traversal_dir(traversal)
    v = versions.get(store, version)
    out = v.maps_dir / traversal
    cfg, model, sha = load_adapted(store, version=None if version is None else v.name)
    meta = store.meta(traversal)
    fingerprint = meta.get("fingerprint")
    if (out / "map.json").is_file():
        old = read_json_object(out / "map.json")
        if old.get("checkpoint_sha1") == sha and old.get("traversal_fingerprint") == fingerprint:
            return out, False
    trav = read_traversal(folder)
    extract, search = extract_options(cfg), search_options(cfg)
    desc, ok = extract_descriptors(model, trav.frames, extract, desc=f"map {traversal}")
    keep = np.flatnonzero(ok)
    if len(keep) < len(ok):
        log.warning("map %s: %d undecodable frames left out", traversal, len(ok) - len(keep))
    if not len(keep):
        raise DataError(f"traversal '{traversal}': no decodable frames to map")
    trav = trav.subset(keep)
    index = build_index(desc[keep], search.index, **search.index_kwargs)
    pos = trav.positions if trav.positions is not None else np.full((len(trav), 2), np.nan)
    sources = frame_sources(folder)
    frames = pd.DataFrame(
        {
            "id": trav.ids,
            "frame": [f.name for f in trav.frames],
            "source": [sources.get(f.name, "") for f in trav.frames],
            "t": trav.timestamps,
            "x": pos[:, 0],
            "y": pos[:, 1],
        }
    )
    info = {
        "checkpoint_sha1": sha,
        "traversal_fingerprint": fingerprint,
        "clock": meta.get("clock"),
        "dim": int(desc.shape[1]),
        "index": search.index,
        "image_size": list(cfg.data.image_size),
        "calibration": calibrate(store, cfg, model, traversal),
    }
    save_map(store, traversal, index, frames, info, version)
    return out, True


def calibrate(store: RouteStore, cfg, model, traversal: str) -> dict:
    """The score thresholds at which the route's own frames reach ``eval.calibrate_precision``
    against the map of ``traversal``, single-frame and along the route (``eval.sequence``).

    The frames are the test blocks of every other recording with ground truth against the map
    (positions in one UTM zone, or equal lengths): frames adaptation never trained on, matched
    against the whole map as a robot's would be. A threshold chosen on these frames is applied
    to other frames later; where none reaches the precision, or no traversal has ground truth,
    the calibration says so and no match is ever called confident."""
    target = cfg.eval.calibrate_precision
    route = dataset.load(store.dir, cfg.data.match, cfg.data.window, cfg.data.radius_m)
    c = route.correspondence
    others = [name for name in route.traversals if name != traversal and c.recordings[name] != c.recordings[traversal] and c.rule(name, traversal) is not None]
    if not others:
        return {
            "calibrated": False,
            "target_precision": target,
            "why": f"no other recording of route '{store.name}' has ground truth against '{traversal}' (positions in one UTM zone or equal lengths)",
        }
    extract, search, sequence = extract_options(cfg), search_options(cfg), sequence_options(cfg)
    database = route.traversal(traversal)
    queries = [q for q in cut_blocks(route, cfg.data, others, "test") if len(q)]
    if not queries:
        return {"calibrated": False, "target_precision": target, "why": f"the test blocks of {', '.join(others)} are empty"}
    result = evaluate(model, route, database, queries, extract, search, sequence)
    out = {"calibrated": True, "target_precision": target, "queries": [q.name for q in queries], "frames": int(len(result.per_query))}
    rows = result.per_query
    has = rows["positive_ids"].map(len).to_numpy() > 0
    modes = {"single-frame": ("top_scores", "top_correct")}
    if sequence.method != "none":
        modes[sequence.method] = ("seq_top_scores", "seq_top_correct")
    # one curve over every query traversal's frames: the threshold must hold wherever the robot is
    for mode, (score, correct) in modes.items():
        curve = pr_curve(rows[score].map(lambda s: s[0]).to_numpy(np.float64), rows[correct].map(lambda c: bool(c[0])).to_numpy(), has)
        point = curve.threshold_for_precision(target)
        out[mode] = None if point is None else {"threshold": point.threshold, "precision": point.precision, "recall": point.recall}
    return out


def save_map(store: RouteStore, traversal: str, index: faiss.Index, frames: pd.DataFrame, info: dict, version: str | None = None) -> Path:
    """Publish the map of ``traversal`` for ``version`` (default: the active one; under
    ``store.writer()``): the index, its frames table (id, frame, t, x, y and source where given;
    row i = index entry i) and ``map.json``, which is ``info`` (checkpoint_sha1 at least) with
    the route, version, traversal, frame count and build time."""
    v = versions.get(store, version)
    out = v.maps_dir / traversal
    staged = store.staging()
    try:
        faiss.write_index(index, str(staged / "index.faiss"))
        frames[[c for c in ("id", "frame", "source", "t", "x", "y") if c in frames]].to_csv(staged / "frames.csv", index=False)
        meta = {"route": store.name, "version": v.name, "traversal": traversal, **info, "frames": len(frames), "built": datetime.now(UTC).isoformat()}
        (staged / "map.json").write_text(json.dumps(meta, indent=2) + "\n")
        store.publish(staged, out, replace=True)
    finally:
        store.discard(staged)
    return out


def map_names(store: RouteStore, version: str | None = None) -> list[str]:
    """The traversals mapped for ``version`` (default: the active one)."""
    folder = versions.get(store, version).maps_dir
    return sorted(p.parent.name for p in folder.glob("*/map.json")) if folder.is_dir() else []


def load_map(store: RouteStore, traversal: str | None, checkpoint_sha1: str, version: str | None = None) -> Map:
    """The map of ``traversal`` (or the version's only map) for ``version`` (default: the
    active one), refused when built by another checkpoint."""
    names = map_names(store.require(), version)
    if traversal is None:
        if len(names) != 1:
            listed = ", ".join(names) if names else "none yet; build one with `adapt route map " + store.name + " --traversal T`"
            raise DataError(f"route '{store.name}' has {len(names)} maps; choose one with --map (maps: {listed})")
        traversal = names[0]
    folder = versions.get(store, version).maps_dir / traversal
    if traversal not in names:
        raise DataError(f"route '{store.name}' has no map of '{traversal}'; build it with `adapt route map {store.name} --traversal {traversal}`")
    info = read_json_object(folder / "map.json")
    if info.get("checkpoint_sha1") != checkpoint_sha1:
        raise DataError(
            f"map '{traversal}' of route '{store.name}' is stale: built with checkpoint {str(info.get('checkpoint_sha1'))[:12]}, "
            f"the route's model is {checkpoint_sha1[:12]}; rebuild it with `adapt route map {store.name} --traversal {traversal}`"
        )
    frames = read_csv_table(folder / "frames.csv", ("id", "frame", "t", "x", "y"))
    try:
        index = faiss.read_index(str(folder / "index.faiss"))
    except RuntimeError as e:
        raise DataError(
            f"{folder / 'index.faiss'}: unreadable FAISS index ({first_line(e)}); rebuild it with `adapt route map {store.name} --traversal {traversal}`"
        ) from None
    if index.ntotal != len(frames):
        raise DataError(f"{folder}: index.faiss has {index.ntotal} entries, frames.csv {len(frames)} rows")
    # a map built before map.json said takes its traversal's word
    meta = store.traversals_dir / traversal / "meta.json"
    clock = info.get("clock") or (read_json_object(meta).get("clock") if meta.is_file() else None)
    return Map(traversal, index, frames, info, clock)
