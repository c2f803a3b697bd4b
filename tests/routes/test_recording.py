"""``adapt route localize --rerun``: the recording read back with rerun's chunk API."""

import io

import numpy as np
from PIL import Image

from adapt.routes.recording import record_localization, seconds_from_start
from tests.conftest import place_image, write_image
from tests.recipes.inspect.test_inspect import blueprint_value, column, read, timed

EPOCH = 1_700_000_000.0  # bag timestamps are seconds since 1970


def test_seconds_from_start_many_inputs():
    assert seconds_from_start([EPOCH + 3, EPOCH, EPOCH + 1.5]) == [3.0, 0.0, 1.5]
    assert seconds_from_start([None, 4.0, 6.0]) == [None, 0.0, 2.0]
    assert seconds_from_start([None, None]) == [None, None]
    assert seconds_from_start([]) == []


def _result(n_queries: int, stamps, with_xy: bool) -> dict:
    queries = []
    for q in range(n_queries):
        matches = [{"rank": r + 1, "id": q + r, "frame": f"{q + r:06d}.jpg", "score": 0.9 - 0.1 * r, "t": EPOCH + 100 + q + r,
                    "x": float(q + r) if with_xy else None, "y": 0.0 if with_xy else None} for r in range(2)]
        queries.append({"query": f"q{q}.jpg", "t": stamps[q], "position": None, "matches": matches})
    return {"route": "campus", "map": "monday", "checkpoint_sha1": "0" * 40, "queries": queries, "unreadable": []}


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
    assert "| 1 | 000000.jpg | 0.9000 | 0.00 |" in table and "t in map (s)" in table and "1700000" not in table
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
