"""``adapt inspect``: recordings read back with rerun's own chunk API, verified by the rerun
CLI, one-line errors, compare mode and (slow) the web viewer in headless Chromium."""

import importlib.util
import io
import json
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import timm
import torch
from PIL import Image
from rerun.blueprint.components import Corner2D, LoopMode, PlayState
from rerun.chunk import RrdReader
from rerun.components import Colormap

from adapt.cli import main
from adapt.commands.fit import fit
from adapt.config import load_config
from adapt.models.backbone import ViTBackbone
from adapt.utils.paths import REPO_ROOT
from adapt.visualization import rerun_views as views
from adapt.visualization.attention import cls_attention
from tests.conftest import write_generic_traversal
from tests.training.conftest import train_args

# 32 x 48 px at patch 16: a (2, 3) grid, so a swapped height and width would show
SIZE = ["data.image_size=[32,48]"]
GRID = (2, 3)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A SALAD and a GeM run (no training: evaluation only) on a 40-frame route, matched along
    the route by the windowed method and the filter (the default)."""
    tmp = tmp_path_factory.mktemp("inspect")
    for seed, name in enumerate(["day", "day_offset", "night"]):
        write_generic_traversal(tmp / "route" / name, 40, seed)
    method = {"salad": "windowed", "gem": "filter"}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HF_HUB_OFFLINE", "1")
        made = {
            h: fit(
                load_config(None, train_args(tmp / "route", tmp / "runs", h, "train.regime=none", f"head.name={h}", f"eval.sequence.method={method[h]}", *SIZE))
            )
            for h in ("salad", "gem")
        }
    return made


def read(rrd: Path, blueprint: bool = False) -> dict[str, list]:
    """Entity path -> its chunks, through rerun's chunk store (of the recording, or of its
    default blueprint)."""
    reader = RrdReader(rrd)
    store = reader.blueprints()[0] if blueprint else None
    chunks = defaultdict(list)
    for c in reader.stream(store=store).collect().stream():
        chunks[c.entity_path].append(c)
    return chunks


def timed(chunks, entity: str, name: str, timeline: str = "query") -> list:
    """(time, value) of every row of ``entity`` on ``timeline``, in time order (static rows,
    a series' style, have no time)."""
    pairs = []
    for c in (c for c in chunks[entity] if not c.is_static):
        batch = c.to_record_batch()
        pairs += zip(batch.column(timeline).to_pylist(), batch.column(name).to_pylist())
    return sorted(pairs)


def blueprint_value(rrd: Path, name: str) -> list:
    """Every value the default blueprint holds for one component (e.g. 'TimePanelBlueprint:timeline')."""
    return [
        v for cs in read(rrd, blueprint=True).values() for c in cs for b in [c.to_record_batch()] if name in b.schema.names for v in b.column(name).to_pylist()
    ]


def blueprint_views(rrd: Path) -> dict[str, dict]:
    """The default blueprint's views by display name: origin, contents and any other
    component (e.g. 'PlotLegend:visible') logged under the view."""
    views_ = defaultdict(dict)
    for path, cs in read(rrd, blueprint=True).items():
        if not path.startswith("/view/"):
            continue
        view = "/".join(path.split("/")[:3])
        for c in cs:
            batch = c.to_record_batch()
            views_[view].update({n: batch.column(n).to_pylist()[-1] for n in batch.schema.names if ":" in n})
    return {v["ViewBlueprint:display_name"][0]: v for v in views_.values() if "ViewBlueprint:display_name" in v}


def at_first_query(chunks, entity: str, name: str):
    """``entity``'s value at query 0, where the viewer opens (None: no data there)."""
    found = [v for t, v in timed(chunks, entity, name) if t == 0]
    return found[0] if found else None


def rows(chunks, entity: str, static: bool = False) -> int:
    """Rows logged on the query timeline (or, with ``static``, once for the whole recording)."""
    return sum(c.num_rows for c in chunks.get(entity, []) if c.is_static == static)


def column(chunks, entity: str, name: str) -> list:
    return [v for c in chunks[entity] for v in c.to_record_batch().column(name).to_pylist()]


def style(chunks, entity: str, name: str) -> list:
    """A series' static style component (its temporal rows hold the values)."""
    return next(c for c in chunks[entity] if c.is_static).to_record_batch().column(name).to_pylist()[0]


def verify(rrd: Path) -> None:
    rerun = Path(sys.executable).parent / "rerun"
    done = subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def query_rows(run_dir: Path) -> list[dict]:
    return [json.loads(r) for r in (run_dir / "per_query.jsonl").read_text().splitlines()]


def test_salad_recording_has_every_view(runs, tmp_path):
    out = tmp_path / "salad.rrd"
    assert main(["inspect", str(runs["salad"]), "--top-k", "3", "--out", str(out), "--opacity", "0.3"]) == 0
    verify(out)
    chunks = read(out)
    queries = [r for r in query_rows(runs["salad"]) if r["query_traversal"] == "day_offset"]
    n = len(queries)
    for entity in (
        "/query/image",
        "/top1/image",
        "/truth/image",
        "/query/dustbin",
        "/top1/dustbin",
        "/scalars/correct/single_frame",
        "/scalars/correct/sequence",
        "/scalars/margin",
        "/scores/single_frame/top1",
        "/scores/sequence/top1",
        "/similarity/drive",
    ):
        assert rows(chunks, entity) == n, entity
    assert [rows(chunks, f"/retrieved/{r}/image") for r in range(4)] == [n, n, n, 0]
    for entity in ("/query/image/assignment", "/top1/image/assignment"):
        formats = [f[0] for f in column(chunks, entity, "SegmentationImage:format")]
        assert len(formats) == n and {(f["height"], f["width"]) for f in formats} == {GRID}
        assert all(o[0] == pytest.approx(0.3) for o in column(chunks, entity, "SegmentationImage:opacity"))
    assert len(column(chunks, "/route/queries", "Points2D:positions")[0]) == n
    assert len(column(chunks, "/route/top1", "LineStrips2D:strips")[0]) == n
    for entity in (
        "/route/database",
        "/similarity/matrix",
        "/similarity/truth",
        "/similarity/colorbar",
        "/similarity/trajectory",
        "/recall",
        "/run",
        "/",
        "/legend/clusters/swatches",
        "/legend/clusters/labels",
    ):
        assert rows(chunks, entity, static=True) == 1, entity
    labels = column(chunks, "/retrieved/0/image/border", "Boxes2D:labels")
    assert all(lab[0].startswith("#1 f") and " fr, " in lab[0] and lab[0].endswith(" m)") for lab in labels)
    assert not any(p.startswith("/geo") for p in chunks)  # the generic format has no lat/lon


def test_salad_recording_opens_on_the_first_failure_with_a_query_table(runs, tmp_path):
    # the last two queries fail (their true match falls to rank 2): the timeline starts there
    shutil.copytree(runs["salad"], tmp_path / "failing")
    rows_ = query_rows(runs["salad"])
    mine = sorted((r for r in rows_ if r["query_traversal"] == "day_offset"), key=lambda r: r["query_id"])
    for r in mine[-2:]:
        r["top_ids"][:2], r["top_correct"][:2], r["first_positive_rank"] = r["top_ids"][1::-1], [False, True], 2
    (tmp_path / "failing" / "per_query.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows_))
    out = tmp_path / "salad.rrd"
    assert main(["inspect", str(tmp_path / "failing"), "--out", str(out)]) == 0
    chunks = read(out)
    wrong = [r["query_id"] for r in mine if not r["top_correct"][0]]
    right = [r["query_id"] for r in mine if r["top_correct"][0]]
    queries = mine
    assert len(wrong) == 2
    # the query timeline starts at the first failure: failures in frame order, then the rest
    assert [v[0] for _, v in timed(chunks, "/table/frame", "Scalars:scalars")] == wrong + right
    assert [v[0] for _, v in timed(chunks, "/table/correct_at_1", "Scalars:scalars")] == [0.0] * len(wrong) + [1.0] * len(right)
    assert [t for t, _ in timed(chunks, "/table/frame", "Scalars:scalars")] == list(range(len(queries)))
    assert [v[0] for _, v in timed(chunks, "/table/frame", "Scalars:scalars", "frame")] == sorted(wrong + right)
    for name in ("first_true_rank", "top1_similarity", "margin"):
        assert rows(chunks, f"/table/{name}") == len(queries), name
    ranks = [v[0] for _, v in timed(chunks, "/table/first_true_rank", "Scalars:scalars")]
    assert ranks == [2.0] * len(wrong) + [1.0] * len(right)
    # the blueprint opens paused on the query timeline, with the table as a dataframe view
    assert blueprint_value(out, "TimePanelBlueprint:timeline") == [["query"]]
    assert blueprint_value(out, "TimePanelBlueprint:play_state") == [[PlayState.Paused.value]]
    assert blueprint_value(out, "DataframeQuery:timeline") == [["query"]]
    assert blueprint_value(out, "DataframeQuery:entity_order") == [[[f"/table/{c}" for c in views.TABLE + views.SEQ_TABLE]]]


def test_photos_keep_their_aspect_and_maps_their_colour_range(runs, tmp_path):
    out = tmp_path / "salad.rrd"
    assert main(["inspect", str(runs["salad"]), "--out", str(out)]) == 0
    chunks = read(out)
    # frames are 48x40: the photo keeps them; the network saw a 48x32 centre crop of it
    for entity in ("/query/image", "/top1/image", "/truth/image", "/retrieved/0/image"):
        assert chunks[entity][0].to_record_batch().column("EncodedImage:blob").to_pylist()  # JPEG, not the raw crop
    sizes = {Image.open(io.BytesIO(bytes(b[0]))).size for b in column(chunks, "/query/image", "EncodedImage:blob")}
    assert sizes == {(48, 40)}
    crop = chunks["/query/image/network_input"][0].to_record_batch()
    assert crop.column("Boxes2D:centers").to_pylist()[0] == [[24.0, 20.0]] and crop.column("Boxes2D:half_sizes").to_pylist()[0] == [[24.0, 16.0]]
    assert column(chunks, "/query/image/assignment", "Transform3D:translation")[0] == [[0.0, 4.0, 0.0]]
    # annotation context: cluster ids -> labels and colours, and a legend of swatches
    context = column(chunks, "/", "AnnotationContext:context")[0][0]
    clusters = load_config(runs["salad"] / "config.yaml").head.salad.clusters
    assert [c["class_id"] for c in context] == list(range(clusters))
    assert [c["class_description"]["info"]["label"] for c in context][:2] == ["cluster 0", "cluster 1"]
    r, g, b = views.cluster_colour(1)
    assert context[1]["class_description"]["info"]["color"] == (r << 24) | (g << 16) | (b << 8) | 255
    legend = chunks["/legend/clusters/swatches"][0].to_record_batch()
    assert legend.column("Boxes2D:class_ids").to_pylist()[0] == list(range(clusters))
    assert len(legend.column("Boxes2D:half_sizes").to_pylist()[0]) == clusters  # one swatch each
    # dustbin maps keep their values, on one colormap and one range stretched to the data
    dustbin = np.concatenate([np.frombuffer(bytes(b[0]), np.float32) for b in column(chunks, "/query/dustbin", "DepthImage:buffer")])
    ranges = column(chunks, "/query/dustbin", "DepthImage:depth_range")
    assert len({tuple(r[0]) for r in ranges}) == 1
    lo, hi = ranges[0][0]
    assert dustbin.min() <= lo < hi <= dustbin.max() and (hi - lo) < 1.0
    assert {c[0] for c in column(chunks, "/query/dustbin", "DepthImage:colormap")} == {Colormap.Inferno.value}
    assert column(chunks, "/query/dustbin/colorbar", "DepthImage:depth_range")[0] == [[lo, hi]]
    ends = column(chunks, "/query/dustbin/colorbar_labels", "Points2D:labels")[0]
    assert ends == [f"{lo:.3g}", f"{hi:.3g}"]
    # how the colour range was chosen is said once, in the run's document, not in a title it overflows
    assert "p2-p98 of every shown map" in column(chunks, "/run", "TextDocument:text")[0][0]
    # the route plot has metric axes, and its top-1 lines are faint, thin and beneath the points
    assert column(chunks, "/route/axes/titles", "Points2D:labels")[0] == ["x (m)", "y (m)"]
    assert column(chunks, "/route/top1", "LineStrips2D:draw_order")[0][0] < column(chunks, "/route/queries", "Points2D:draw_order")[0][0]
    assert all(c & 0xFF < 255 for c in column(chunks, "/route/top1", "LineStrips2D:colors")[0])


def test_gem_shows_cls_attention_for_chosen_queries(runs, tmp_path):
    out = tmp_path / "gem.rrd"
    ids = sorted(r["query_id"] for r in query_rows(runs["gem"]) if r["query_traversal"] == "night")[1:3]
    assert main(["inspect", str(runs["gem"]), "--traversal", "night", "--queries", f"{ids[0]}-{ids[1]}", "--out", str(out)]) == 0
    chunks = read(out)
    assert rows(chunks, "/query/attention") == rows(chunks, "/top1/attention") == 2
    assert column(chunks, "/query/attention", "DepthImage:format")[0][0]["height"] == GRID[0]
    assert rows(chunks, "/query/attention/colorbar", static=True) == 1
    assert "/query/image/assignment" not in chunks
    assert sorted(column(chunks, "/query/image/border", "Boxes2D:labels")) == [[f"query f{i}: single-frame right, filter right"] for i in ids]
    assert not any(p.startswith("/legend") for p in chunks)


def test_cls_attention_matches_timm_explicit_softmax():
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, dynamic_img_size=True, depth=2)
    backbone = ViTBackbone(vit).eval()
    x = torch.randn(2, 3, 32, 48)
    ours = cls_attention(backbone, x)
    # timm's unfused path materialises the softmax; attn_drop (identity in eval) receives it
    attn = vit.blocks[-1].attn
    attn.fused_attn = False
    seen = []
    handle = attn.attn_drop.register_forward_hook(lambda _m, _i, out: seen.append(out))
    with torch.no_grad():
        vit.forward_features(x)
    handle.remove()
    torch.testing.assert_close(ours, seen[0][:, :, 0, 1:].mean(1), atol=1e-5, rtol=1e-4)
    assert ours.shape == (2, 6) and bool((ours.sum(1) < 1).all())


def test_route_adds_geo_points_when_lat_lon_exist(tmp_path):
    rec = views.open_recording("geo", views.single_blueprint(2, "dustbin", True, (32, 48), "p2-p98"), tmp_path / "geo.rrd")
    db, q = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), np.array([[0.0, 0.5], [2.0, 0.5]])
    latlon = np.array([[51.75, -1.25], [51.7501, -1.25], [51.7502, -1.25]])
    views.log_route(rec, db, q, np.array([True, False]), db[[0, 1]], latlon, latlon[[0, 2]])
    views.close(rec)
    chunks = read(tmp_path / "geo.rrd")
    assert len(column(chunks, "/geo/database", "GeoPoints:positions")[0]) == 3
    assert len(column(chunks, "/geo/queries", "GeoPoints:positions")[0]) == 2


