"""One validation layer: every constrained config value is checked at load (or, for what only
the built backbone knows, at build) and a bad one ends in a one-line ConfigError naming the key."""

import dataclasses
import functools
import math
import typing
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from adapt.cli import main
from adapt.config import Config, default_name, load_config
from adapt.errors import ConfigError
from adapt.training.monitor import monitor_heads
from adapt.utils.fields import validate


def constrained_fields(cls=Config, prefix=""):
    """(key, type, checks) of every field that declares a rule, through the nested sections."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from constrained_fields(hints[f.name], f"{prefix}{f.name}.")
        elif f.metadata.get("checks"):
            yield f"{prefix}{f.name}", hints[f.name], f.metadata["checks"], f.default


FIELDS = list(constrained_fields())
REGISTERED = {"pretrain.monitor_heads"}
KEYS = [key for key, *_ in FIELDS]

EDGE_INTS = [-(2**63), -(10**20), -2, -1, 0, 1, 2, 3, 14, 16, 47, 48, 49, 1000, 10**6, 10**6 + 1, 2**32, 10**20]
HOSTILE_NAMES = ["", ".", "..", "../x", "/abs", "a/b", ".hidden", "-flag", "a" * 201]
EDGE_FLOATS = [-math.inf, -1e300, -1.0, -1e-9, 0.0, 1e-9, 0.5, 1.0, 1.0000001, 2.0, 1e300, math.inf, math.nan]


def scalars(tp):
    if tp is str:  # the str fields with rules are folder names: paths and hidden names must fail
        return st.one_of(st.sampled_from(HOSTILE_NAMES), st.text(alphabet="abz_./-", max_size=6))
    if tp is int:
        return st.one_of(st.sampled_from(EDGE_INTS), st.integers(), st.integers(-5, 300))
    return st.one_of(st.sampled_from(EDGE_FLOATS), st.floats(), st.floats(-2, 2))


def values(tp):
    """Values of ``tp``'s shape, hostile ones included (empty, huge, negative, nan, inf)."""
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if args[-1] is Ellipsis:
            return st.lists(scalars(args[0]), max_size=4).map(tuple)
        return st.tuples(*map(scalars, args))
    return scalars(tp)


def passes(checks, value) -> bool:
    return all(all(c.ok(v) for v in value) if c.items else c.ok(value) for c in checks)


def finite(value) -> bool:
    return all(isinstance(v, str) or math.isfinite(v) for v in (value if isinstance(value, tuple) else (value,)))


def spelled(value) -> str:
    """The command-line spelling: repr of floats (1e-05, nan, inf) goes through the float parser."""
    if isinstance(value, tuple):  # list items are YAML: quoted, so '' stays an empty name
        return "[" + ",".join(f"'{v}'" if isinstance(v, str) else spelled(v) for v in value) + "]"
    return value if isinstance(value, str) else repr(value)


def consistent(key: str, value) -> bool:
    """Whether ``value`` also passes its section's own cross-field rule (``cross_check``), the
    section's other fields at their defaults."""
    section, _, leaf = key.rpartition(".")
    node = functools.reduce(getattr, section.split("."), Config()) if section else None
    if not hasattr(node, "cross_check"):
        return True
    return dataclasses.replace(node, **{leaf: value}).cross_check() is None


def assert_one_line_naming(e: ConfigError, key: str):
    msg = str(e)
    assert "\n" not in msg and key in msg, msg


@pytest.mark.parametrize("key, tp, checks, default", FIELDS, ids=KEYS)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(data=st.data())
def test_invalid_values_are_one_line_config_errors(key, tp, checks, default, data):
    value = data.draw(values(tp).filter(lambda v: not (finite(v) and passes(checks, v))), label=key)
    with pytest.raises(ConfigError) as e:
        load_config(None, [f"{key}={spelled(value)}"])
    assert_one_line_naming(e.value, key)


@pytest.mark.parametrize("key, tp, checks, default", FIELDS, ids=KEYS)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(data=st.data())
def test_valid_values_load_unchanged(key, tp, checks, default, data):
    # registry names are valid only as one of the registry's names (checked at load)
    drawn = st.lists(st.sampled_from(monitor_heads()), min_size=1, max_size=3).map(tuple) if key in REGISTERED else values(tp)
    value = data.draw(drawn.filter(lambda v: finite(v) and passes(checks, v) and consistent(key, v)), label=key)
    cfg = load_config(None, [f"{key}={spelled(value)}"])
    got = functools.reduce(getattr, key.split("."), cfg)
    # an empty name is the default: the run names itself after its config
    assert got == (default_name(cfg) if (key, value) == ("name", "") else value)


