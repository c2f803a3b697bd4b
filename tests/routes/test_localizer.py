"""adapt.Localizer: a route's model and map read once, query images decoded in a background
thread, and a route that still localises once moved away from the checkpoint it started from."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import faiss
import numpy as np
import pandas as pd
import pytest
import torch
from PIL import Image

import adapt
from adapt.commands.build import build_model, model_spec
from adapt.config import load_config, to_yaml
from adapt.config.schema import SequenceConfig
from adapt.errors import BadImageError, ConfigError, DataError
from adapt.models.portable import save_model
from adapt.routes.ingest import ingest
from adapt.routes.localize_files import localize
from adapt.routes.localizer import prefetch_batches
from adapt.routes.mapping import build_map, save_map
from adapt.routes.store import RouteStore
from tests.conftest import TINY_MODEL, place_image, write_image

REPO = Path(__file__).resolve().parents[2]
FRAMES = 12


def make_route(tmp_path: Path, legacy: bool = False, frame_name: str = "{:06d}.jpg") -> tuple[RouteStore, Path]:
    """A route of one 12-frame traversal (a folder of frames named ``frame_name``) whose model
    (GeM over a 2-block ViT started from a checkpoint file) is written as `adapt route adapt`
    writes it, and mapped."""
    rec = tmp_path / "rec"
    for i in range(FRAMES):
        write_image(rec / frame_name.format(i), place_image(i, size=(40, 56)))
    store = RouteStore(tmp_path / "routes", "campus")
    ingest(store, [rec])
    ckpt = tmp_path / "backbone.pth"
    torch.manual_seed(4)
    torch.save(build_model(load_config(None, TINY_MODEL))[0].backbone.vit.state_dict(), ckpt)
    cfg = load_config(None, [*TINY_MODEL, f"model.weights={ckpt}", "head.name=gem", "runtime.device=cpu"])
    model, source = build_model(cfg)
    store.model_dir.mkdir(parents=True)
    if legacy:
        torch.save(model.state_dict(), store.model_dir / "model.pt")
    else:
        save_model(store.model_dir / "model.pt", model, model_spec(cfg, source))
    (store.model_dir / "config.yaml").write_text(to_yaml(cfg))
    build_map(store, "rec")
    return store, ckpt


@pytest.fixture
def route(tmp_path) -> tuple[RouteStore, Path]:
    return make_route(tmp_path)


def test_localize_images_of_every_kind(route):
    store, _ = route
    loc = adapt.Localizer(store.dir)
    frames = sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))
    pil = Image.open(frames[7])
    found = loc.localize([frames[3], str(frames[5]), pil, np.asarray(pil.convert("RGB"))], top_k=4)
    assert [m[0]["id"] for m in found] == [3, 5, 7, 7]
    for matches in found:
        assert [m["rank"] for m in matches] == [1, 2, 3, 4]
        scores = [m["score"] for m in matches]
        assert scores == sorted(scores, reverse=True) and scores[0] == pytest.approx(1.0, abs=2e-3)
        assert all(m["x"] is None and m["t"] is not None for m in matches)  # a folder of frames: a clock, no positions
    assert len(loc.localize(frames[0], top_k=99)[0]) == FRAMES
    with pytest.raises(ConfigError, match="--top-k: must be >= 1"):
        loc.localize(frames[0], top_k=0)
    with pytest.raises(DataError, match="route 'campus' has no map of 'other'"):
        adapt.Localizer(store.dir, map="other")


def test_another_descriptor_backend_plugs_in(route):
    """What an exported network would give: a transform, batch descriptors and the sha1 of
    the model.pt it came from; a backend of another checkpoint is refused by the map."""
    store, _ = route
    inner = adapt.load(store.dir)
    calls = []

    class Backend:
        transform = inner.transform
        checkpoint_sha1 = inner.checkpoint_sha1

        def describe(self, batch):
            calls.append(tuple(batch.shape))
            return inner.describe(batch)

    frames = sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))
    found = adapt.Localizer(store.dir, model=Backend(), batch_size=4).localize(frames[:6], top_k=1)
    assert [m[0]["id"] for m in found] == list(range(6)) and calls == [(4, 3, 32, 32), (2, 3, 32, 32)]
    Backend.checkpoint_sha1 = "0" * 40
    with pytest.raises(DataError, match="map 'rec' of route 'campus' is stale"):
        adapt.Localizer(store.dir, model=Backend())


def test_unreadable_images_raise_or_are_skipped(route, tmp_path):
    store, _ = route
    loc = adapt.Localizer(store.dir, batch_size=2)
    good = sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"not a jpeg")
    with pytest.raises(BadImageError, match="broken.jpg"):
        loc.localize([good[0], bad])
    found = loc.localize([bad, good[1], bad, bad, good[2]], top_k=1, skip_bad=True)
    assert [None if m is None else m[0]["id"] for m in found] == [None, 1, None, None, 2]


def test_the_cli_reads_model_and_map_once_for_many_queries(route, monkeypatch):
    import adapt.models.portable
    import adapt.routes.localizer

    store, _ = route
    counts = {"rebuild": 0, "load_map": 0}

    def counted(name, fn):
        def wrapper(*a, **k):
            counts[name] += 1
            return fn(*a, **k)

        return wrapper

    monkeypatch.setattr(adapt.models.portable, "rebuild", counted("rebuild", adapt.models.portable.rebuild))
    monkeypatch.setattr(adapt.routes.localizer, "load_map", counted("load_map", adapt.routes.localizer.load_map))
    frames = sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))
    result = localize(store, frames, k=2)
    assert counts == {"rebuild": 1, "load_map": 1}
    assert [q["matches"][0]["id"] for q in result["queries"]] == list(range(FRAMES))


def test_prefetch_decodes_in_the_background_in_order():
    threads = set()

    def transform(i):
        threads.add(threading.current_thread().name)
        if i < 0:
            raise BadImageError(Path(f"bad{i}.jpg"), "broken")
        return torch.full((3, 2, 2), float(i))

    items = [0, 1, -1, 3, -2, -3, 6]
    got = list(prefetch_batches(items, transform, 3, skip_bad=True))
    assert [ok for _, ok in got] == [[True, True, False], [True, False, False], [True]]
    assert [b[:, 0, 0, 0].tolist() for b, _ in got] == [[0, 1], [3], [6]]
    assert threads == {"adapt-prefetch"}
    with pytest.raises(BadImageError, match="bad-1.jpg"):
        list(prefetch_batches(items, transform, 2, skip_bad=False))
    # a consumer that stops early leaves no decoding thread behind
    for _ in prefetch_batches(list(range(50)), transform, 1, skip_bad=False):
        break
    assert not any(t.name == "adapt-prefetch" for t in threading.enumerate())


def test_one_batch_is_decoded_in_the_callers_thread(route, monkeypatch):
    """A robot's frame at a time has no network run to overlap: no decoding thread is
    started for it, while a query of several batches still decodes in the background."""
    import adapt.routes.localizer

    started = []

    class Thread(threading.Thread):
        def start(self):
            started.append(self.name)
            super().start()

    monkeypatch.setattr(adapt.routes.localizer.threading, "Thread", Thread)
    store, _ = route
    loc = adapt.Localizer(store.dir, batch_size=4)
    frames = sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))
    decoded_in = []
    transform = loc.model.transform
    loc.model.transform = lambda image: (decoded_in.append(threading.current_thread().name), transform(image))[1]
    for n in (1, 3, 4):
        assert [m[0]["id"] for m in loc.localize(frames[:n], top_k=1)] == list(range(n))
    assert started == [] and set(decoded_in) == {threading.current_thread().name}
    decoded_in.clear()
    assert [m[0]["id"] for m in loc.localize(frames[:9], top_k=1)] == list(range(9))
    assert started == ["adapt-prefetch"] and set(decoded_in) == {"adapt-prefetch"}


def test_an_approximate_map_that_finds_fewer_than_k_frames(route):
    """IVF probes only some lists: FAISS pads the missing ranks with id -1, which must not
    come back as the map's last frame."""
    store, _ = route
    model = adapt.load(store.dir)
    frames = sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))
    desc = model.describe(frames)
    quantizer = faiss.IndexFlatIP(desc.shape[1])
    index = faiss.IndexIVFFlat(quantizer, desc.shape[1], 4, faiss.METRIC_INNER_PRODUCT)
    index.train(desc)
    index.add(desc)
    index.nprobe = 1
    table = pd.DataFrame(
        {
            "id": range(FRAMES),
            "frame": [f.name for f in frames],
            "t": np.arange(FRAMES) * 0.5,
            "x": np.arange(FRAMES, dtype=float),
            "y": np.full(FRAMES, np.nan),
        }
    )
    with store.writer():
        save_map(store, "ivf", index, table, {"checkpoint_sha1": model.checkpoint_sha1})
    loc = adapt.Localizer(store.dir, map="ivf", model=model)
    for q, matches in enumerate(loc.localize(frames, top_k=FRAMES)):
        assert 1 <= len(matches) < FRAMES and matches[0]["id"] == q
        assert [m["rank"] for m in matches] == list(range(1, len(matches) + 1))
        assert all(m["x"] == float(m["id"]) and m["t"] == m["id"] * 0.5 and m["y"] is None for m in matches)