def flip_one(run_a: Path, dest: Path) -> int:
    """A copy of ``run_a`` whose first day_offset query gets a wrong top-1; returns its id."""
    shutil.copytree(run_a, dest)
    rows_ = query_rows(run_a)
    first = next(r for r in rows_ if r["query_traversal"] == "day_offset" and r["top_correct"][0])
    wrong = next(i for i in range(1000) if i not in first["positive_ids"] and i in first["top_ids"][1:])
    first["top_ids"][0], first["top_correct"][0] = wrong, False
    (dest / "per_query.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows_))
    return first["query_id"]


def test_compare_shows_only_disagreements_under_run_names(runs, tmp_path):
    flipped = flip_one(runs["salad"], tmp_path / "worse")
    out = tmp_path / "compare.rrd"
    assert main(["inspect", str(runs["salad"]), str(tmp_path / "worse"), "--top-k", "2", "--out", str(out)]) == 0
    verify(out)
    chunks = read(out)
    a, b = runs["salad"].name, "worse"
    assert rows(chunks, f"/{a}/retrieved/0/image") == rows(chunks, f"/{b}/retrieved/1/image") == rows(chunks, "/query/image") == 1
    assert not any(p.startswith(("/a/", "/b/", "/recall/a", "/recall/b")) for p in chunks)
    assert rows(chunks, f"/recall/{a}", static=True) == rows(chunks, f"/recall/{b}", static=True) == 1
    assert column(chunks, "/query/image/border", "Boxes2D:labels") == [[f"query f{flipped}"]]
    assert column(chunks, f"/{b}/retrieved/0/image/border", "Boxes2D:colors")[0] != column(chunks, f"/{a}/retrieved/0/image/border", "Boxes2D:colors")[0]
    # only the disagreement is on the timeline, so a paused viewer opens on it
    assert timed(chunks, f"/compare/only_right/{a}", "Scalars:scalars") == [(flipped, [1.0])]
    assert timed(chunks, f"/compare/only_right/{b}", "Scalars:scalars") == [(flipped, [0.0])]
    summary = column(chunks, "/compare/summary", "TextDocument:text")[0][0]
    assert f"| {a} right, {b} wrong | 1 |" in summary and f"| {a} wrong, {b} right | 0 |" in summary
    # and the failing copy alone, failures only: exactly that query
    assert main(["inspect", str(tmp_path / "worse"), "--failures-only", "--out", str(tmp_path / "f.rrd")]) == 0
    assert column(read(tmp_path / "f.rrd"), "/query/image/border", "Boxes2D:labels") == [[f"query f{flipped}: single-frame wrong, windowed right"]]


def test_two_runs_of_one_name_get_told_apart(runs, tmp_path):
    shutil.copytree(runs["salad"], tmp_path / "other" / runs["salad"].name)
    out = tmp_path / "same.rrd"
    assert main(["inspect", str(runs["salad"]), str(tmp_path / "other" / runs["salad"].name), "--out", str(out)]) == 0
    names = [f"{runs['salad'].name}_{s}" for s in "AB"]
    assert [rows(read(out), f"/recall/{n}", static=True) for n in names] == [1, 1]


@pytest.mark.parametrize("lo, hi", [(0.0, 1.0), (-3.0, 17.0), (0.01, 0.07), (100.0, 2500.0)])
def test_axis_ticks_are_round_and_inside(lo, hi):
    t = views.ticks(lo, hi)
    assert 3 <= len(t) <= 11 and t[0] >= lo - 1e-9 and t[-1] <= hi + 1e-9
    step = t[1] - t[0]
    assert np.allclose(np.diff(t), step)
    assert np.isclose(step / 10 ** np.floor(np.log10(step)), [1, 2, 5]).any()


def test_one_line_errors(runs, tmp_path, capsys):
    empty = tmp_path / "unfinished"
    empty.mkdir()
    shutil.copy(runs["salad"] / "config.yaml", empty)
    assert main(["inspect", str(empty)]) == 2
    assert main(["inspect", str(runs["salad"]), "--queries", "3,999"]) == 2
    assert main(["inspect", str(runs["salad"]), "--queries", "3-x"]) == 2
    assert main(["inspect", str(runs["salad"]), "--opacity", "1.5"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("adapt: error:") and "metrics.json, per_query.jsonl" in lines[0]
    assert "--queries: 3 is not a query frame id" in lines[1]
    assert "not an id or a range" in lines[2] and "--opacity: must lie in 0..1" in lines[3] and len(lines) == 4


def day_offset(run_dir: Path) -> list[dict]:
    return sorted((r for r in query_rows(run_dir) if r["query_traversal"] == "day_offset"), key=lambda r: r["query_id"])


def test_the_cluster_legend_numbers_each_swatch_without_overlap(runs, tmp_path):
    out = tmp_path / "salad.rrd"
    assert main(["inspect", str(runs["salad"]), "--out", str(out)]) == 0
    chunks = read(out)
    clusters = load_config(runs["salad"] / "config.yaml").head.salad.clusters
    swatches = chunks["/legend/clusters/swatches"][0].to_record_batch()
    assert "Boxes2D:labels" not in swatches.schema.names  # a box's label wraps to its width and runs into the next row
    # nor the class name its class id brings, drawn over the swatch in the swatch's own colour
    assert np.array(swatches.column("Boxes2D:show_labels").to_pylist()[0]).ravel().tolist() == [False]
    centres = np.array(swatches.column("Boxes2D:centers").to_pylist()[0])
    labels = chunks["/legend/clusters/labels"][0].to_record_batch()
    assert labels.column("Points2D:labels").to_pylist()[0] == [str(k) for k in range(clusters)]
    # each number under its own swatch, the numbers a swatch and a gap apart
    points = np.array(labels.column("Points2D:positions").to_pylist()[0])
    np.testing.assert_allclose(points, centres + [0, 0.5])
    gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)[~np.eye(clusters, dtype=bool)]
    assert gaps.min() >= 1.5
    # the swatches are filled squares: an outline as wide as the box
    half, radius = swatches.column("Boxes2D:half_sizes").to_pylist()[0][0], swatches.column("Boxes2D:radii").to_pylist()[0][0]
    assert half == [radius, radius]


def test_a_plain_query_photo_stands_beside_the_cluster_overlay(runs, tmp_path):
    out = tmp_path / "salad.rrd"
    assert main(["inspect", str(runs["salad"]), "--out", str(out)]) == 0
    shown = blueprint_views(out)
    assert shown["query"]["ViewBlueprint:space_origin"] == ["/query"]
    assert shown["query"]["ViewContents:query"] == ["+ /query/image/**", "- /query/image/assignment/**"]
    assert shown["query + clusters"]["ViewContents:query"] == ["/query/image/**"]
    assert "/query/image/assignment" in read(out)  # the overlay is there, in its own view


def test_the_similarity_matrix_has_a_colour_bar_on_its_range(runs, tmp_path):
    out = tmp_path / "salad.rrd"
    assert main(["inspect", str(runs["salad"]), "--out", str(out)]) == 0
    chunks = read(out)
    ((lo, hi),) = column(chunks, "/similarity/colorbar", "DepthImage:depth_range")[0:1][0]
    scores = [s for r in day_offset(runs["salad"]) for s in r["top_scores"] if s is not None]
    # the matrix holds every saved score: its range spans them
    assert lo <= min(scores) + 1e-5 and max(scores) - 1e-5 <= hi
    assert column(chunks, "/similarity/colorbar", "DepthImage:colormap")[0] == [Colormap.Inferno.value]
    assert column(chunks, "/similarity/colorbar_labels", "Points2D:labels")[0] == [f"{lo:.3g}", f"{hi:.3g}"]
    fmt = column(chunks, "/similarity/matrix", "Image:format")[0][0]
    assert column(chunks, "/similarity/colorbar", "Transform3D:translation")[0][0][1] > fmt["height"]  # under the matrix
    # the view's bounds reach past the labels, which are drawn under their points: a short view
    # (one shown alone) cut them off when the bounds ended at the bar
    (label_y,) = {y for _, y in column(chunks, "/similarity/colorbar_labels", "Points2D:positions")[0]}
    room = column(chunks, "/similarity/colorbar_room", "Points2D:positions")[0]
    assert min(y for _, y in room) > label_y and min(x for x, _ in room) < 0 < fmt["width"] < max(x for x, _ in room)
    assert all(c & 0xFF == 0 for c in column(chunks, "/similarity/colorbar_room", "Points2D:colors")[0])  # unseen


def test_the_sequence_trajectory_thresholds_and_verdicts(runs, tmp_path):
    # the lowest-scored query's single-frame match made wrong: 99 % precision is reached from the
    # second-lowest score up (a hand count), while along the route every match stays right
    shutil.copytree(runs["salad"], tmp_path / "run")
    rows_ = query_rows(runs["salad"])
    mine = day_offset(runs["salad"])
    low = min(mine, key=lambda r: r["top_scores"][0])
    for r in rows_:
        if r["query_traversal"] == "day_offset" and r["query_id"] == low["query_id"]:
            r["top_correct"][0] = False
    (tmp_path / "run" / "per_query.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows_))
    out = tmp_path / "salad.rrd"
    assert main(["inspect", str(tmp_path / "run"), "--out", str(out)]) == 0
    chunks = read(out)
    order = [low] + [r for r in mine if r is not low]  # failures first
    single = sorted(r["top_scores"][0] for r in mine)[1]
    assert [v[0] for _, v in timed(chunks, "/scores/single_frame/threshold", "Scalars:scalars")] == pytest.approx([single] * len(mine))
    assert [v[0] for _, v in timed(chunks, "/scores/single_frame/top1", "Scalars:scalars")] == pytest.approx([r["top_scores"][0] for r in order])
    sequence = min(r["seq_top_scores"][0] for r in mine)
    assert [v[0] for _, v in timed(chunks, "/scores/sequence/threshold", "Scalars:scalars")] == pytest.approx([sequence] * len(mine))
    legend = style(chunks, "/scores/single_frame/threshold", "SeriesLines:names")[0]
    assert legend == f"threshold {single:.4g}: 99% precision on this run's own queries"
    assert "## score thresholds" in column(chunks, "/run", "TextDocument:text")[0][0]
    # each score plot opens on every line and its threshold, its legend in room left above them,
    # and on the whole query timeline (the viewer kept its fit to the first queries it loaded)
    shown = blueprint_views(out)
    for name, scores, threshold in (
        ("single-frame", [r["top_scores"][0] for r in mine], single),
        ("windowed", [r["seq_top_scores"][0] for r in mine], sequence),
    ):
        view = shown[f"{name} top-1 score"]
        ((lo, hi),) = view["ScalarAxis:range"]
        top = max(*scores, threshold)
        assert lo < min(scores) and top + 0.5 * (top - min(scores)) < hi, name
        assert view["PlotLegend:corner"] == [Corner2D.LeftTop.value]
        assert view["TimeAxis:view_range"] == [{"start": 0, "end": len(mine) - 1}]
    # per query, whether the single-frame and the sequence match were right
    assert [v[0] for _, v in timed(chunks, "/table/correct_at_1", "Scalars:scalars")] == [0.0] + [1.0] * (len(mine) - 1)
    assert [v[0] for _, v in timed(chunks, "/table/seq_correct_at_1", "Scalars:scalars")] == [float(r["seq_top_correct"][0]) for r in order]
    assert [v[0] for _, v in timed(chunks, "/scalars/correct/sequence", "Scalars:scalars")] == [float(r["seq_top_correct"][0]) for r in order]
    assert column(chunks, "/query/image/border", "Boxes2D:labels")[0] == [f"query f{low['query_id']}: single-frame wrong, windowed right"]
    # the trajectory: each query's sequence match over the matrix (rows in route order, one stream)
    db = sorted({i for r in mine for i in r["top_ids"] if i >= 0})
    cells = [[db.index(r["seq_top_ids"][0]) + 0.5, row + 0.5] for row, r in enumerate(mine)]
    assert column(chunks, "/similarity/trajectory", "LineStrips2D:strips")[0] == [cells]
    # and the windowed drive behind each match: the last min(L, t + 1) queries, ending at it
    for t, strips in timed(chunks, "/similarity/drive", "LineStrips2D:strips", "frame"):
        row = [r["query_id"] for r in mine].index(t)
        assert len(strips[0]) == min(10, row + 1) and strips[0][0] == cells[row]


def test_the_filter_shows_its_belief_over_the_map_against_time(runs, tmp_path):
    out = tmp_path / "gem.rrd"
    assert main(["inspect", str(runs["gem"]), "--out", str(out)]) == 0
    chunks = read(out)
    n = len(day_offset(runs["gem"]))
    for entity in ("/belief/matrix", "/belief/colorbar", "/belief/trajectory"):
        assert rows(chunks, entity, static=True) == 1, entity
    assert column(chunks, "/belief/matrix", "Image:format")[0][0]["height"] == n
    lo, hi = column(chunks, "/belief/colorbar", "DepthImage:depth_range")[0][0]
    assert np.log10(views.BELIEF_FLOOR) <= lo < hi <= 0
    assert column(chunks, "/belief/colorbar_labels", "Points2D:labels")[0] == [f"{lo:.3g}", f"{hi:.3g}"]
    assert rows(chunks, "/belief/current") == n and "/similarity/drive" not in chunks  # the filter has no drive
    shown = blueprint_views(out)
    assert shown["filter belief (log10)"]["ViewBlueprint:space_origin"] == ["/belief"]
    assert shown["filter top-1 score"]["ViewBlueprint:space_origin"] == ["/scores/sequence"]


def test_every_photo_panel_has_data_where_the_viewer_opens(runs, tmp_path):
    # the first failure has no true match in the database, and 7 ranks of a 5-frame database:
    # its truth panel and the last two ranks would be empty at the query the viewer opens on
    shutil.copytree(runs["salad"], tmp_path / "run")
    rows_ = query_rows(runs["salad"])
    first = next(r for r in rows_ if r["query_traversal"] == "day_offset")
    first["positive_ids"], first["top_correct"], first["first_positive_rank"] = [], [False] * len(first["top_correct"]), 0
    (tmp_path / "run" / "per_query.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows_))
    out = tmp_path / "salad.rrd"
    assert main(["inspect", str(tmp_path / "run"), "--top-k", "7", "--out", str(out)]) == 0
    chunks = read(out)
    photos = ["/query/image", "/top1/image", "/truth/image", "/query/dustbin", "/top1/dustbin", *(f"/retrieved/{r}/image" for r in range(7))]
    for entity in photos:
        assert any(t == 0 for c in chunks[entity] for t in c.to_record_batch().column("query").to_pylist()), entity
    assert at_first_query(chunks, "/truth/image/border", "Boxes2D:labels") == ["no true match in the database"]
    assert at_first_query(chunks, "/retrieved/6/image/border", "Boxes2D:labels") == ["#7: the database has fewer frames"]
    # no wall-clock timeline to open on, and the paused viewer opens at the first query, not the last loaded
    assert not any("log_time" in c.to_record_batch().schema.names for cs in chunks.values() for c in cs)
    assert blueprint_value(out, "TimePanelBlueprint:loop_mode") == [[LoopMode.All.value]]
    assert blueprint_value(out, "TimePanelBlueprint:play_state") == [[PlayState.Paused.value]]


def test_compare_gives_each_run_one_colour_and_its_name_everywhere(runs, tmp_path):
    flip_one(runs["salad"], tmp_path / "worse")
    out = tmp_path / "compare.rrd"
    assert main(["inspect", str(runs["salad"]), str(tmp_path / "worse"), "--out", str(out)]) == 0
    chunks = read(out)
    names = [runs["salad"].name, "worse"]
    line = [style(chunks, f"/compare/only_right/{n}", "SeriesLines:colors")[0] for n in names]
    bars = [column(chunks, f"/recall/{n}", "BarChart:color")[0][0] for n in names]
    swatches = column(chunks, "/legend/runs/swatches", "Boxes2D:colors")[0]
    assert line == bars == swatches and line[0] != line[1]
    # the legends say run names: the line chart's series and the runs' own legend; the bar
    # chart's, which could only say entity paths, is hidden
    assert [style(chunks, f"/compare/only_right/{n}", "SeriesLines:names") for n in names] == [[n] for n in names]
    assert column(chunks, "/legend/runs/labels", "Points2D:labels")[0] == names
    shown = blueprint_views(out)
    assert shown["Recall@K (colours: legend)"]["PlotLegend:visible"] == [False]
    assert shown["runs"]["ViewBlueprint:space_origin"] == ["/legend/runs"]


def _screenshot_module():
    spec = importlib.util.spec_from_file_location("inspect_screenshot", REPO_ROOT / "benchmarks" / "inspect_screenshot.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_web_viewer_draws_the_recording(runs, tmp_path):
    shot = _screenshot_module()
    why = shot.unavailable()
    if why:
        pytest.skip(why)
    rrd = tmp_path / "salad.rrd"
    assert main(["inspect", str(runs["salad"]), "--out", str(rrd)]) == 0
    png = tmp_path / "inspect.png"
    # drawn, and then unchanged over two shots 2 s apart: the photos have arrived
    # beside the suite's other process, software rendering took up to 57 s to draw and settle
    assert shot.screenshot(rrd, png, timeout=150, still=2) >= 0.08 and png.stat().st_size > 10_000


def test_a_screenshot_is_still_when_only_the_top_bar_changes(tmp_path):
    shot = _screenshot_module()
    frame = np.random.default_rng(0).integers(0, 255, (120, 160), dtype=np.uint8)
    paths = [tmp_path / f"{n}.png" for n in "abcd"]
    ticking = frame.copy()
    ticking[:30] = 255 - ticking[:30]  # the viewer's latency readout
    arrived = frame.copy()
    arrived[60:90, 40:120] = 0  # a photo decoded in one view
    for p, a in zip(paths, (frame, frame, ticking, arrived)):
        Image.fromarray(a).save(p)
    assert shot.changed(paths[0], paths[1]) == 0 and shot.changed(paths[0], paths[2]) == 0
    assert shot.changed(paths[0], paths[3]) == pytest.approx(30 * 80 / (80 * 160), rel=0.05)


def test_a_query_whose_name_is_not_utf8_is_shown_from_its_file(tmp_path):
    """per_query.jsonl holds such a name as \\xNN text, which names no file: the recording
    opens the query through the rebuilt traversal instead."""
    from tests.evaluation.test_evaluate import eval_args, rename_to_latin1

    root = tmp_path / "route"
    for seed, name in enumerate(["day", "night"]):
        write_generic_traversal(root / name, 8, seed, poses=False)
    for i in range(8):
        rename_to_latin1(root / "night" / "frames" / f"{i:06d}.jpg")
    assert main(eval_args(root, tmp_path, "name=latin1", "data.queries=night", "eval.split=all", "head.name=mean")) == 0
    out = tmp_path / "latin1.rrd"
    assert main(["inspect", str(tmp_path / "runs" / "latin1"), "--out", str(out)]) == 0
    photos = [c for c in read(out)["/query/image"] if not c.is_static]
    assert sum(len(c.to_record_batch()) for c in photos) == 8  # every query, from its file
