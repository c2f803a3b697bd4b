"""``adapt route localize``: queries named by their source, map frames by their file and their
source name, in the table, the JSON and the recording; the map's t named for what it holds."""

from __future__ import annotations

import json
import re

import pytest

from adapt.cli import main
from adapt.routes.localize_files import format_table, localize, query_frames
from adapt.routes.sampling import Sampling
from tests.routes.conftest import FRAMES as VIDEO_FRAMES
from tests.routes.test_localizer import FRAMES, make_route


@pytest.fixture
def named(tmp_path):
    """The 12-frame route of test_localizer, ingested from a folder of IMG_0000.jpg ... (no
    timestamps in the names: the map's t is each frame's number in the folder)."""
    store, _ = make_route(tmp_path, frame_name="IMG_{:04d}.jpg")
    return store, tmp_path / "rec"


def test_a_folder_query_and_its_matches_keep_their_source_names(named, tmp_path, capsys):
    store, rec = named
    assert json.loads((store.maps_dir / "rec" / "map.json").read_text())["clock"] == "frame index"
    result = localize(store, [rec], k=2, single_frame=True)
    assert result["map_clock"] == "frame index"
    assert [q["query"] for q in result["queries"]] == [str(rec / f"IMG_{i:04d}.jpg") for i in range(FRAMES)]
    for i, q in enumerate(result["queries"]):
        best = q["matches"][0]
        assert (best["id"], best["frame"], best["source"], best["t"]) == (i, f"{i:06d}.jpg", f"IMG_{i:04d}.jpg", float(i))
    # along the route too: step() gives the same names
    along = localize(store, [rec], k=1)
    assert along["matching"]["method"] == "filter" and along["queries"][5]["matches"][0]["source"] == "IMG_0005.jpg"
    header, _, first = format_table(result).splitlines()[:3]
    assert header.split() == ["query", "rank", "map", "id", "map", "frame", "map", "source", "score", "frame", "no.", "in", "recording", "x", "(m)", "y", "(m)"]
    assert re.search(r"IMG_0000\.jpg\s+1\s+0\s+000000\.jpg\s+IMG_0000\.jpg\s+1\.0000\s+0\s*$", first)

    out = tmp_path / "loc.json"
    args = ["route", "localize", "campus", str(rec), "--root", str(store.root), "-k", "1", "--single-frame", "--threads", "2", "--json", str(out)]
    assert main(args) == 0
    assert "IMG_0007.jpg" in capsys.readouterr().out
    saved = json.loads(out.read_text())
    assert saved["queries"][7]["query"] == str(rec / "IMG_0007.jpg") and saved["queries"][7]["matches"][0]["source"] == "IMG_0007.jpg"
    assert main([*args[:-4], "--threads", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["adapt: error: threads: must be an integer >= 1, got 0"]


def test_the_maps_t_column_is_named_for_what_it_holds(named):
    store, rec = named
    # a map built before map.json said what its t holds takes its traversal's word
    info_file = store.maps_dir / "rec" / "map.json"
    info = json.loads(info_file.read_text())
    del info["clock"]
    info_file.write_text(json.dumps(info))
    result = localize(store, [rec / "IMG_0003.jpg"], k=1)
    assert result["map_clock"] == "frame index" and result["queries"][0]["query"] == str(rec / "IMG_0003.jpg")
    headers = {clock: format_table({**result, "map_clock": clock}).splitlines()[0] for clock in ("source", "frame index", None)}
    assert "t (s)" in headers["source"] and "frame no. in recording" in headers["frame index"]
    assert "t (s)" not in headers["frame index"] and re.search(r"score\s+t\s+x \(m\)", headers[None])


def test_video_queries_are_named_by_their_recording_and_frame_number(recordings, tmp_path):
    video = recordings["video"]
    items = query_frames([video], tmp_path, None, None, Sampling(fps=1.0))
    # 2 Hz sampled at 1 Hz: every other frame, numbered as in the video, at its time
    assert [q.label for q in items] == [f"{video}#{n}" for n in range(0, VIDEO_FRAMES, 2)]
    assert [q.t for q in items[:3]] == [0.0, 1.0, 2.0] and {q.stream for q in items} == {0}
