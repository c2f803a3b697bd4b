"""Evaluation along the route: sequence recall beside single-frame recall, the confidence of
each, and the refusals."""

import json

import numpy as np
import pandas as pd
import pytest

from adapt.cli import main
from adapt.commands.build import build_route, select_traversals
from adapt.config import load_config
from adapt.errors import DataError
from adapt.evaluation.evaluate import SequenceOptions, check_temporal_order, evaluate, match_along_route
from adapt.evaluation.extract import ExtractOptions
from adapt.evaluation.sequence import SequenceSettings, build_matcher
from adapt.models.heads.pooling import MeanHead
from adapt.models.vpr import VPRModel
from tests.conftest import TINY_MODEL
from tests.evaluation.test_evaluate import eval_args


def test_sequence_recall_beside_single_frame_and_l1_reproduces_it(generic_route, tmp_path, capsys):
    plain = ["eval.sequence.method=windowed", "eval.sequence.length=1", "eval.sequence.contrast=false", "eval.split=all"]
    assert main(eval_args(generic_route, tmp_path, "name=l1", "head.name=gem", *plain)) == 0
    out = capsys.readouterr().out
    assert "day_offset -> day, sequence (windowed, L 1): R@1 " in out
    m = json.loads((tmp_path / "runs" / "l1" / "metrics.json").read_text())["queries"]
    for q in ("day_offset", "night"):
        # one frame, raw similarities: the sequence scores are the similarities themselves
        assert [m[q][f"seq R@{k}"] for k in (1, 5, 10)] == [m[q][f"R@{k}"] for k in (1, 5, 10)]
        assert m[q]["sequence"]["method"] == "windowed" and m[q]["sequence"]["length"] == 1
        for name in ("AUC-PR", "R@100%P", "R@99%P"):
            assert 0 <= m[q][name] <= 1 and 0 <= m[q][f"seq {name}"] <= 1
        assert m[q]["R@100%P"] <= m[q]["R@99%P"] <= m[q]["R@1"]
    rows = pd.read_json(tmp_path / "runs" / "l1" / "per_query.jsonl", lines=True)
    assert (rows["seq_top_correct"].map(lambda c: c[0]) == rows["top_correct"].map(lambda c: c[0])).all()
    assert {"seq_top_ids", "seq_top_scores"} <= set(rows.columns)
    # one precision-recall plot per run, single-frame and along the route per query traversal
    png = (tmp_path / "runs" / "l1" / "pr_curves.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 5000


def test_no_sequence_metrics_when_it_is_off(generic_route, tmp_path):
    assert main(eval_args(generic_route, tmp_path, "name=off", "eval.sequence.method=none")) == 0
    m = json.loads((tmp_path / "runs" / "off" / "metrics.json").read_text())["queries"]["night"]
    assert "sequence" not in m and "seq R@1" not in m and "AUC-PR" in m


def _route(generic_route):
    cfg = load_config(None, [f"data.root={generic_route}", *TINY_MODEL, "eval.split=all"])
    route = build_route(cfg.data)
    return route, *select_traversals(route, cfg.data, "all")


def test_a_query_traversal_out_of_temporal_order_is_refused(generic_route):
    route, database, queries = _route(generic_route)
    shuffled = queries[0].subset(np.array([0, 2, 1, *range(3, len(queries[0]))]))
    with pytest.raises(DataError, match=r"traversal 'day_offset': frame .*000001.jpg comes after .*000002.jpg but was taken before it"):
        check_temporal_order(shuffled)
    model = VPRModel(*_tiny_backbone_and_head())
    with pytest.raises(DataError, match="sequence matching needs frames in the order they were taken"):
        evaluate(model, route, database, [shuffled], ExtractOptions((32, 32), precision="fp32"), sequence=SequenceOptions("windowed"))


def _tiny_backbone_and_head():
    from adapt.commands.build import build_backbone

    backbone, _ = build_backbone(load_config(None, TINY_MODEL).model)
    return backbone, MeanHead(backbone.embed_dim)


def test_a_gap_in_the_frames_starts_a_new_stream(generic_route):
    _, _, queries = _route(generic_route)
    gapped = queries[0].subset(np.array([0, 1, 2, 3, 10, 11, 12]))
    sims = np.random.default_rng(0).uniform(-1, 1, (7, 30))
    options = SequenceOptions("windowed", SequenceSettings(length=3))
    got = match_along_route(gapped, sims, options)
    matcher = build_matcher("windowed", 30, length=3)
    np.testing.assert_allclose(got[:4], matcher.match(sims[:4]))
    np.testing.assert_allclose(got[4:], matcher.match(sims[4:]))
