"""What an epoch is: one pass of the distillation pool whenever distillation runs, else one
pass of the retrieval pairs; the retrieval branch cycles alongside a distillation epoch."""

from adapt.recipes import build
from adapt.config import load_config
from adapt.data.formats import FORMATS
from adapt.training.plan import TrainFrames
from adapt.training.distributed import World
from adapt.recipes.build import train_traversals


def planner(route_root, *extra):
    cfg = load_config(None, [f"data.root={route_root}", "train.batch_ret=4", "train.batch_dist=2", "infonce.pos_window=1",
                             "train.distill=dino", *extra])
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
