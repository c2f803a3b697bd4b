"""``adapt route localize --rerun``: the recording read back with rerun's chunk API."""

import io
from pathlib import Path
from types import SimpleNamespace

import faiss
import numpy as np
import pandas as pd
import pytest
from PIL import Image

from adapt.evaluation.evaluate import SequenceOptions
from adapt.evaluation.sequence import SequenceSettings
from adapt.routes.recording import record_localization, seconds_from_start
from tests.conftest import place_image, write_image
from tests.inspect.test_inspect import blueprint_value, blueprint_views, column, read, rows, style, timed

EPOCH = 1_700_000_000.0  # bag timestamps are seconds since 1970


def test_seconds_from_start_many_inputs():
    assert seconds_from_start([EPOCH + 3, EPOCH, EPOCH + 1.5]) == [3.0, 0.0, 1.5]
    assert seconds_from_start([None, 4.0, 6.0]) == [None, 0.0, 2.0]
    assert seconds_from_start([None, None]) == [None, None]
    assert seconds_from_start([]) == []


def _result(n_queries: int, stamps, with_xy: bool) -> dict:
    """A localize result: a map with a clock and positions (with_xy), or one numbered by frame without either."""
    queries = []
    for q in range(n_queries):
        matches = [
            {
                "rank": r + 1,
                "id": q + r,
                "frame": f"{q + r:06d}.jpg",
                "source": f"IMG_{q + r:04d}.jpg",
                "score": 0.9 - 0.1 * r,
                "t": EPOCH + 100 + q + r if with_xy else float(q + r),
                "x": float(q + r) if with_xy else None,
                "y": 0.0 if with_xy else None,
            }
            for r in range(2)
        ]
        queries.append({"query": f"q{q}.jpg", "t": stamps[q], "position": None, "matches": matches})
    return {
        "route": "campus",
        "map": "monday",
        "map_clock": "source" if with_xy else "frame index",
        "checkpoint_sha1": "0" * 40,
        "queries": queries,
        "unreadable": [],
    }


def _files(tmp_path, n: int):
    frames = tmp_path / "map" / "frames"
    for i in range(n + 2):
        write_image(frames / f"{i:06d}.jpg", place_image(i, size=(36, 64)))
    queries = [tmp_path / f"q{i}.jpg" for i in range(n)]
    for i, f in enumerate(queries):
        write_image(f, place_image(i, size=(36, 64), seed=1))
    return frames, queries


def test_localize_recording_has_a_clock_in_seconds_axes_and_native_photos(tmp_path):
    frames, queries = _files(tmp_path, 3)
    stamps = [EPOCH + 10.0, EPOCH + 12.5, EPOCH + 20.0]
    map_t = EPOCH + 100 + np.arange(5, dtype=float)
    xy = np.stack([np.arange(5.0), np.zeros(5)], 1)
    out = record_localization(tmp_path / "loc.rrd", _result(3, stamps, True), queries, frames, xy, (32, 32), map_t=map_t)
    chunks = read(out)
    # a duration timeline from the first query frame, not epoch stamps; the viewer opens on it
    clock = [t for t, _ in timed(chunks, "/query/image/border", "Boxes2D:labels", "time")]
    assert [t.total_seconds() for t in clock] == [0.0, 2.5, 10.0]
    assert blueprint_value(out, "TimePanelBlueprint:timeline") == [["time"]]
    assert column(chunks, "/query/image/border", "Boxes2D:labels")[1] == ["q1.jpg (+2.50 s)"]
    table = column(chunks, "/matches", "TextDocument:text")[0][0]
    assert "| 1 | 000000.jpg | IMG_0000.jpg | 0.9000 | 0.00 |" in table and "t in map (s)" in table and "1700000" not in table
    assert column(chunks, "/retrieved/0/image/border", "Boxes2D:labels")[0] == ["#1 000000.jpg (IMG_0000.jpg) 0.900"]
    # 64x36 frames keep their aspect (scaled so that they cover the 32x32 network input)
    blob = column(chunks, "/query/image", "EncodedImage:blob")[0][0]
    assert Image.open(io.BytesIO(bytes(blob))).size == (57, 32)
    assert column(chunks, "/route/axes/titles", "Points2D:labels")[0] == ["x (m)", "y (m)"]
    assert len(column(chunks, "/route/map", "Points2D:positions")[0]) == 5


def test_localize_recording_without_stamps_or_positions_stays_on_the_query_timeline(tmp_path):
    frames, queries = _files(tmp_path, 2)
    xy = np.full((4, 2), np.nan)
    out = record_localization(tmp_path / "loc.rrd", _result(2, [None, None], False), queries, frames, xy, (32, 32))
    chunks = read(out)
    assert blueprint_value(out, "TimePanelBlueprint:timeline") == [["query"]]
    batch = chunks["/query/image"][0].to_record_batch()
    assert "time" not in batch.schema.names
    assert not any(p.startswith("/route") for p in chunks)
    assert column(chunks, "/query/image/border", "Boxes2D:labels") == [["q0.jpg"], ["q1.jpg"]]
    # the map's t is each frame's number in its recording, and says so
    table = column(chunks, "/matches", "TextDocument:text")[1][0]
    assert "| source | score | frame no. in recording |" in table and "| 2 | 000002.jpg | IMG_0002.jpg | 0.8000 | 2 |" in table


class _Model:
    """A backend whose descriptor of a query file is set by the test (its name -> vector)."""

    checkpoint_sha1 = "0" * 40

    def __init__(self, descriptors: dict[str, np.ndarray]):
        self.descriptors = descriptors

    def transform(self, image):
        return self.descriptors[Path(image).name]

    def describe(self, batch):
        return np.asarray(batch, dtype=np.float32)