@pytest.mark.parametrize("legacy", [False, True], ids=["model.pt", "old bare state dict + config.yaml"])
def test_a_moved_route_localises_without_its_starting_checkpoint(tmp_path, legacy):
    store, ckpt = make_route(tmp_path / "made", legacy=legacy)
    moved = tmp_path / "elsewhere" / "routes"
    shutil.copytree(store.dir, moved / "campus")
    shutil.rmtree(store.dir)
    ckpt.unlink()
    query = sorted((moved / "campus" / "traversals" / "rec" / "frames").glob("*.jpg"))[6]
    env = {
        **os.environ,
        "PYTHONPATH": str(REPO),
        "OMP_NUM_THREADS": "1",
        "HF_HUB_OFFLINE": "1",
        "HF_HOME": str(tmp_path / "empty-hf"),
        "ADAPT_CACHE": str(tmp_path / "empty-cache"),
        "TQDM_DISABLE": "1",
    }
    out = subprocess.run(
        [sys.executable, "-m", "adapt", "route", "localize", "campus", str(query), "--root", str(moved), "-k", "2"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "000006.jpg" in out.stdout.splitlines()[2]
    assert "RANDOMLY" not in out.stderr and "backbone.pth" not in out.stderr


def test_a_stream_along_the_route_equals_offline_matching_frame_by_frame(route):
    from adapt.evaluation.sequence import build_matcher

    store, _ = route
    frames = sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))
    loc = adapt.Localizer(store.dir, sequence="windowed")
    assert loc.sequence.method == "windowed" and loc.sequence.settings.length == 10
    stream = [loc.step(f, top_k=3) for f in frames]
    # offline: the same descriptors, their similarities to the map, the matcher over the whole stream
    model = adapt.load(store.dir)
    d = model.describe(frames)
    sims = (d @ d.T).astype(np.float64)
    scores = build_matcher("windowed", FRAMES, length=10).match(sims)
    for t, matches in enumerate(stream):
        assert [m["id"] for m in matches] == list(np.argsort(-scores[t], kind="stable")[:3])
        assert matches[0]["score"] == pytest.approx(scores[t].max(), abs=1e-5)
        assert matches[0]["similarity"] == pytest.approx(sims[t, matches[0]["id"]], abs=1e-5)
    # reset starts a new stream: the first frame again scores as a stream's first frame
    loc.reset()
    assert loc.step(frames[0], top_k=3) == stream[0]


