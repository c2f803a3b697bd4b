"""From recordings to localisation: ingest an mp4, an MCAP bag and a ROS 1 bag, adapt a tiny
model on them, map one traversal, localise held-out frames, compare Recall@K before/after."""

from __future__ import annotations

import itertools
import json
import re

import pytest
import torch
import yaml

from adapt.cli import main
from adapt.commands.build import cut_blocks, extract_options, search_options, sequence_options
from adapt.data.formats import route as dataset
from adapt.errors import ConfigError, DataError
from adapt.evaluation.evaluate import evaluate
from adapt.routes.adaptation import adapt_route, load_adapted
from adapt.routes.compare import evaluate_route
from adapt.routes.ingest import ingest
from adapt.routes.localize_files import localize
from adapt.routes.localizer import Localizer
from adapt.routes.mapping import build_map
from adapt.routes.sampling import Sampling
from adapt.routes.store import RouteStore
from adapt.utils.io import sha1_file
from tests.routes.conftest import FRAMES, TINY_ROUTE

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def route(recordings, tmp_path_factory) -> RouteStore:
    store = RouteStore(tmp_path_factory.mktemp("routes"), "drive")
    ingest(store, [recordings["video"], recordings["mcap"], recordings["ros1"]])
    # the gate judges a tiny model on a few queries: promoted so the rest reads one version
    done = adapt_route(store, None, TINY_ROUTE, promote=True)
    assert done.trained and done.version == done.active == "v001" and store.model_dir == store.dir / "models" / "v001"
    return store


def test_adapt_saves_model_config_and_route_record(route):
    info = json.loads((route.model_dir / "version.json").read_text())
    assert list(info["traversals"]) == ["drive", "drive_ros2", "drive_ros1"]
    assert info["checkpoint_sha1"] == sha1_file(route.model_dir / "model.pt")
    cfg = yaml.safe_load((route.model_dir / "config.yaml").read_text())
    # 2 Hz recordings: frames within ~1 s are +-2 frames
    assert cfg["train"]["regime"] == "joint" and cfg["head"]["name"] == "salad" and cfg["infonce"]["pos_window"] == 2
    assert cfg["data"]["format"] == "route" and cfg["data"]["database"] == "drive"
    metrics = json.loads((route.model_dir / "metrics.json").read_text())["queries"]
    assert set(metrics) == {"drive_ros2", "drive_ros1"} and all(m["queries"] > 0 for m in metrics.values())
    assert not (route.model_dir / "checkpoints").exists() and not any(route.runs_dir.iterdir())
    again = adapt_route(route, None, TINY_ROUTE)  # nothing changed: nothing to train
    assert not again.trained and again.version == "v001"
    with pytest.raises(ConfigError, match="data.root: set by `adapt route adapt`"):
        adapt_route(route, None, [*TINY_ROUTE, "data.root=elsewhere"])


def test_map_and_localize(route, world, recordings, tmp_path, capsys):
    folder, built = build_map(route, "drive_ros2")
    assert built and build_map(route, "drive_ros2") == (folder, False)
    own = route.traversals_dir / "drive_ros2" / "frames" / "000012.jpg"  # a map frame finds itself
    held_out = sorted((world / "dusk" / "frames").glob("*.jpg"))[:3]  # a condition never ingested
    queries = [own, *held_out, recordings["video"], recordings["ros1"]]
    result = localize(route, queries, k=3, sampling=Sampling(fps=0.25), rerun=tmp_path / "loc.rrd")
    assert result["map"] == "drive_ros2" and len(result["queries"]) == 1 + 3 + 5 + 5
    first = result["queries"][0]["matches"]
    assert first[0]["id"] == 12 and first[0]["score"] == pytest.approx(1.0, abs=1e-3)
    # each map frame keeps its name in the bag it was ingested from; the map's t is seconds
    assert all(m["source"] == f"drive_ros2.mcap#{m['id']}" for m in first) and result["map_clock"] == "source"
    for q in result["queries"]:
        scores = [m["score"] for m in q["matches"]]
        assert len(scores) == 3 and scores == sorted(scores, reverse=True)
        assert all(m["x"] is not None and 0 <= m["id"] < FRAMES for m in q["matches"])
    video, bag = result["queries"][8], result["queries"][9]
    # a video's frame is named by its number in the video: 2 Hz, so 16 s is frame 32
    assert video["query"].endswith("drive.mp4#32") and video["t"] == 16.0 and video["position"] is None
    numbers = [int(q["query"].removeprefix(f"{recordings['ros1']}#")) for q in result["queries"][9:]]
    assert [b - a for a, b in itertools.pairwise(numbers)] == [8] * 4  # 2 Hz at one frame per 4 s
    # a GPS-tagged query is projected into the map's UTM zone: its position compares with the matches'
    assert abs(bag["position"][0] - bag["matches"][0]["x"]) < 100
    assert (tmp_path / "loc.rrd").stat().st_size > 0

    out = tmp_path / "loc.json"
    args = ["route", "localize", "drive", str(own), "--root", str(route.root), "-k", "2", "--json", str(out)]
    assert main(args) == 0
    table = capsys.readouterr().out
    assert re.search(r"000012\.jpg\s+drive_ros2\.mcap#12\s+1\.0000", table) and "map source" in table and "t (s)" in table
    assert json.loads(out.read_text())["queries"][0]["matches"][0]["frame"] == "000012.jpg"


