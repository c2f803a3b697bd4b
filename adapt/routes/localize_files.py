"""``adapt route localize``: the top-K map frames for each query image.

A query is an image file, a folder of frames, a video or a bag; all but single images are
read like an ingested recording (same sampling options) into a temporary folder first. The
frames of a recording are a robot's stream: they are matched along the route with the
route's sequence matcher (``eval.sequence``), one stream per recording, unless
``single_frame``; a single image is always matched alone. A query is named by its source: the
file (a folder's frames too), or the recording and the frame's number in it (``drive.mp4#12``).
"""

from __future__ import annotations

import dataclasses
import tempfile
from dataclasses import dataclass
from pathlib import Path

from tabulate import tabulate

from adapt.config import load_config
from adapt.data.formats.route import frame_sources, read_traversal
from adapt.data.images import IMAGE_EXTS, load_rgb
from adapt.errors import BadImageError, ConfigError, DataError
from adapt.routes.ingest import write_traversal
from adapt.routes.localizer import Localizer
from adapt.routes.sampling import Sampling
from adapt.routes.sources import open_source
from adapt.routes.store import RouteStore
from adapt.utils.confine import check_name


@dataclass(frozen=True)
class QueryFrame:
    label: str  # the file, or the recording and the frame's number in it
    file: Path
    t: float | None = None  # seconds on the recording's clock
    xy: tuple[float, float] | None = None  # the recording's own position (GPS: the map's UTM zone)
    stream: int | None = None  # which recording it is a frame of (None: an image on its own)


def query_frames(paths: list[Path], tmp: Path, topic: str | None, pose_topic: str | None, sampling: Sampling, zone: int | None = None) -> list[QueryFrame]:
    """Every query frame, in the order given; recordings are sampled into ``tmp``."""
    out = []
    for i, p in enumerate(Path(p) for p in paths):
        if p.is_file() and p.suffix.lower() in IMAGE_EXTS:
            out.append(QueryFrame(str(p), p))
            continue
        folder = tmp / f"query{i}"
        meta = write_traversal(open_source(p, topic, pose_topic), folder, sampling, zone=zone, desc=f"query {p.name}")
        trav, sources = read_traversal(folder), frame_sources(folder)
        clock = meta["clock"] == "source"
        # a folder's frames are its files; a video's or a bag's are named after it (drive.mp4#12)
        within = p if meta["kind"] == "folder" else p.parent
        for k, (f, t) in enumerate(zip(trav.frames, trav.timestamps)):
            xy = None if trav.positions is None else (float(trav.positions[k, 0]), float(trav.positions[k, 1]))
            out.append(QueryFrame(str(within / sources[f.name]), f, float(t) if clock else None, xy, stream=i))
    return out