@pytest.mark.parametrize("key, tp, checks, default", FIELDS, ids=KEYS)
def test_every_default_passes_its_rule(key, tp, checks, default):
    assert passes(checks, default), key


def test_defaults_validate():
    validate(Config())
    assert dataclasses.replace(load_config(), name="") == Config()


SHIPPED = sorted(p for p in (Path(__file__).resolve().parents[2] / "configs").rglob("*.yaml") if "grids" not in p.parts)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_configs_pass(path):
    validate(load_config(path))


# the issue's cases and their neighbours: override -> key the one-line error must name
BAD = [
    ("data.image_size=[0,0]", "data.image_size[0]"),
    ("data.image_size=[-16,224]", "data.image_size[0]"),
    ("data.crop_ratio=0", "data.crop_ratio"),
    ("data.crop_ratio=1.5", "data.crop_ratio"),
    ("data.radius_m=-1", "data.radius_m"),
    ("data.radius_m=0", "data.radius_m"),
    ("data.window=-1", "data.window"),
    ("data.splits=[0.5,0.5,0.5]", "data.splits"),
    ("data.splits=[1.5,-0.5,0]", "data.splits[1]"),
    ("data.guard=-2", "data.guard"),
    ("data.guard_m=-0.5", "data.guard_m"),
    ("data.queries=[]", "data.queries"),
    ("eval.batch_size=0", "eval.batch_size"),
    ("eval.recall_ks=[0]", "eval.recall_ks[0]"),
    ("eval.recall_ks=[]", "eval.recall_ks"),
    ("eval.ivf_lists=0", "eval.ivf_lists"),
    ("eval.pq_m=0", "eval.pq_m"),
    ("eval.num_workers=-1", "eval.num_workers"),
    ("eval.monitor_every=-5", "eval.monitor_every"),
    ("train.batch_dist=0", "train.batch_dist"),
    ("train.batch_ret=0", "train.batch_ret"),
    ("video.clip_len=0", "video.clip_len"),
    ("video.clip_stride=0", "video.clip_stride"),
    ("dino.out_dim=-1", "dino.out_dim"),
    ("train.epochs=100000000000000000000", "train.epochs"),
    ("train.epochs=1e20", "train.epochs"),
    ("train.epochs=-1", "train.epochs"),
    ("optim.lr=0", "optim.lr"),
    ("optim.lr=nan", "optim.lr"),
    ("optim.lr=inf", "optim.lr"),
    ("dino.ema_momentum=1.5", "dino.ema_momentum"),
    ("model.drop_path=1", "model.drop_path"),
    ("crops.global_scale=[0.8,0.4]", "crops.global_scale"),
    ("crops.local_scale=[0,0.4]", "crops.local_scale[0]"),
    ("crops.n_global=0", "crops.n_global"),
    ("infonce.pos_window=0", "infonce.pos_window"),
    ("infonce.temp=0", "infonce.temp"),
    ("dino.student_temp=-0.1", "dino.student_temp"),
    ("train.trainable_blocks=-2", "train.trainable_blocks"),
    ("video.dora_sinkhorn_eps=0", "video.dora_sinkhorn_eps"),
    ("model.depth=1000", "model.depth"),
    ("model.depth=-1", "model.depth"),
    ("head.salad.clusters=0", "head.salad.clusters"),
    ("head.salad.dropout=1", "head.salad.dropout"),
    ("head.salad.dustbin_min_share=1", "head.salad.dustbin_min_share"),
    ("head.salad.sinkhorn_reg=0", "head.salad.sinkhorn_reg"),
    ("head.gem.p=0", "head.gem.p"),
    ("pretrain.monitor_heads=[]", "pretrain.monitor_heads"),
    ("pretrain.monitor_size=[0,112]", "pretrain.monitor_size[0]"),
    ("seed=-1", "seed"),
    ("seed=4294967296", "seed"),
]