def _localizer(tmp_path, query_descriptors, calibration):
    """A Localizer's parts the recording reads: a map of 8 frames 30 m apart with one-hot
    descriptors, a windowed matcher over 3 frames at one map frame per query frame."""
    index = faiss.IndexFlatIP(8)
    index.add(np.eye(8, dtype=np.float32))
    frames = pd.DataFrame({"frame": [f"{j:06d}.jpg" for j in range(8)]})
    sequence = SequenceOptions("windowed", SequenceSettings(length=3, contrast=False))
    return SimpleNamespace(
        model=_Model(query_descriptors),
        batch_size=32,
        sequence=sequence,
        store=SimpleNamespace(model_dir=tmp_path / "model"),
        map=SimpleNamespace(index=index, frames=frames, info={"calibration": calibration}),
    )


def test_localize_recording_shows_matching_along_the_route_thresholds_and_verdicts(tmp_path):
    frames, queries = _files(tmp_path, 4)
    for j in range(8, 10):
        write_image(frames / f"{j:06d}.jpg", place_image(j, size=(36, 64)))
    path = [2, 3, 4, 5]
    eye = np.eye(8, dtype=np.float32)
    # the last frame looks more like map frame 0 than like its own: alone it is matched wrong
    descriptors = {f"q{t}.jpg": eye[j] for t, j in enumerate(path[:3])} | {"q3.jpg": 0.6 * eye[5] + 0.8 * eye[0]}
    calibration = {"single-frame": {"threshold": 0.9, "precision": 1.0, "recall": 0.5}, "windowed": {"threshold": 0.5, "precision": 1.0, "recall": 0.75}}
    localizer = _localizer(tmp_path, descriptors, calibration)
    result = _result(4, [None] * 4, True)
    result["matching"] = {"method": "windowed"}
    for t, q in enumerate(result["queries"]):
        q["position"] = (30.0 * path[t] + 3, 0.0)  # within the default 25 m of its own map frame only
        q["matches"][0]["confident"] = True
    xy = np.stack([30.0 * np.arange(8), np.zeros(8)], 1)
    out = record_localization(tmp_path / "loc.rrd", result, queries, frames, xy, (32, 32), localizer=localizer, streams=[0] * 4)
    chunks = read(out)
    assert column(chunks, "/similarity/matrix", "Image:format")[0][0]["height"] == 4
    assert rows(chunks, "/similarity/colorbar", static=True) == 1
    cells = [[j + 0.5, t + 0.5] for t, j in enumerate(path)]
    assert column(chunks, "/similarity/trajectory", "LineStrips2D:strips")[0] == [cells]
    drives = [s[0] for _, s in timed(chunks, "/similarity/drive", "LineStrips2D:strips")]
    assert drives == [cells[t::-1][:3] for t in range(4)]
    # the threshold lines are the map's calibration, named as such
    assert [v[0] for _, v in timed(chunks, "/scores/single_frame/threshold", "Scalars:scalars")] == [0.9] * 4
    assert [v[0] for _, v in timed(chunks, "/scores/sequence/threshold", "Scalars:scalars")] == [0.5] * 4
    assert style(chunks, "/scores/sequence/threshold", "SeriesLines:names") == ["threshold 0.5: calibrated with the map (100% precision, recall 0.75)"]
    assert [v[0] for _, v in timed(chunks, "/scores/single_frame/top1", "Scalars:scalars")] == pytest.approx([1, 1, 1, 0.8])
    # right or wrong by the query frame's position: alone the last frame is wrong, along the route right
    assert [v[0] for _, v in timed(chunks, "/scalars/correct/single_frame", "Scalars:scalars")] == [1.0, 1.0, 1.0, 0.0]
    assert [v[0] for _, v in timed(chunks, "/scalars/correct/sequence", "Scalars:scalars")] == [1.0] * 4
    last = timed(chunks, "/matches", "TextDocument:text")[-1][1][0]
    assert "- single-frame top-1: 000000.jpg (0.800), wrong" in last and "- windowed top-1: 000005.jpg" in last and "- top-1 confident: yes" in last
    shown = blueprint_views(out)
    assert shown["cosine similarity, windowed path"]["ViewBlueprint:space_origin"] == ["/similarity"]
    assert shown["windowed top-1 score"]["ViewBlueprint:space_origin"] == ["/scores/sequence"]


def test_localize_recording_without_positions_or_calibration_says_so(tmp_path):
    frames, queries = _files(tmp_path, 2)
    eye = np.eye(8, dtype=np.float32)
    localizer = _localizer(tmp_path, {"q0.jpg": eye[1], "q1.jpg": eye[2]}, None)
    result = _result(2, [None, None], False)
    result["matching"] = {"method": "single-frame"}
    out = record_localization(tmp_path / "loc.rrd", result, queries, frames, np.full((8, 2), np.nan), (32, 32), localizer=localizer, streams=[0, 0])
    chunks = read(out)
    # matched frame by frame: no trajectory, no threshold to draw, no verdict to give
    assert not any(p.startswith(("/similarity/trajectory", "/similarity/drive", "/scores/sequence", "/scalars/correct")) for p in chunks)
    assert "/scores/single_frame/threshold" not in chunks and rows(chunks, "/scores/single_frame/top1") == 2
    text = timed(chunks, "/matches", "TextDocument:text")[0][1][0]
    assert "- single-frame top-1: 000001.jpg (1.000), not known (no position)" in text and "- no calibrated single-frame threshold" in text
