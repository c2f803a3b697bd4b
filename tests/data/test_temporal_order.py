"""Every reader returns frames in temporal order and says how it decided it; never by position."""

import datetime

import numpy as np
import pytest

from adapt.commands.build import build_route
from adapt.config import load_config
from adapt.errors import DataError
from tests.conftest import place_image, write_image
from tests.data.layouts import l_route, utm_name, write_gardens_point, write_generic, write_robotcar, write_utm, write_vprbench


def route_of(fmt, root):
    return build_route(load_config(None, [f"data.format={fmt}", f"data.root={root}"]).data)


def frame_index(t):
    """Where each frame of ``t`` lies along ``l_route`` (the tests wrote frame i at point i)."""
    route = l_route(len(t), offset=float(t.positions[0, 1] - l_route(len(t))[0, 1]))
    return [int(np.argmin(np.hypot(*(route - p).T))) for p in t.positions]


def test_l_route_is_out_of_order_by_easting():
    by_east = np.argsort(l_route()[:, 0], kind="stable").tolist()
    assert by_east != list(range(30)) and by_east != list(range(30))[::-1]


@pytest.mark.parametrize("timestamps", [True, False], ids=["timestamp", "frame-number"])
def test_utm_frames_in_temporal_order(tmp_path, timestamps):
    route = route_of("utm", write_utm(tmp_path, timestamps))
    for name in ("database", "queries"):
        t = route.traversal(name)
        assert frame_index(t) == list(range(30))
        assert t.order == ("timestamp" if timestamps else "frame number") and t.clock == timestamps
    stamps = route.traversal("queries").timestamps
    if timestamps:
        assert np.diff(stamps) == pytest.approx([1 / 16] * 29, abs=1e-3)
    else:  # the frame number is the clock-free timestamp
        assert stamps.tolist() == list(range(30))


def write_st_lucia(root, pano=lambda seq, i: f"{seq}_{i:05d}", n=30, per_second=3):
    """St Lucia-like names: YYYYMMDD_hhmmss timestamps, ``per_second`` frames in each second
    (from 08:44:58, so the minute rolls over), the frame number in pano_id."""
    start = datetime.datetime(2009, 9, 9, 8, 44, 58)
    for folder, seq, offset in (("database", "100909_0845", 0.0), ("queries", "180809_1545", 3.0)):
        for i, (e, nn) in enumerate(l_route(n, offset=offset)):
            stamp = (start + datetime.timedelta(seconds=i // per_second)).strftime("%Y%m%d_%H%M%S")
            write_image(root / folder / utm_name(e, nn, pano=pano(seq, i), stamp=stamp), place_image(i, size=(16, 16)))
    return root


def test_st_lucia_timestamps_are_seconds_and_ties_follow_the_frame_number(tmp_path):
    route = route_of("utm", write_st_lucia(tmp_path))
    for name in ("database", "queries"):
        t = route.traversal(name)
        # within a second the file names sort by easting, which runs against time on l_route's first leg
        assert frame_index(t) == list(range(30))
        assert t.order == "timestamp" and t.clock
        want = [(datetime.timedelta(seconds=i // 3)).total_seconds() for i in range(30)]
        assert (t.timestamps - t.timestamps[0]).tolist() == want  # 08:44:59 -> 08:45:00 is 1 s, not 41
        assert t.timestamps[0] == datetime.datetime(2009, 9, 9, 8, 44, 58, tzinfo=datetime.UTC).timestamp()


def test_st_lucia_ties_without_frame_numbers_fail(tmp_path):
    write_st_lucia(tmp_path, pano=lambda seq, i: f"pano{i}x")
    with pytest.raises(DataError) as err:
        route_of("utm", tmp_path)
    msg = str(err.value)
    assert "\n" not in msg and str(tmp_path / "database") in msg
    assert "30 frames share their timestamp with another" in msg and "30 of them have no frame number in pano_id" in msg
    # distinct timestamps need no frame number
    for f in (tmp_path / "database").iterdir():
        f.unlink()
    for f in (tmp_path / "queries").iterdir():
        f.unlink()
    write_st_lucia(tmp_path, pano=lambda seq, i: f"pano{i}x", per_second=1)
    assert frame_index(route_of("utm", tmp_path).traversal("database")) == list(range(30))


def test_utm_without_timestamp_or_frame_number_fails(tmp_path):
    for i, (e, n) in enumerate(l_route(6)):
        write_image(tmp_path / "database" / utm_name(e, n, pano=f"pano{i}x"), place_image(i, size=(16, 16)))
        write_image(tmp_path / "queries" / utm_name(e, n, pano=f"{i:05d}"), place_image(i, size=(16, 16)))
    with pytest.raises(DataError) as err:
        route_of("utm", tmp_path)
    msg = str(err.value)
    assert "\n" not in msg and str(tmp_path / "database") in msg
    assert "no timestamp (field 13)" in msg and "frame number in pano_id" in msg and "UTM easting" in msg


def test_utm_frames_of_two_sequences_fail(tmp_path):
    write_utm(tmp_path, timestamps=False, n=6)
    e, n = l_route(6)[0]
    write_image(tmp_path / "database" / utm_name(e + 1, n, pano="999999_0000_00003"), place_image(0, size=(16, 16)))
    with pytest.raises(DataError, match="from 2 sequences"):
        route_of("utm", tmp_path)


@pytest.mark.parametrize("layout", ["gallery", "images/test/gallery"])
def test_utm_gallery_is_the_database(tmp_path, layout):
    write_utm(tmp_path, timestamps=False, n=6, database=layout)
    if layout.startswith("images"):
        (tmp_path / "queries").rename(tmp_path / "images" / "test" / "queries")
    route = route_of("utm", tmp_path)
    assert len(route.traversal("database")) == 6
    assert route.traversal("database").frames[0].parent == tmp_path / layout


@pytest.mark.parametrize(
    "fmt, write, order, clock",
    [
        ("generic", write_generic, "poses.csv", True),
        ("gardens_point", write_gardens_point, "natural sort", False),
        ("vprbench", write_vprbench, "natural sort", False),
        ("robotcar", write_robotcar, "timestamp", True),
    ],
)
def test_every_reader_records_its_order(tmp_path, fmt, write, order, clock):
    route = route_of(fmt, write(tmp_path))
    for t in route.traversals.values():
        assert t.order == order and t.clock == clock
        assert np.all(np.diff(t.timestamps) > 0)
        assert t.subset(np.arange(3, 9)).order == order
    if fmt == "robotcar":
        assert all(frame_index(t) == list(range(30)) for t in route.traversals.values())
