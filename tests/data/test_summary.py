"""``adapt data show`` on files written in each reader's layout: order, steps, blocks, coverage."""

import numpy as np
import pytest

from adapt.cli import main
from adapt.commands.build import data_summary
from adapt.config import load_config
from adapt.errors import DataError
from tests.data.layouts import write_gardens_point, write_generic, write_robotcar, write_utm, write_vprbench

LAYOUTS = {
    # format, writer, database, query, order, time unit, median time step, median distance step
    "generic": ("generic", write_generic, "day", "night", "poses.csv", "s", 0.1, 10.0),
    "gardens_point": ("gardens_point", write_gardens_point, "day_left", "day_right", "natural sort", "frames", 1.0, None),
    "vprbench": ("vprbench", write_vprbench, "ref", "query", "natural sort", "frames", 1.0, None),
    "utm_timestamp": ("utm", lambda r: write_utm(r, True), "database", "queries", "timestamp", "s", 1 / 16, 20.0),
    "utm_frame_number": ("utm", lambda r: write_utm(r, False), "database", "queries", "frame number", "frames", 1.0, 20.0),
    "robotcar": ("robotcar", write_robotcar, "2014-12-09-13-21-02", "2014-12-16-18-44-24", "timestamp", "s", 1 / 16, 20.0),
}


def args(fmt, root, db, q, *extra):
    return [f"data.format={fmt}", f"data.root={root}", f"data.database={db}", f"data.queries={q}", *extra]


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_summary_of_each_layout(tmp_path, layout):
    fmt, write, db, q, order, unit, dt, ds = LAYOUTS[layout]
    _, traversals, (pair,) = data_summary(load_config(None, args(fmt, write(tmp_path), db, q)).data)
    assert {t.name for t in traversals} == {db, q}
    for t in traversals:
        assert t.frames == 30 and t.order == order and t.time_unit == unit
        assert t.time_step[0] == pytest.approx(dt, abs=1e-4) and t.time_step[1] == pytest.approx(dt, abs=1e-4)
        assert t.distance_step == (None if ds is None else (pytest.approx(ds, abs=0.01), pytest.approx(ds, abs=0.01)))
        # 30 frames, 60/20/20, guard 3 frames (and 25 m at 10-20 m per frame): the same cuts
        blocks = {k: (b.first, b.last, b.frames) for k, b in t.blocks.items()}
        assert blocks == {"train": (0, 17, 18), "val": (21, 23, 3), "test": (27, 29, 3)}
        assert t.guard_dropped == 6
    assert (pair.query, pair.database) == (q, db)
    assert (pair.covered, pair.queries, pair.test_covered, pair.test_queries) == (30, 30, 3, 3)
    first = {t.name: t.first for t in traversals}
    if fmt == "utm":  # the first frame in time, not the westernmost
        assert "_00000@" in first[db] if layout == "utm_frame_number" else "_00030@" in first[db]


def test_coverage_counts_queries_without_a_true_match(tmp_path):
    root = write_generic(tmp_path)
    poses = root / "night" / "poses.csv"
    rows = poses.read_text().splitlines()
    moved = [rows[0]]  # the last 10 night frames 100 m off the route: no true match
    for i, row in enumerate(rows[1:]):
        f, t, x, y, yaw = row.split(",")
        moved.append(",".join([f, t, x, str(float(y) + (100.0 if i >= 20 else 0.0)), yaw]))
    poses.write_text("\n".join(moved) + "\n")
    d = load_config(None, args("generic", root, "day", "night")).data
    route, traversals, (pair,) = data_summary(d)
    night, day = route.traversal("night").positions, route.traversal("day").positions
    naive = sum(any(np.hypot(*(p - r)) <= d.radius_m for r in day) for p in night)
    assert pair.covered == naive == 20 and pair.queries == 30
    assert pair.test_covered == 0 and pair.test_queries > 0 and pair.test_coverage == 0.0


def test_summary_names_a_missing_traversal(tmp_path):
    with pytest.raises(DataError, match="no traversal 'dusk'; available: day, night"):
        data_summary(load_config(None, args("generic", write_generic(tmp_path), "day", "dusk")).data)


def test_data_show_cli(tmp_path, capsys):
    root = write_utm(tmp_path, timestamps=False)
    assert main(["data", "show", *args("utm", root, "database", "queries")]) == 0
    out = capsys.readouterr().out
    assert "database: 30 frames, @500280.00@" in out and "order: frame number" in out
    assert "time step median 1, max 1 frames; distance step median 20 m, max 20 m" in out
    assert "train 0-17 (18), val 21-23 (3), test 27-29 (3); guard dropped 6" in out
    assert "queries -> database (within 25 m): all 100.0% (30/30), test blocks 100.0% (3/3)" in out
    assert main(["data", "show", *args("utm", tmp_path / "absent", "database", "queries")]) == 2
    assert "adapt: error: data.root: folder not found" in capsys.readouterr().err
