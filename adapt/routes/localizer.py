"""``adapt.Localizer``: a route's model and map loaded once, then any number of queries.

The descriptor backend is whatever ``model`` is: by default the route's ``model.pt`` through
``adapt.load``; the path of an ``adapt export`` folder (run by
``adapt.deploy.runtime.ExportedModel``, no PyTorch model built); or any object with
``transform(image) -> (3, H, W) tensor``, ``describe(batch) -> (B, D) float32 array`` on
stacked transformed images, and ``checkpoint_sha1`` (the sha1 of the ``model.pt`` its weights
come from, which the map must have been built with), e.g. an ``ExportedModel`` (whose
transform gives numpy arrays).
"""

from __future__ import annotations

import dataclasses
import math
import os
import queue
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

import faiss
import numpy as np
import torch

from adapt.commands.build import sequence_options
from adapt.config import load_config
from adapt.errors import BadImageError, ConfigError, DataError
from adapt.evaluation.evaluate import SequenceOptions
from adapt.evaluation.search import search
from adapt.evaluation.sequence import MATCHERS, build_matcher
from adapt.routes import versions
from adapt.routes.backends import check_threads, open_backend, torch_threads
from adapt.routes.mapping import load_map
from adapt.routes.store import RouteStore
from adapt.utils.confine import check_name

# decoded batches waiting for the network: enough to hide decoding, little memory
PREFETCH = 2


def _route_config(version: versions.Version):
    """The version's config; the defaults where it has none (a robot with only an export)."""
    path = version.dir / "config.yaml"
    return load_config(path if path.is_file() and path.read_text().strip() else None)


def _sequence_options(cfg, sequence) -> SequenceOptions:
    """``sequence`` as options: given, a method name with the route's settings, or the route's
    own ``eval.sequence``."""
    if isinstance(sequence, SequenceOptions):
        return sequence
    options = sequence_options(cfg)
    if sequence is None:
        return options
    if sequence != "none" and sequence not in MATCHERS:
        raise ConfigError(f"sequence={sequence!r}: valid: none, {', '.join(sorted(MATCHERS))}")
    return dataclasses.replace(options, method=sequence)


def _num(v) -> float | None:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def _decode(chunk: Sequence, transform, skip_bad: bool) -> tuple[torch.Tensor | np.ndarray | None, list[bool]]:
    tensors, ok = [], []
    for image in chunk:
        try:
            tensors.append(transform(image))
            ok.append(True)
        except BadImageError:
            if not skip_bad:
                raise
            ok.append(False)
    # numpy for an exported model's preprocessing, torch for adapt.load's
    stack = np.stack if tensors and isinstance(tensors[0], np.ndarray) else torch.stack
    return (stack(tensors) if tensors else None), ok


def prefetch_batches(images: Sequence, transform, batch_size: int, skip_bad: bool) -> Iterator[tuple[torch.Tensor | np.ndarray | None, list[bool]]]:
    """(stacked decodable images or None, per-image decodable flags), a batch at a time,
    decoded and transformed in a background thread while the caller runs the network on the
    previous batch. An undecodable file raises its BadImageError unless ``skip_bad``.

    Images that fit in one batch (a robot's one frame at a time) are decoded in the caller's
    thread: there is no network run to overlap, and starting a thread costs milliseconds of
    latency on a loaded CPU."""
    if len(images) <= batch_size:
        yield _decode(images, transform, skip_bad)
        return
    ready: queue.Queue = queue.Queue(maxsize=PREFETCH)
    stop = threading.Event()
    done = object()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                ready.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for start in range(0, len(images), batch_size):
                if not put(_decode(images[start : start + batch_size], transform, skip_bad)):
                    return
            put(done)
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
            put(e)

    thread = threading.Thread(target=work, name="adapt-prefetch", daemon=True)
    thread.start()
    try:
        while (item := ready.get()) is not done:
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        thread.join()


def map_descriptors(index) -> np.ndarray:
    """(N, D) the map's descriptors, row i = map frame i: exact from a flat index; an
    approximate index gives back its reconstructions."""
    try:
        return index.reconstruct_n(0, index.ntotal)
    except RuntimeError:
        # IVF lists hold no row order until asked for one
        faiss.extract_index_ivf(index).make_direct_map()
        return index.reconstruct_n(0, index.ntotal)


