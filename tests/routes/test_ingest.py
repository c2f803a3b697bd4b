"""``adapt route ingest``: traversal layout, no-op re-ingest, sampling, and bad recordings."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from adapt.cli import main
from adapt.data.formats.route import frame_sources
from adapt.errors import ConfigError, DataError
from adapt.routes.ingest import ingest
from adapt.routes.sampling import Sampling
from adapt.routes.store import RouteStore
from tests.routes.conftest import FRAMES, T0, frames_of, latlon, write_mcap, write_video


def _staging_empty(store: RouteStore) -> bool:
    staging = store.dir / ".staging"
    return not staging.exists() or not any(staging.iterdir())


def test_ingest_three_kinds(tmp_path, recordings):
    store = RouteStore(tmp_path / "routes", "demo")
    done = ingest(store, [recordings["video"], recordings["mcap"], recordings["ros1"]])
    assert done == [("drive", True), ("drive_ros2", True), ("drive_ros1", True)]
    assert store.traversal_names() == ["drive", "drive_ros2", "drive_ros1"]
    video, bag2, bag1 = (store.meta(n) for n in store.traversal_names())
    assert video["positions"] is None and video["frame_rate_hz"] == 2.0 and video["kind"] == "video"
    assert (store.traversals_dir / "drive" / "timestamps.csv").is_file()
    assert bag2["topic"] == "/camera/image/compressed" and bag2["positions"]["kind"] == "gps"
    assert bag1["positions"]["frame"] == bag2["positions"]["frame"] == f"utm:{bag2['positions']['utm_zone']}"
    assert bag2["time_range"] == [T0, T0 + (FRAMES - 1) / 2.0] and bag2["sampling"] == {"mode": "all"}
    poses = pd.read_csv(store.traversals_dir / "drive_ros2" / "poses.csv")
    steps = np.linalg.norm(np.diff(poses[["x", "y"]].to_numpy(), axis=0), axis=1)
    assert len(poses) == FRAMES and 0.8 < np.median(steps) < 1.2  # the synth camera moves 1 m per frame
    assert len(list((store.traversals_dir / "drive_ros1" / "frames").glob("*.jpg"))) == FRAMES
    # the same recordings, sampled the same way: nothing to do
    assert ingest(store, [recordings["mcap"], recordings["video"]]) == [("drive_ros2", False), ("drive", False)]
    # another sampling of one recording is another traversal
    assert ingest(store, [recordings["ros1"]], sampling=Sampling(fps=1.0)) == [("drive_ros1-2", True)]
    assert store.meta("drive_ros1-2")["frames"] == FRAMES // 2
    assert ingest(store, [recordings["mcap"]], sampling=Sampling(every_metres=4.0), name="sparse") == [("sparse", True)]
    assert 8 <= store.meta("sparse")["frames"] <= 11
    assert _staging_empty(store)


def test_option_errors(tmp_path, recordings):
    store = RouteStore(tmp_path, "r")
    with pytest.raises(ConfigError, match="--every-metres needs positions"):
        ingest(store, [recordings["video"]], sampling=Sampling(every_metres=2.0))
    with pytest.raises(ConfigError, match=r"--topic /camera: .* has no such topic; topics: /camera/image/compressed \(sensor_msgs/CompressedImage\), /gps"):
        ingest(store, [recordings["mcap"]], topic="/camera")
    with pytest.raises(ConfigError, match="/gps: sensor_msgs/NavSatFix is not an image topic"):
        ingest(store, [recordings["mcap"]], topic="/gps")
    with pytest.raises(ConfigError, match="--name names one traversal"):
        ingest(store, [recordings["mcap"], recordings["video"]], name="x")
    assert store.traversal_names() == [] and _staging_empty(store)


def test_bag_without_image_topic_lists_topics(tmp_path, world):
    bag = write_mcap(tmp_path / "gps_only.mcap", None, latlon(world / "day"))
    with pytest.raises(DataError, match=r"has no image topic .*; topics: /gps \(sensor_msgs/NavSatFix\), /status \(std_msgs/String\)"):
        ingest(RouteStore(tmp_path, "r"), [bag])


def test_unreadable_and_truncated_videos(tmp_path, world):
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video" * 100)
    store = RouteStore(tmp_path / "routes", "r")
    with pytest.raises(DataError, match="cannot read video .*junk.mp4"):
        ingest(store, [junk])
    mp4 = write_video(tmp_path / "cut.mp4", frames_of(world / "day"))
    mp4.write_bytes(mp4.read_bytes()[: mp4.stat().st_size // 2])  # mp4 keeps its index at the end
    with pytest.raises(DataError, match="cannot read video .*cut.mp4"):
        ingest(store, [mp4])
    mkv = write_video(tmp_path / "cut.mkv", frames_of(world / "day"))
    mkv.write_bytes(mkv.read_bytes()[: mkv.stat().st_size // 2])  # mkv plays up to the break
    [(name, _)] = ingest(store, [mkv])
    meta = store.meta(name)
    assert 0 < meta["frames"] < FRAMES and meta["skipped"]["missing_frames"] == FRAMES - meta["frames"]


def test_corrupt_frames_are_skipped_and_counted(tmp_path, world):
    jpegs = [f.read_bytes() for f in sorted((world / "day_offset" / "frames").glob("*.jpg"))]
    jpegs[5], jpegs[6] = b"garbage", jpegs[6][:40]
    bag = write_mcap(tmp_path / "bad.mcap", jpegs, latlon(world / "day_offset"))
    store = RouteStore(tmp_path / "routes", "r")
    [(name, _)] = ingest(store, [bag])
    assert store.meta(name)["frames"] == FRAMES - 2 and store.meta(name)["skipped"] == {"corrupt_frames": 2}


def test_mixed_image_sizes_fail_without_a_partial_traversal(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(4):
        Image.new("RGB", (32, 32) if i < 3 else (48, 32)).save(folder / f"{i:03d}.png")
    store = RouteStore(tmp_path / "routes", "r")
    with pytest.raises(DataError, match=r"is 48x32, earlier ones are 32x32"):
        ingest(store, [folder])
    assert store.traversal_names() == [] and _staging_empty(store)


def test_cli_errors_are_one_line_with_exit_2(tmp_path, recordings, capsys):
    root = str(tmp_path / "routes")
    assert main(["route", "ingest", str(recordings["mcap"]), "--route", "r", "--root", root, "--topic", "/nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("adapt: error: --topic /nope:")
    assert main(["route", "ingest", str(tmp_path / "missing.bag"), "--route", "r", "--root", root]) == 2
    assert "source not found" in capsys.readouterr().err
    assert main(["route", "map", "r", "--traversal", "x", "--root", root]) == 2
    assert "no route 'r'" in capsys.readouterr().err
    assert main(["route", "ingest", str(recordings["ros1"]), "--route", "r", "--root", root, "--fps", "1"]) == 0
    assert "drive_ros1: 20 frames, positions" in capsys.readouterr().out
    meta = json.loads((tmp_path / "routes" / "r" / "traversals" / "drive_ros1" / "meta.json").read_text())
    assert meta["sampling"] == {"mode": "fps", "fps": 1.0} and meta["source"] == str(recordings["ros1"].resolve())


def test_each_frame_keeps_its_name_in_the_recording(tmp_path, recordings):
    """Ingest renames frames in order; the table beside them keeps each one's source name: the
    file of a folder (a comma in it quoted), the recording and frame number of a video or a bag."""
    folder = tmp_path / "shots"
    folder.mkdir()
    for name in ("shot, 10.png", "shot, 2.png", "shot, 3.png"):  # natural order: 2, 3, 10
        Image.new("RGB", (8, 8)).save(folder / name)
    store = RouteStore(tmp_path / "routes", "r")
    ingest(store, [folder])
    ingest(store, [recordings["video"]], sampling=Sampling(fps=1.0))
    ingest(store, [recordings["mcap"]])
    assert frame_sources(store.traversal_dir("shots")) == {"000000.jpg": "shot, 2.png", "000001.jpg": "shot, 3.png", "000002.jpg": "shot, 10.png"}
    table = pd.read_csv(store.traversal_dir("shots") / "timestamps.csv")
    assert list(table.columns) == ["frame", "t", "source"] and table["t"].tolist() == [0.0, 1.0, 2.0]
    # 2 Hz sampled at 1 Hz: every other frame of the video, numbered as in the video
    video = frame_sources(store.traversal_dir("drive"))
    assert len(video) == FRAMES // 2 and video["000000.jpg"] == "drive.mp4#0" and video["000003.jpg"] == "drive.mp4#6"
    poses = pd.read_csv(store.traversal_dir("drive_ros2") / "poses.csv")
    assert list(poses.columns) == ["frame", "t", "x", "y", "source"] and poses["source"].tolist() == [f"drive_ros2.mcap#{i}" for i in range(FRAMES)]
    old = tmp_path / "old"  # a traversal ingested before sources were kept
    old.mkdir()
    (old / "timestamps.csv").write_text("frame,t\n000000.jpg,0.0\n")
    assert frame_sources(old) == {}


def _folder(path, n: int = 6, size=(16, 16), shift: int = 0):
    path.mkdir(parents=True)
    for i in range(n):
        Image.new("RGB", size, ((i + shift) * 40 % 256, 0, 0)).save(path / f"frame_{i:04d}.png")
    return path


def test_a_copy_of_an_ingested_recording_is_not_ingested_again(tmp_path, capsys):
    store = RouteStore(tmp_path / "routes", "r")
    original = _folder(tmp_path / "monday")
    copy = tmp_path / "copied" / "monday_again"
    copy.parent.mkdir()
    import shutil

    shutil.copytree(original, copy)
    assert ingest(store, [original]) == [("monday", True)]
    assert ingest(store, [copy]) == [("monday", False)]  # another path and mtime: the same frames
    assert "monday_again: the same frames as traversal 'monday' (a copy of that recording): not ingested again" in capsys.readouterr().out
    assert store.traversal_names() == ["monday"] and _staging_empty(store)
    assert ingest(store, [_folder(tmp_path / "tuesday", shift=1)]) == [("tuesday", True)]


def test_an_empty_recording_is_refused_in_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no frames")
    assert main(["route", "ingest", str(tmp_path / "empty"), "--route", "r", "--root", str(tmp_path / "routes")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("adapt: error: ") and "empty" in err[0]
    assert RouteStore(tmp_path / "routes", "r").traversal_names() == []


def test_another_image_size_is_ingested_with_a_warning_naming_both(tmp_path, caplog):
    store = RouteStore(tmp_path / "routes", "r")
    ingest(store, [_folder(tmp_path / "narrow")])
    with caplog.at_level("WARNING"):
        assert ingest(store, [_folder(tmp_path / "wide", size=(24, 16))]) == [("wide", True)]
    lines = [r.getMessage() for r in caplog.records if "another camera or field of view" in r.getMessage()]
    assert len(lines) == 1 and lines[0].startswith(
        "traversal 'wide' is 24x16 with an unknown field of view, 'narrow' is 16x16 with an unknown field of view: another camera or field of view"
    )


def _jpeg_folder(path, f35: int | None, n: int = 4, size=(16, 16), shift: int = 0):
    """JPEG frames, the first carrying EXIF FocalLengthIn35mmFilm = ``f35`` (None: no EXIF)."""
    path.mkdir(parents=True)
    for i in range(n):
        exif = Image.Exif()
        if f35 is not None and i == 0:
            exif.get_ifd(0x8769)[0xA405] = f35
        Image.new("RGB", size, ((i + shift) * 40 % 256, 0, 0)).save(path / f"frame_{i:04d}.jpg", exif=exif)
    return path


def _camera_lines(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if "another camera or field of view" in r.getMessage()]


def test_field_of_view_from_exif_is_recorded_and_compared(tmp_path, caplog):
    wide = round(math.degrees(2 * math.atan(36 / (2 * 28))), 1)  # 28 mm equivalent
    tele = round(math.degrees(2 * math.atan(36 / (2 * 50))), 1)
    store = RouteStore(tmp_path / "routes", "r")
    with caplog.at_level("WARNING"):
        assert ingest(store, [_jpeg_folder(tmp_path / "first", 28)]) == [("first", True)]
        assert ingest(store, [_jpeg_folder(tmp_path / "again", 28, shift=1)]) == [("again", True)]
    assert store.meta("first")["hfov_deg"] == wide == 65.5 and store.meta("again")["hfov_deg"] == wide
    assert _camera_lines(caplog) == []  # the same camera
    with caplog.at_level("WARNING"):
        assert ingest(store, [_jpeg_folder(tmp_path / "zoomed", 50, shift=2)]) == [("zoomed", True)]
    assert store.meta("zoomed")["hfov_deg"] == tele and store.meta("zoomed")["image_size"] == [16, 16]
    lines = _camera_lines(caplog)
    assert len(lines) == 1 and lines[0].startswith(
        f"traversal 'zoomed' is 16x16 with a {tele:.1f}° field of view, 'first' is 16x16 with a {wide:.1f}° field of view: another camera or field of view"
    )


def test_unknown_field_of_view_does_not_warn_and_an_old_meta_reads_as_unknown(tmp_path, caplog):
    store = RouteStore(tmp_path / "routes", "r")
    ingest(store, [_jpeg_folder(tmp_path / "plain", None)])
    assert store.meta("plain")["hfov_deg"] is None
    with caplog.at_level("WARNING"):
        ingest(store, [_jpeg_folder(tmp_path / "zoomed", 50, shift=1)])  # one known, one not: no comparison
    assert store.meta("zoomed")["hfov_deg"] == round(math.degrees(2 * math.atan(36 / 100)), 1) and _camera_lines(caplog) == []
    old = RouteStore(tmp_path / "routes", "old")
    ingest(old, [_jpeg_folder(tmp_path / "old_first", 28, shift=2)])
    meta_path = old.traversals_dir / "old_first" / "meta.json"
    meta = json.loads(meta_path.read_text())
    del meta["hfov_deg"]  # ingested before fields of view were recorded
    meta_path.write_text(json.dumps(meta))
    with caplog.at_level("WARNING"):
        ingest(old, [_jpeg_folder(tmp_path / "old_second", 50, shift=3)])
        ingest(old, [_jpeg_folder(tmp_path / "old_wide", 50, size=(24, 16), shift=4)])
    tele = round(math.degrees(2 * math.atan(36 / 100)), 1)
    assert _camera_lines(caplog) == [
        f"traversal 'old_wide' is 24x16 with a {tele:.1f}° field of view, 'old_first' is 16x16 with an unknown field of view: another camera or field of view "
        "(both are resized and centre-cropped to data.image_size, so the same place looks different); check that it is the route's camera"
    ]


def test_bag_field_of_view_is_recorded(tmp_path, world):
    jpegs = [f.read_bytes() for f in sorted((world / "day" / "frames").glob("*.jpg"))[:3]]
    bag = write_mcap(tmp_path / "cal.mcap", jpegs, None, camera_info=("/camera/camera_info", 32, 20.0))
    store = RouteStore(tmp_path / "routes", "r")
    ingest(store, [bag])
    assert store.meta("cal")["hfov_deg"] == round(math.degrees(2 * math.atan(32 / 40)), 1)