def test_eval_before_and_after(route, recordings, capsys):
    by_gps = evaluate_route(route, "drive_ros1", "drive_ros2")
    assert by_gps["rule"] == "radius" and by_gps["split"] == "test" and by_gps["queries"] > 0
    assert set(by_gps["recall"]) == {1, 5, 10} and all(set(v) == {"before", "after", "chance"} for v in by_gps["recall"].values())
    d = by_gps["delta_r1"]
    assert d["delta"] == pytest.approx(by_gps["recall"][1]["after"] - by_gps["recall"][1]["before"])
    assert d["ci"][0] <= d["delta"] <= d["ci"][1] and 0 < d["effective_queries"] <= by_gps["queries"]
    assert main(["route", "eval", "drive", "--query", "drive", "--database", "drive_ros2", "--split", "all", "--root", str(route.root)]) == 0
    out = capsys.readouterr().out
    assert "positives +-2 frames" in out and "off-the-shelf" in out and "R@10" in out and "at random" in out
    assert "95 % interval [" in out and "no seed spread" in out
    ingest(route, [recordings["mcap"]], sampling=Sampling(fps=1.0), name="sparse")
    with pytest.raises(DataError, match="'drive' and 'sparse' share no ground truth"):
        evaluate_route(route, "drive", "sparse")


def test_map_of_another_checkpoint_is_refused(route, capsys):
    build_map(route, "drive")
    saved = torch.load(route.model_dir / "model.pt", weights_only=True)
    saved["state_dict"] = {k: v + 1e-3 if v.is_floating_point() else v for k, v in saved["state_dict"].items()}
    torch.save(saved, route.model_dir / "model.pt")  # as a re-adaptation would leave it
    with pytest.raises(DataError, match=r"map 'drive' of route 'drive' is stale: built with checkpoint \w{12}, the route's model is \w{12}"):
        localize(route, [route.traversals_dir / "drive" / "frames" / "000000.jpg"], map_traversal="drive")
    args = ["route", "localize", "drive", str(route.traversals_dir / "drive" / "frames" / "000000.jpg"), "--map", "drive", "--root", str(route.root)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("adapt: error: map 'drive' of route 'drive' is stale") and "adapt route map drive --traversal drive" in err[-1]


def test_single_traversal_route_self_check(recordings, tmp_path):
    store = RouteStore(tmp_path, "solo")
    ingest(store, [recordings["mcap"]])
    adapt_route(store, None, [*TINY_ROUTE, "train.epochs=1", "optim.warmup_epochs=0"])
    info = json.loads((store.dir / "models" / "v001" / "version.json").read_text())
    assert info["evaluation"].startswith("self-check: odd vs even frames")
    metrics = json.loads((store.dir / "models" / "v001" / "metrics.json").read_text())
    assert metrics["database"] == "drive_ros2.even" and set(metrics["queries"]) == {"drive_ros2.odd"}
    assert metrics["train_frames"] == round(0.6 * FRAMES)  # trained on the recording, not on its halves


def test_the_map_calibrates_its_confidence_threshold_on_held_out_frames(route):
    folder, _ = build_map(route, "drive_ros2")
    cal = json.loads((folder / "map.json").read_text())["calibration"]
    assert cal["calibrated"] and cal["target_precision"] == 0.99
    # the other recordings with ground truth against the map: the ROS 1 bag by GPS, the video
    # (no GPS) by its equal length, and any an earlier test of this module ingested
    assert {"drive", "drive_ros1"} <= set(cal["queries"]) and "drive_ros2" not in cal["queries"]
    # a hand count: queries by falling top-1 score; the threshold is the lowest score whose
    # accepted queries are still right 99 % of the time
    cfg, model, _ = load_adapted(route)
    r = dataset.load(route.dir, cfg.data.match, cfg.data.window, cfg.data.radius_m)
    rows = evaluate(
        model, r, r.traversal("drive_ros2"), cut_blocks(r, cfg.data, cal["queries"], "test"), extract_options(cfg), search_options(cfg), sequence_options(cfg)
    ).per_query
    for mode, score, correct in (("single-frame", "top_scores", "top_correct"), (cfg.eval.sequence.method, "seq_top_scores", "seq_top_correct")):
        pairs = sorted(((s[0], bool(c[0])) for s, c in zip(rows[score], rows[correct])), key=lambda p: -p[0])
        best = None
        for i, (s, _) in enumerate(pairs):
            accepted = [c for t, c in pairs if t >= s]
            if sum(accepted) / len(accepted) >= 0.99 and (i + 1 == len(pairs) or pairs[i + 1][0] < s):
                best = s
        assert (cal[mode] is None) == (best is None)
        if best is not None:
            assert cal[mode]["threshold"] == pytest.approx(best) and cal[mode]["precision"] >= 0.99
    # localisation says per match whether it clears the threshold, and at which
    loc = Localizer(route.dir, map="drive_ros2")
    frame = route.traversals_dir / "drive_ros1" / "frames" / "000003.jpg"
    for m in loc.localize([frame])[0] + loc.step(frame):
        mode = "single-frame" if "similarity" not in m else cfg.eval.sequence.method
        if cal[mode] is None:
            assert "confident" not in m
        else:
            assert m["threshold"] == cal[mode]["threshold"] and m["confident"] == (m["score"] >= m["threshold"])


def test_without_ground_truth_no_threshold_is_calibrated(recordings, tmp_path):
    store = RouteStore(tmp_path / "routes", "alone")
    ingest(store, [recordings["video"]])
    assert adapt_route(store, None, TINY_ROUTE, promote=True).trained
    folder, _ = build_map(store, "drive")
    cal = json.loads((folder / "map.json").read_text())["calibration"]
    assert not cal["calibrated"] and "no other recording of route 'alone' has ground truth against 'drive'" in cal["why"]
    matches = localize(store, [store.traversals_dir / "drive" / "frames" / "000001.jpg"], k=2)["queries"][0]["matches"]
    assert all("confident" not in m and "threshold" not in m for m in matches)
