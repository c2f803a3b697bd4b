"""``adapt route localize``: the top-K map frames for each query image.

A query is an image file, a folder of frames, a video or a bag; all but single images are
read like an ingested recording (same sampling options) into a temporary folder first.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tabulate import tabulate

from adapt.data.images import IMAGE_EXTS, load_rgb
from adapt.errors import BadImageError, ConfigError, DataError
from adapt.evaluation.extract import extract_descriptors
from adapt.evaluation.run import eval_options
from adapt.evaluation.search import search
from adapt.routes.dataset import read_traversal
from adapt.routes.ingest import write_traversal
from adapt.routes.mapping import load_map
from adapt.routes.model import load_adapted
from adapt.routes.sampling import Sampling
from adapt.routes.sources import open_source
from adapt.routes.store import RouteStore
from adapt.utils.confine import check_name


@dataclass(frozen=True)
class QueryFrame:
    label: str  # the file, or the recording and the frame's time (or number)
    file: Path
    t: float | None = None  # seconds on the recording's clock
    xy: tuple[float, float] | None = None  # the recording's own position (GPS: the map's UTM zone)


def query_frames(paths: list[Path], tmp: Path, topic: str | None, pose_topic: str | None, sampling: Sampling,
                 zone: int | None = None) -> list[QueryFrame]:
    """Every query frame, in the order given; recordings are sampled into ``tmp``."""
    out = []
    for i, p in enumerate(Path(p) for p in paths):
        if p.is_file() and p.suffix.lower() in IMAGE_EXTS:
            out.append(QueryFrame(str(p), p))
            continue
        folder = tmp / f"query{i}"
        meta = write_traversal(open_source(p, topic, pose_topic), folder, sampling, zone=zone, desc=f"query {p.name}")
        trav = read_traversal(folder)
        clock = meta["clock"] == "source"
        for k, (f, t) in enumerate(zip(trav.frames, trav.timestamps)):
            xy = None if trav.positions is None else (float(trav.positions[k, 0]), float(trav.positions[k, 1]))
            out.append(QueryFrame(f"{p}@{t:.3f}s" if clock else f"{p}#{k}", f, float(t) if clock else None, xy))
    return out


def _num(v) -> float | None:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def _why_unreadable(file: Path, label: str) -> str:
    """The decoder's reason for one unreadable query (extraction with skip_bad only flags it)."""
    try:
        load_rgb(file)
    except BadImageError as e:
        return str(e) if label == str(file) else f"{label}: {e}"
    return label


def localize(
    store: RouteStore,
    queries: list[Path],
    *,
    map_traversal: str | None = None,
    k: int = 5,
    topic: str | None = None,
    pose_topic: str | None = None,
    sampling: Sampling = Sampling(),
    rerun: Path | None = None,
) -> dict:
    """{"route", "map", "checkpoint_sha1", "queries": [{"query", "t", "position", "matches":
    [{"rank", "id", "frame", "score", "t", "x", "y"}]}], "unreadable"}; with ``rerun`` also an
    inspection recording at that path."""
    if k < 1:
        raise ConfigError(f"--top-k: must be >= 1, got {k}")
    if map_traversal is not None:
        check_name(map_traversal, "--map")
    store.require()
    cfg, model, sha = load_adapted(store)
    m = load_map(store, map_traversal, sha)
    extract, _ = eval_options(cfg)
    # query frames decoded from videos and bags live in ``tmp`` until the recording is written
    with tempfile.TemporaryDirectory(prefix="adapt-localize-") as tmp:
        items = query_frames(queries, Path(tmp), topic, pose_topic, sampling, zone=store.utm_zone())
        # query frames are new every call: never cached, and a bad one is reported, not fatal
        opts = replace(extract, skip_bad=True, cache_dir=None)
        desc, ok = extract_descriptors(model, [q.file for q in items], opts, desc="localize")
        bad = [q.label for q, good in zip(items, ok) if not good]
        if len(bad) == len(items):
            raise DataError(f"no query image could be read (first: {_why_unreadable(items[0].file, bad[0])})")
        keep = np.flatnonzero(ok)
        scores, ids = search(m.index, desc[keep], min(k, m.index.ntotal))
        results = []
        for q, s, r in zip(keep, scores, ids):
            matches = []
            for rank, (score, i) in enumerate(zip(s, r), start=1):
                f = m.frames.iloc[int(i)]
                matches.append({"rank": rank, "id": int(f["id"]), "frame": str(f["frame"]), "score": float(score),
                                "t": _num(f["t"]), "x": _num(f["x"]), "y": _num(f["y"])})
            results.append({"query": items[q].label, "t": items[q].t, "position": items[q].xy, "matches": matches})
        result = {"route": store.name, "map": m.traversal, "checkpoint_sha1": sha, "queries": results, "unreadable": bad}
        if rerun is not None:
            from adapt.routes.recording import record_localization

            map_frames = store.traversal_dir(m.traversal) / "frames"
            record_localization(rerun, result, [items[q].file for q in keep], map_frames, m.frames[["x", "y"]].to_numpy(float), cfg.data.image_size,
                                map_t=m.frames["t"].to_numpy(float))
    return result


def format_table(result: dict) -> str:
    def fmt(v, digits):
        return "" if v is None else f"{v:.{digits}f}"

    rows = [
        [q["query"] if m["rank"] == 1 else "", m["rank"], m["id"], m["frame"], f"{m['score']:.4f}", fmt(m["t"], 3), fmt(m["x"], 2), fmt(m["y"], 2)]
        for q in result["queries"]
        for m in q["matches"]
    ]
    headers = ["query", "rank", "map id", "map frame", "score", "t (s)", "x (m)", "y (m)"]
    return tabulate(rows, headers=headers, tablefmt="simple", disable_numparse=True)
