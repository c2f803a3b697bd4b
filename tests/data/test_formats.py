"""Each reader on a small fixture in its real on-disk layout, and each bad input's error."""

import numpy as np
import pytest

from adapt.commands.build import build_route, select_traversals
from adapt.config import load_config
from adapt.data.correspondence import GroundTruth, IndexWindow, Radius
from adapt.data.formats import FORMATS
from adapt.errors import ConfigError, DataError
from tests.conftest import place_image, write_generic_traversal, write_image


def route_of(fmt, root, **over):
    args = [f"data.format={fmt}", f"data.root={root}"] + [f"data.{k}={v}" for k, v in over.items()]
    return build_route(load_config(None, args).data)


def test_generic_reader_with_poses(generic_route):
    route = route_of("generic", generic_route)
    assert set(route.traversals) == {"day", "day_offset", "night"}
    assert isinstance(route.correspondence, Radius)
    night = route.traversal("night")
    assert len(night) == 30 and night.condition == "night"
    assert night.positions.shape == (30, 2) and night.timestamps[1] == pytest.approx(0.1)
    # 10 m spacing, 0.5 m lateral offset between passes, 25 m default radius -> +-2 frames
    pos = route.positives(route.traversal("day_offset"), route.traversal("day"))
    assert pos[10].tolist() == [8, 9, 10, 11, 12] and pos[0].tolist() == [0, 1, 2]


def test_generic_poses_out_of_time_order_are_refused(tmp_path):
    for seed, name in enumerate(["a", "b"]):
        write_generic_traversal(tmp_path / name, 4, seed)
    rows = [f"{i:06d}.jpg,{t},{10 * i},0" for i, t in enumerate([2, 0, 3, 1])]
    (tmp_path / "b" / "poses.csv").write_text("frame,t,x,y\n" + "\n".join(rows) + "\n")
    with pytest.raises(DataError) as err:
        route_of("generic", tmp_path)
    msg = str(err.value)
    assert "\n" not in msg and str(tmp_path / "b" / "poses.csv") in msg
    assert "t goes backwards at row 2 (frame '000001.jpg': t=0 after t=2; 2 such rows)" in msg
    # equal times keep their row order: a clock coarser than the frame rate is no broken export
    rows = [f"{i:06d}.jpg,{t},{10 * i},0" for i, t in enumerate([0, 0, 1, 1])]
    (tmp_path / "b" / "poses.csv").write_text("frame,t,x,y\n" + "\n".join(rows) + "\n")
    b = route_of("generic", tmp_path).traversal("b")
    assert [f.name for f in b.frames] == [f"{i:06d}.jpg" for i in range(4)] and b.timestamps.tolist() == [0, 0, 1, 1]


def test_generic_reader_without_poses_falls_back_to_index(tmp_path):
    for seed, name in enumerate(["a", "b"]):
        write_generic_traversal(tmp_path / name, 8, seed, poses=False)
    route = route_of("generic", tmp_path, window=1)
    assert isinstance(route.correspondence, IndexWindow)
    assert route.positives(route.traversal("b"), route.traversal("a"))[3].tolist() == [2, 3, 4]


def test_gardens_point_layout(tmp_path):
    for name in ("day_left", "night_right"):
        for i in range(12):
            write_image(tmp_path / name / f"Image{i:03d}.jpg", place_image(i))
    route = route_of("gardens_point", tmp_path, window=2)
    night = route.traversal("night_right")
    assert night.condition == "night" and night.frames[10].name == "Image010.jpg"
    assert route.positives(night, route.traversal("day_left"))[0].tolist() == [0, 1, 2]
    with pytest.raises(DataError, match="no traversal 'day_right'; available: day_left, night_right"):
        route.traversal("day_right")


def test_gardens_point_lengths_must_agree(tmp_path):
    for name, n in (("day_left", 10), ("day_right", 9)):
        for i in range(n):
            write_image(tmp_path / name / f"Image{i:03d}.jpg", place_image(i))
    with pytest.raises(DataError, match="equal length, got day_left 10, day_right 9"):
        route_of("gardens_point", tmp_path)


def write_vprbench(root, n_ref=10, n_query=10, gt_rows=None):
    for i in range(n_ref):
        write_image(root / "ref" / f"{i:07d}.jpg", place_image(i))
    for i in range(n_query):
        write_image(root / "query" / f"{i:07d}.jpg", place_image(i, seed=1))
    rows = gt_rows or [[q, [d for d in range(q - 2, q + 3) if d >= 0]] for q in range(n_query)]
    gt = np.empty((len(rows), 2), dtype=object)
    for i, r in enumerate(rows):
        gt[i] = r
    np.save(root / "ground_truth_new.npy", gt, allow_pickle=True)


def test_vprbench_layout_clips_past_the_end(tmp_path, caplog):
    write_vprbench(tmp_path)  # the last rows point at 10 and 11, past a 10-frame database
    route = route_of("vprbench", tmp_path)
    assert isinstance(route.correspondence, GroundTruth)
    pos = route.positives(route.traversal("query"), route.traversal("ref"))
    assert pos[9].tolist() == [7, 8, 9] and pos[0].tolist() == [0, 1, 2]
    assert "dropped 3 database indices past the end" in caplog.text