# rules that tie fields together: overrides -> key named, and the same values where the rule does not apply
CROP = ["crops.n_global=1", "crops.n_local=0"]
INCONSISTENT = [
    # a head's section is checked whichever head is chosen, as every field's range is
    (["head.name=salad", "head.crisalad.cross_heads=3"], "head.crisalad.cross_heads", ["head.crisalad.cross_heads=8"]),
    (
        ["train.regime=backbone", "video.clip_len=1"],
        "video.clip_len",
        ["train.regime=backbone", "train.distill=dora", "video.clip_len=1"],
    ),
    (
        ["train.regime=joint", "train.distill=dino", *CROP],
        "crops.n_global",
        ["train.regime=head", "train.distill=dino", *CROP],
    ),
    (
        ["train.regime=backbone", "train.epochs=3", "dino.warmup_teacher_temp_epochs=5"],
        "dino.warmup_teacher_temp_epochs",
        ["train.epochs=3", "dino.warmup_teacher_temp_epochs=5"],
    ),
    (
        ["train.regime=two_stage", "train.head_epochs=2", "dino.warmup_teacher_temp_epochs=3"],
        "train.head_epochs",
        ["train.regime=joint", "train.head_epochs=2", "dino.warmup_teacher_temp_epochs=3"],
    ),
    (
        ["train.regime=joint", "train.epochs=1000000", "train.steps_per_epoch=1000000"],
        "train.steps_per_epoch",
        ["train.regime=joint", "train.epochs=10", "train.steps_per_epoch=1000000"],
    ),
]


@pytest.mark.parametrize("override, key", BAD, ids=[o for o, _ in BAD])
def test_issue_cases_exit_2_with_one_line(override, key, capsys):
    assert main(["config", "show", override]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and "Traceback" not in err[0], err


@pytest.mark.parametrize("overrides, key, fine", INCONSISTENT, ids=[k for _, k, _ in INCONSISTENT])
def test_cross_field_rules(overrides, key, fine):
    with pytest.raises(ConfigError) as e:
        load_config(None, overrides)
    assert_one_line_naming(e.value, key)
    load_config(None, fine)


def test_bad_values_in_a_yaml_file_name_the_key(tmp_path):
    (tmp_path / "c.yaml").write_text("train:\n  batch_dist: 0\n")
    with pytest.raises(ConfigError, match=r"^train.batch_dist=0: must be >= 1$"):
        load_config(tmp_path / "c.yaml")


def tiny(*overrides):
    return load_config(None, ["model.weights=none", "model.depth=2", "data.image_size=[32,32]", *overrides])


@pytest.mark.parametrize("size", ["[63,64]", "[64,63]", "[8,8]", "[17,32]"])
def test_image_size_must_be_whole_patches(size):
    from adapt.commands.build import build_model

    with pytest.raises(ConfigError) as e:
        build_model(tiny(f"data.image_size={size}"))
    assert_one_line_naming(e.value, "data.image_size")
    assert "patch size 16" in str(e.value)


@pytest.mark.parametrize("key, size", [("crops.global_size", 63), ("crops.local_size", 40), ("crops.global_size", 8)])
def test_crop_sizes_must_be_whole_patches_when_distilling(key, size):
    from adapt.commands.build import build_model, build_student

    cfg = tiny(f"{key}={size}")
    model, _ = build_model(cfg)
    build_student(cfg, model, distill=False)  # no crops without distillation
    with pytest.raises(ConfigError) as e:
        build_student(cfg, model, distill=True)
    assert_one_line_naming(e.value, key)


def test_monitor_size_must_be_whole_patches():
    from adapt.commands.build import build_backbone, build_monitor

    cfg = tiny("pretrain.monitor_size=[100,112]")
    backbone, _ = build_backbone(cfg.model)
    with pytest.raises(ConfigError) as e:
        build_monitor(cfg, backbone, "cpu")
    assert_one_line_naming(e.value, "pretrain.monitor_size")


@pytest.mark.parametrize("n", [1, 9, 255])
def test_ivfpq_on_a_small_map_names_the_key_and_size(n):
    from adapt.evaluation.search import build_index

    db = np.random.default_rng(0).standard_normal((n, 64)).astype(np.float32)
    with pytest.raises(ConfigError) as e:
        build_index(db, "ivfpq", pq_m=8)
    assert_one_line_naming(e.value, "eval.index=ivfpq")
    assert f"{n} descriptors" in str(e.value)
    build_index(db, "ivf")  # the suggested fallbacks work at that size
    build_index(db, "flat")
