"""What an epoch is: one pass of the distillation pool whenever distillation runs, else one
pass of the retrieval pairs; the retrieval branch cycles alongside a distillation epoch."""

import numpy as np
import pytest

from adapt.cli import main
from adapt.commands import build
from adapt.commands.build import train_traversals
from adapt.config import load_config
from adapt.data.formats import FORMATS
from adapt.errors import ConfigError
from adapt.training.distributed import World
from adapt.training.plan import TrainFrames
from tests.conftest import write_generic_traversal
from tests.training.conftest import train_args


def planner(route_root, *extra):
    cfg = load_config(None, [f"data.root={route_root}", "train.batch_ret=4", "train.batch_dist=2", "infonce.pos_window=1", "train.distill=dino", *extra])
    route = FORMATS["generic"](route_root, match="index", window=1, radius_m=1.0)
    return build.build_plan_maker(cfg, TrainFrames(train_traversals(route, cfg)), World())


def test_a_distillation_epoch_is_one_pass_of_its_pool_in_every_regime(train_route):
    p = planner(train_route)
    frames = 3 * 24  # train blocks of the three 40-frame traversals
    assert p.steps(retrieval=False, distill=True) == p.steps(retrieval=True, distill=True) == frames // 2
    assert 0 < p.steps(retrieval=True, distill=False) == len(p.sampler) < frames // 2


def test_the_retrieval_branch_cycles_through_its_pairs_over_a_distillation_epoch(train_route):
    p = planner(train_route)
    n = p.steps(retrieval=True, distill=True)
    plan = p.plan(0, 0, retrieval=True, distill=True)
    assert len(plan.retrieval) == len(plan.distill) == n
    assert all(len(batch) == 4 for batch in plan.retrieval)
    one_pass = len(p.sampler)
    # each pass pairs differently, and is a pure function of (seed, stage, epoch)
    assert plan.retrieval[:one_pass] != plan.retrieval[one_pass : 2 * one_pass]
    assert p.plan(0, 0, retrieval=True, distill=True).retrieval == plan.retrieval
    assert p.plan(0, 1, retrieval=True, distill=True).retrieval != plan.retrieval


def test_steps_per_epoch_caps_every_regime(train_route):
    p = planner(train_route, "train.steps_per_epoch=5")
    assert {p.steps(r, d) for r, d in ((True, True), (False, True), (True, False))} == {5}


def test_clip_strides_in_seconds_or_metres_resolve_on_the_train_blocks(train_route, tmp_path):
    """train_route's frames are 0.1 s and 10 m apart: 0.3 s is 3 frames, 20 m 2 frames."""
    clips = ["train.distill=temporal_dino", "train.regime=backbone", "video.clip_len=3"]
    for extra, stride in (([], 1), (["video.clip_stride_s=0.3"], 3), (["video.clip_stride_m=20"], 2)):
        pool = planner(train_route, *clips, *extra).pool
        assert np.all(np.diff(pool, axis=1) == stride) and len(pool) == 3 * (24 - 2 * stride)
    # traversals without poses.csv have neither clock nor positions: an error only where clips are drawn
    blind = tmp_path / "blind"
    for seed, name in enumerate(["day", "night"]):
        write_generic_traversal(blind / name, 20, seed, poses=False)
    with pytest.raises(ConfigError, match="video.clip_stride_s=0.3: traversal 'day' has no timestamps"):
        planner(blind, *clips, "video.clip_stride_s=0.3")
    assert np.all(np.diff(planner(blind, *clips[:1], "train.regime=head", "video.clip_stride_s=0.3").pool, axis=1) == 1)


def test_train_refuses_a_pos_window_as_long_as_its_train_blocks_in_one_line(train_route, tmp_path, capsys):
    # 40-frame traversals: train blocks of 24 frames, ids 0..23
    args = train_args(train_route, tmp_path / "runs", "wide", "train.regime=head", "head.name=salad", "infonce.pos_window=23")
    assert main(["train", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "Traceback" not in "\n".join(err)
    assert err[-1].startswith("adapt: error: infonce.pos_window=23: the train block of traversal 'day' spans 23 frame ids (0..23)")
    assert planner(train_route, "train.regime=head", "infonce.pos_window=22").steps(retrieval=True, distill=False) > 0