def _why_unreadable(file: Path, label: str) -> str:
    """The decoder's reason for one unreadable query (localisation with skip_bad only flags it)."""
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
    export: Path | None = None,
    single_frame: bool = False,
    threads: int | None = None,
    version: str | None = None,
) -> dict:
    """{"route", "map", "map_clock", "checkpoint_sha1", "queries": [{"query", "t", "position",
    "matches": [{"rank", "id", "frame", "source", "score", "t", "x", "y"}]}], "unreadable"};
    with ``rerun`` also an inspection recording at that path. A match's ``frame`` is its file in
    the map's traversal and ``source`` its name in the recording it was ingested from; its
    ``t`` is what ``map_clock`` says: seconds ("source") or the frame's number in its
    recording ("frame index"). One Localizer serves every query frame: the model and the map
    are read once, on ``threads`` (default: the route's ``runtime.localize_threads``). With
    ``export`` (an ``adapt export`` folder) the network runs on OpenVINO or ONNX Runtime and no
    PyTorch model is built: the route needs only its map. ``version``: the model version
    (default: the active one)."""
    if k < 1:
        raise ConfigError(f"--top-k: must be >= 1, got {k}")
    if map_traversal is not None:
        check_name(map_traversal, "--map")  # before anything is read: a bad name is the first error
    store.require()
    if export is not None:
        localizer = Localizer(store, map=map_traversal, version=version, model=export, threads=threads)
    else:
        cfg = load_config(store.model_file(version).parent / "config.yaml")  # no model.pt: says to adapt first
        localizer = Localizer(store, map=map_traversal, version=version, device=cfg.runtime.device, batch_size=cfg.eval.batch_size, threads=threads)
    sha, m = localizer.model.checkpoint_sha1, localizer.map
    # query frames decoded from videos and bags live in ``tmp`` until the recording is written
    with tempfile.TemporaryDirectory(prefix="adapt-localize-") as tmp:
        items = query_frames(queries, Path(tmp), topic, pose_topic, sampling, zone=store.utm_zone())
        # query frames are new every call: never cached, and a bad one is reported, not fatal
        streams = not single_frame and localizer.sequence.method != "none" and any(q.stream is not None for q in items)
        found = _along_streams(localizer, items, k) if streams else localizer.localize([q.file for q in items], k, skip_bad=True)
        bad = [q.label for q, matches in zip(items, found) if matches is None]
        if len(bad) == len(items):
            raise DataError(f"no query image could be read (first: {_why_unreadable(items[0].file, bad[0])})")
        results = [{"query": q.label, "t": q.t, "position": q.xy, "matches": matches} for q, matches in zip(items, found) if matches is not None]
        how = {"method": localizer.sequence.method, **dataclasses.asdict(localizer.sequence.settings)} if streams else {"method": "single-frame"}
        result = {
            "route": store.name,
            "version": localizer.version.name,
            "map": m.traversal,
            "map_clock": m.clock,
            "checkpoint_sha1": sha,
            "matching": how,
            "queries": results,
            "unreadable": bad,
        }
        if rerun is not None:
            from adapt.routes.recording import record_localization

            map_frames = store.traversal_dir(m.traversal) / "frames"
            files = [q.file for q, matches in zip(items, found) if matches is not None]
            record_localization(
                rerun,
                result,
                files,
                map_frames,
                m.frames[["x", "y"]].to_numpy(float),
                localizer.model.transform.size,
                map_t=m.frames["t"].to_numpy(float),
                localizer=localizer,
                streams=[q.stream for q, matches in zip(items, found) if matches is not None],
            )
    return result


def _along_streams(localizer: Localizer, items: list[QueryFrame], k: int) -> list[list[dict] | None]:
    """Each recording's frames matched along the route in their order, a new stream per
    recording; an image on its own is matched alone. An unreadable frame is None and leaves
    its stream going (a robot's camera drops a frame, the robot drives on)."""
    out: list[list[dict] | None] = []
    stream = object()
    for q in items:
        if q.stream is None:
            out.append(localizer.localize([q.file], k, skip_bad=True)[0])
            continue
        if q.stream != stream:
            localizer.reset()
            stream = q.stream
        try:
            out.append(localizer.step(q.file, k))
        except BadImageError:
            out.append(None)
    return out


# the header of the map frames' t, by what it holds (the map's clock; None: no map or
# traversal says)
T_HEADERS = {"source": "t (s)", "frame index": "frame no. in recording", None: "t"}


def format_table(result: dict) -> str:
    def fmt(v, digits):
        return "" if v is None else f"{v:.{digits}f}"

    t_digits = 0 if result["map_clock"] == "frame index" else 3
    rows = [
        [
            q["query"] if m["rank"] == 1 else "",
            m["rank"],
            m["id"],
            m["frame"],
            m["source"] or "",
            f"{m['score']:.4f}",
            fmt(m["t"], t_digits),
            fmt(m["x"], 2),
            fmt(m["y"], 2),
        ]
        for q in result["queries"]
        for m in q["matches"]
    ]
    headers = ["query", "rank", "map id", "map frame", "map source", "score", T_HEADERS[result["map_clock"]], "x (m)", "y (m)"]
    return tabulate(rows, headers=headers, tablefmt="simple", disable_numparse=True)