def check_map_order(m, route: str) -> None:
    """A sequence runs along the map's frames: they must be the traversal's, in the order taken."""
    ids, t = m.frames["id"].to_numpy(), m.frames["t"].to_numpy(float)
    if np.any(np.diff(ids) <= 0) or np.any(np.diff(t[~np.isnan(t)]) < 0):
        raise DataError(
            f"map '{m.traversal}' of route '{route}' is not in frame order: sequence matching needs the traversal's "
            f"frames in the order they were taken; rebuild it with `adapt route map {route} --traversal {m.traversal}` "
            "or localise frame by frame (sequence='none', --single-frame)"
        )


class Localizer:
    """``Localizer("routes/campus").localize(["a.jpg", pil_image], top_k=5)``: per image, its
    top-k map frames as dicts {rank, id, frame, source, score, t, x, y} (``source`` the frame's
    name in the recording it was ingested from; source, t, x, y None where the map has none; t
    in seconds, or the frame's number in its recording where that had no clock: ``map.clock``),
    best first, each image alone.

    A robot's stream: ``step(image)`` localises its next frame along the route with the
    sequence matcher ``sequence`` (default: the route's ``eval.sequence``; "none" matches each
    frame alone), the score of each match being its sequence score and ``similarity`` its
    single-frame one; ``reset()`` starts a new stream (after the robot was moved).

    ``route`` is a route folder (``<root>/<name>``) or a RouteStore; ``version`` one of its
    model versions (default: the active one when the Localizer opens; it holds that version
    until ``close()`` so ``route prune`` leaves it); ``map`` the mapped traversal (default: the
    version's only map); ``model`` another descriptor backend or the path
    of an ``adapt export`` folder (see the module docstring); ``device``, ``precision`` and
    ``batch_size`` go to ``adapt.load``.

    ``threads``: torch's threads during each call, and an export's runtime threads (default:
    the route's ``runtime.localize_threads``, 1). torch's count is the process's: each call
    sets it and restores the caller's after, so a robot's other torch work keeps its own (a
    torch call from another Python thread during a call runs on ``threads`` too)."""

    def __init__(
        self,
        route: str | os.PathLike | RouteStore,
        *,
        map: str | None = None,
        version: str | None = None,
        model=None,
        device: str = "auto",
        precision: str | None = None,
        batch_size: int = 32,
        sequence: str | SequenceOptions | None = None,
        threads: int | None = None,
    ):
        store = route if isinstance(route, RouteStore) else RouteStore(Path(route).parent, Path(route).name)
        if map is not None:
            check_name(map, "--map")
        self.store = store.require()
        self.version = versions.get(store, version)
        self._hold = versions.hold(self.version) if self.version.dir.is_dir() else None
        try:
            self._open(model, map, device, precision, batch_size, sequence, threads)
        except BaseException:
            self.close()
            raise

    def _open(self, model, map, device, precision, batch_size, sequence, threads) -> None:
        store, v = self.store, self.version
        cfg = _route_config(v)
        self.threads = check_threads(cfg.runtime.localize_threads if threads is None else threads)
        self.model = open_backend(model, store, device=device, precision=precision, batch_size=batch_size, threads=self.threads, version=v)
        self.batch_size = batch_size
        self.map = load_map(store, map, self.model.checkpoint_sha1, None if v.legacy else v.name)
        # each map frame's fields as plain values, read once: a pandas row lookup per match
        # costs tens of microseconds, several per query
        f = self.map.frames
        sources = [s if isinstance(s, str) and s else None for s in f["source"].tolist()] if "source" in f else [None] * len(f)
        self._frames = list(
            zip(f["id"].astype(int).tolist(), f["frame"].astype(str).tolist(), sources, *([_num(v) for v in f[c].tolist()] for c in ("t", "x", "y")))
        )
        self.sequence = _sequence_options(cfg, sequence)
        self._descriptors: np.ndarray | None = None
        self._matcher = None
        # the map's calibrated thresholds by matching mode (adapt.routes.mapping.calibrate)
        calibration = self.map.info.get("calibration") or {}
        self.thresholds = {mode: point["threshold"] for mode, point in calibration.items() if isinstance(point, dict) and "threshold" in point}

    def close(self) -> None:
        """Let go of the version (``route prune`` may remove it once no Localizer holds it)."""
        versions.release(getattr(self, "_hold", None))
        self._hold = None

    def __enter__(self) -> Localizer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()

    def _confidence(self, mode: str, score: float) -> dict:
        """``confident`` and the ``threshold`` it was judged at, where the map was calibrated
        for ``mode``; nothing (never a guess) where it was not."""
        threshold = self.thresholds.get(mode)
        return {} if threshold is None else {"confident": bool(score >= threshold), "threshold": threshold}

    def reset(self) -> None:
        """Forget the stream: the next ``step`` is its first frame."""
        if self._matcher is not None:
            self._matcher.reset()

    def step(self, image, top_k: int = 5) -> list[dict]:
        """The top-k map frames of the stream's next frame ``image`` (a file, a PIL image, a
        uint8 array) along the route: dicts {rank, id, frame, source, score, similarity, t, x, y},
        best sequence score first."""
        if top_k < 1:
            raise ConfigError(f"--top-k: must be >= 1, got {top_k}")
        with torch_threads(self.threads):
            return self._step(image, top_k)

    def _step(self, image, top_k: int) -> list[dict]:
        if self._descriptors is None:
            if self.sequence.method != "none":
                check_map_order(self.map, self.store.name)
                self._matcher = build_matcher(self.sequence.method, self.map.index.ntotal, **dataclasses.asdict(self.sequence.settings))
            self._descriptors = map_descriptors(self.map.index)
        batch, _ = _decode([image], self.model.transform, skip_bad=False)
        # torch's product, on ``threads``: numpy's OpenBLAS would run on threads of its own
        query = np.ascontiguousarray(self.model.describe(batch)[0], dtype=np.float32)
        similarity = (torch.from_numpy(self._descriptors) @ torch.from_numpy(query)).numpy()
        scores = similarity if self._matcher is None else self._matcher.step(similarity.astype(np.float64))
        k = min(top_k, len(scores))
        best = np.argpartition(-scores, k - 1)[:k]
        best = best[np.argsort(-scores[best], kind="stable")]
        mode = "single-frame" if self._matcher is None else self.sequence.method
        matches = []
        for rank, i in enumerate(best.tolist(), start=1):
            fid, frame, source, t, x, y = self._frames[i]
            matches.append(
                {
                    "rank": rank,
                    "id": fid,
                    "frame": frame,
                    "source": source,
                    "score": float(scores[i]),
                    "similarity": float(similarity[i]),
                    **self._confidence(mode, float(scores[i])),
                    "t": t,
                    "x": x,
                    "y": y,
                }
            )
        return matches

    def localize(self, images, top_k: int = 5, *, skip_bad: bool = False) -> list[list[dict] | None]:
        """The matches of each of ``images`` (file paths, PIL images, uint8 arrays; one image
        or a list), in order; with ``skip_bad`` an undecodable file gets None instead of
        raising its one-line error."""
        if top_k < 1:
            raise ConfigError(f"--top-k: must be >= 1, got {top_k}")
        images = [images] if not isinstance(images, (list, tuple)) else list(images)
        k = min(top_k, self.map.index.ntotal)
        out: list[list[dict] | None] = []
        with torch_threads(self.threads):
            for batch, ok in prefetch_batches(images, self.model.transform, self.batch_size, skip_bad):
                if batch is None:
                    out.extend(None for _ in ok)
                    continue
                scores, ids = search(self.map.index, self.model.describe(batch), k)
                rows = iter(zip(scores, ids))
                out.extend(self._matches(*next(rows)) if good else None for good in ok)
        return out

    def _matches(self, scores: np.ndarray, ids: np.ndarray) -> list[dict]:
        matches = []
        # an approximate index pads with id -1 when its probed lists hold fewer than k frames
        for rank, (score, i) in enumerate(((s, i) for s, i in zip(scores, ids) if i >= 0), start=1):
            fid, frame, source, t, x, y = self._frames[int(i)]
            matches.append(
                {
                    "rank": rank,
                    "id": fid,
                    "frame": frame,
                    "source": source,
                    "score": float(score),
                    **self._confidence("single-frame", float(score)),
                    "t": t,
                    "x": x,
                    "y": y,
                }
            )
        return matches