def test_vprbench_gt_for_another_dataset_is_an_error(tmp_path):
    write_vprbench(tmp_path, gt_rows=[[q, [q + 50]] for q in range(10)])
    with pytest.raises(DataError, match="10 of 10 database indices point past the database"):
        route_of("vprbench", tmp_path)


def test_vprbench_gt_query_outside(tmp_path):
    write_vprbench(tmp_path, gt_rows=[[12, [1]]])
    with pytest.raises(DataError, match="query index 12 outside the query traversal"):
        route_of("vprbench", tmp_path)


def test_vprbench_split_positives_use_original_ids(tmp_path):
    write_vprbench(tmp_path, n_ref=20, n_query=20)
    cfg = load_config(None, [f"data.root={tmp_path}", "data.format=vprbench", "data.database=ref", "data.queries=query", "data.window=2"])
    route = build_route(cfg.data)
    db, (q,) = select_traversals(route, cfg.data, "test")
    assert q.ids[0] == db.ids[0] == 18
    assert route.positives(q, db)[0].tolist() == [0, 1]  # ids 18, 19 of the test block


def test_utm_layout(tmp_path):
    def name(e, n, stamp):
        return f"@{e:.2f}@{n:.2f}@56@J@-27.47@153.02@pano@0@0@0@0@0@{stamp}@@.jpg"

    for i in range(6):
        write_image(tmp_path / "database" / name(500000 + 10 * i, 6960000, 100 + i), place_image(i))
    for i, stamp in zip(range(3), (30, 10, 20)):  # out of timestamp order on disk
        write_image(tmp_path / "queries" / name(500000 + 10 * i + 3, 6960000, stamp), place_image(i, seed=1))
    route = route_of("utm", tmp_path, radius_m=25)
    q = route.traversal("queries")
    assert q.timestamps.tolist() == [10, 20, 30]
    assert q.positions[0].tolist() == [500013.0, 6960000.0]
    assert route.positives(q, route.traversal("database"))[0].tolist() == [0, 1, 2, 3]


def test_utm_bad_name(tmp_path):
    write_image(tmp_path / "database" / "plain.jpg", place_image(0))
    write_image(tmp_path / "queries" / "plain.jpg", place_image(0))
    with pytest.raises(DataError, match="plain.jpg: file name is not of the form @utm_east@utm_north"):
        route_of("utm", tmp_path)


def test_robotcar_layout_interpolates_positions(tmp_path):
    for trav, lat0 in (("2014-12-09", 51.7600), ("2014-12-16", 51.7601)):
        folder = tmp_path / trav
        stamps = [1_418_000_000_000_000 + i * 500_000 for i in range(6)]
        for i, s in enumerate(stamps):
            write_image(folder / "stereo" / "centre" / f"{s}.png", place_image(i))
        gps = ["timestamp,latitude,longitude"] + [f"{1_418_000_000_000_000 + j * 1_000_000},{lat0 + j * 1e-4:.7f},-1.2600" for j in range(4)]
        (folder / "gps").mkdir()
        (folder / "gps" / "ins.csv").write_text("\n".join(gps) + "\n")
    route = route_of("robotcar", tmp_path, radius_m=8)
    t = route.traversal("2014-12-09")
    steps = np.hypot(*np.diff(t.positions, axis=0).T)
    assert steps[:5] == pytest.approx([5.56] * 5, abs=0.05)  # 1e-4 deg lat per second, image every 0.5 s
    assert t.latlon[1, 0] == pytest.approx(51.76005)
    assert t.timestamps[1] - t.timestamps[0] == pytest.approx(0.5)
    pos = route.positives(route.traversal("2014-12-16"), t)
    assert pos[0].tolist() == [1, 2, 3]  # 11.1 m north of frame 0: 5.6, 0 and 5.6 m from frames 1..3


def test_robotcar_gps_without_coordinates(tmp_path):
    write_image(tmp_path / "run" / "1000.png", place_image(0))
    (tmp_path / "run" / "gps.csv").write_text("timestamp,speed\n1000,3\n")
    with pytest.raises(DataError, match="needs northing/easting or latitude/longitude"):
        route_of("robotcar", tmp_path)


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_missing_folder(tmp_path, fmt):
    with pytest.raises(DataError, match=f"data.root: folder not found: {tmp_path / 'absent'}"):
        route_of(fmt, tmp_path / "absent")


def test_empty_traversal(tmp_path):
    (tmp_path / "day_left").mkdir()
    with pytest.raises(DataError, match="traversal 'day_left' has no images"):
        route_of("gardens_point", tmp_path)
    (tmp_path / "x" / "frames").mkdir(parents=True)
    with pytest.raises(DataError, match="traversal 'x' has no images"):
        route_of("generic", tmp_path)


def test_unknown_format_lists_valid():
    with pytest.raises(ConfigError, match="data.format: unknown name 'kitti'; valid: gardens_point, generic, robotcar, route, utm, vprbench"):
        route_of("kitti", "/tmp")


def test_select_traversals_errors(generic_route):
    cfg = load_config(None, [f"data.root={generic_route}", "data.queries=dusk"])
    with pytest.raises(DataError, match="no traversal 'dusk'; available: day, day_offset, night"):
        select_traversals(build_route(cfg.data), cfg.data, "test")
    cfg = load_config(None, [f"data.root={generic_route}", "data.queries=day"])
    with pytest.raises(ConfigError, match="'day' is also data.database"):
        select_traversals(build_route(cfg.data), cfg.data, "test")