def test_single_frame_stream_and_bad_sequence_settings(route):
    store, _ = route
    frames = sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))
    single = adapt.Localizer(store.dir, sequence="none")
    steps = [single.step(f, top_k=2) for f in frames[:4]]
    alone = single.localize(frames[:4], top_k=2)
    assert [[m["id"] for m in s] for s in steps] == [[m["id"] for m in a] for a in alone]
    assert all(m["score"] == m["similarity"] for s in steps for m in s)
    with pytest.raises(ConfigError, match="sequence='seqslam': valid: none, filter, windowed"):
        adapt.Localizer(store.dir, sequence="seqslam")


def test_a_map_out_of_frame_order_is_refused_for_sequences(route):
    store, _ = route
    loc = adapt.Localizer(store.dir, sequence="filter")
    loc.map.frames = loc.map.frames.iloc[::-1].reset_index(drop=True)
    with pytest.raises(DataError, match="map 'rec' of route 'campus' is not in frame order"):
        loc.step(sorted((store.traversal_dir("rec") / "frames").glob("*.jpg"))[0])


def test_route_localize_streams_a_recording_along_the_route_unless_told_not_to(route):
    store, _ = route
    folder = store.traversal_dir("rec") / "frames"
    along = localize(store, [folder], k=2)
    # the route's eval.sequence: the config's defaults, the filter
    default = SequenceConfig()
    assert along["matching"]["method"] == default.method == "filter" and along["matching"]["temperature"] == default.temperature
    assert [q["matches"][0]["id"] for q in along["queries"]] == list(range(FRAMES))
    assert all("similarity" in m for q in along["queries"] for m in q["matches"])
    assert localize(store, [folder], k=2, single_frame=True)["matching"] == {"method": "single-frame"}
    # an image on its own is matched alone
    assert localize(store, [sorted(folder.glob("*.jpg"))[3]], k=2)["matching"] == {"method": "single-frame"}
