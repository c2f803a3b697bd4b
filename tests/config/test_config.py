import dataclasses
import re

import pytest
import yaml

from adapt.cli import main
from adapt.config import MOVED, Config, load_config, to_yaml
from adapt.errors import ConfigError
from adapt.utils.paths import REPO_ROOT


def test_defaults_are_frozen():
    cfg = load_config()
    assert dataclasses.replace(cfg, name="") == Config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 3


def test_default_run_names_differ_per_config_and_repeat_for_the_same(tmp_path):
    (tmp_path / "gardens point.yaml").write_text("data:\n  root: x/gardens_point_walking\n")
    named = {
        "file": load_config(tmp_path / "gardens point.yaml").name,
        "no file": load_config(None, ["data.root=../data/corridor"]).name,
        "override": load_config(None, ["data.root=../data/corridor", "head.name=salad"]).name,
        "regime": load_config(None, ["data.root=../data/corridor", "train.regime=joint"]).name,
        "seed": load_config(None, ["data.root=../data/corridor", "seed=1"]).name,
    }
    assert named["file"].startswith("gardens_point-gem-")
    assert named["no file"].startswith("corridor-gem-") and named["override"].startswith("corridor-salad-")
    assert named["regime"].startswith("corridor-gem-joint-")
    assert len(set(named.values())) == len(named)
    assert all(re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*-[0-9a-f]{6}", n) for n in named.values())
    # an identical rerun lands in the same dir, wherever its out_dir is; an explicit name stays
    assert load_config(None, ["data.root=../data/corridor", "out_dir=elsewhere"]).name == named["no file"]
    assert load_config(None, ["data.root=../data/corridor", "name=mine"]).name == "mine"
    # the saved config names its run: --resume and a reload find the same dir
    saved = tmp_path / "config.yaml"
    saved.write_text(to_yaml(load_config(None, ["data.root=../data/corridor"])))
    assert load_config(saved).name == named["no file"]


@pytest.mark.parametrize(
    "override, suggestion",
    [
        ("nmae=x", "'name'"),
        ("trian.lr=1", "'train'"),
        ("data.windw=2", "'data.window'"),
        ("train.batch_rt=4", "'train.batch_ret'"),
        ("head.clustrs=8", "'head.salad.clusters'"),
        ("head.salad.clustrs=8", "'head.salad.clusters'"),
        ("optim.warmup_epoch=1", "'optim.warmup_epochs'"),
        ("pretrain.monitor_evry=3", "'pretrain.monitor_every'"),
    ],
)
def test_an_unknown_key_gets_a_suggestion_at_every_level(override, suggestion):
    with pytest.raises(ConfigError) as e:
        load_config(None, [override])
    message = str(e.value)
    assert f"did you mean {suggestion}?" in message and "\n" not in message and "valid keys of" in message


@pytest.mark.parametrize(
    "override, message",
    [
        ("head.name=salda", "head.name: unknown name 'salda' (did you mean 'salad'?); valid: cls, crisalad, gem"),
        ("head.name=zzz", "head.name: unknown name 'zzz'; valid: cls, crisalad, gem"),
        ("data.format=generc", "data.format: unknown name 'generc' (did you mean 'generic'?)"),
        ("pretrain.monitor_heads=[gem,clss]", "pretrain.monitor_heads: unknown name 'clss' (did you mean 'cls'?)"),
    ],
)
def test_registry_names_are_checked_at_load_before_any_model_is_built(override, message, monkeypatch):
    import adapt.commands.build.model

    def no_build(*a, **k):
        raise AssertionError("a backbone was built")

    monkeypatch.setattr(adapt.commands.build.model, "build_backbone", no_build)
    with pytest.raises(ConfigError) as e:
        load_config(None, [override])
    assert message in str(e.value)


def test_train_with_an_unknown_head_fails_in_one_line_before_the_backbone(tmp_path, capsys, monkeypatch):
    import adapt.commands.build.model

    monkeypatch.setattr(adapt.commands.build.model, "build_backbone", lambda *a, **k: (_ for _ in ()).throw(AssertionError("built")))
    assert main(["train", f"out_dir={tmp_path}", "head.name=saladd"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["adapt: error: head.name: unknown name 'saladd' (did you mean 'salad'?); valid: cls, crisalad, gem, mean, netvlad, salad, vlad"]
    assert not any(tmp_path.iterdir())


def test_base_inheritance_and_overrides(tmp_path):
    (tmp_path / "base.yaml").write_text("seed: 5\ndata:\n  window: 2\n  root: base_root\n")
    (tmp_path / "child.yaml").write_text("_base_: base.yaml\ndata:\n  window: 4\n")
    cfg = load_config(tmp_path / "child.yaml", ["data.queries=a,b", "eval.recall_ks=[1,20]", "data.image_size=[64,96]"])
    assert cfg.seed == 5 and cfg.data.root == "base_root" and cfg.data.window == 4
    assert cfg.data.queries == ("a", "b")
    assert cfg.eval.recall_ks == (1, 20)
    assert cfg.data.image_size == (64, 96)


def test_string_overrides_stay_strings():
    cfg = load_config(None, ["model.weights=none", "name=123"])
    assert cfg.model.weights == "none" and cfg.name == "123"


def test_unknown_key_lists_valid_keys(tmp_path):
    (tmp_path / "c.yaml").write_text("data:\n  windw: 2\n")
    with pytest.raises(ConfigError, match=r"unknown key 'data.windw'.*valid keys of data: format, root"):
        load_config(tmp_path / "c.yaml")
    with pytest.raises(ConfigError, match="unknown key 'nope'"):
        load_config(None, ["nope=1"])


@pytest.mark.parametrize(
    "override, message",
    [
        ("data.window=two", "data.window: expected int, got 'two'"),
        ("data.window=1.5", "data.window: expected int, got 1.5"),
        ("data.radius_m=far", "data.radius_m: expected float"),
        ("data.match=nearest", "data.match: expected one of auto | index | radius | gt, got 'nearest'"),
        ("data.image_size=[1,2,3]", "data.image_size: expected list"),
        ("head.gem.learn_p=3", "head.gem.learn_p: expected bool, got 3"),
        ("data=3", "data: expected a section"),
    ],
)
def test_wrong_types_name_key_type_and_value(override, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("|", r"\|")):
        load_config(None, [override])


def test_clip_strides_in_seconds_and_metres_exclude_each_other():
    assert load_config(None, ["video.clip_stride_s=2"]).video.clip_stride_s == 2.0
    for over, message in (
        (["video.clip_stride_s=2", "video.clip_stride_m=15"], "video.clip_stride_s=2, clip_stride_m=15: set one of the two (0 is off)"),
        (["video.clip_stride_m=15", "video.clip_stride=4"], "video.clip_stride=4: leave it at 1 when clip_stride_m sets the stride"),
        (["video.clip_stride_s=-1"], "video.clip_stride_s=-1.0: must be >= 0"),
    ):
        with pytest.raises(ConfigError) as err:
            load_config(None, over)
        assert str(err.value) == message
    # the default is the frame stride, as before the two keys
    v = load_config(None, []).video
    assert (v.clip_stride, v.clip_stride_s, v.clip_stride_m) == (1, 0.0, 0.0)


def test_base_cycle_and_missing_file(tmp_path):
    (tmp_path / "a.yaml").write_text("_base_: b.yaml\n")
    (tmp_path / "b.yaml").write_text("_base_: a.yaml\n")
    with pytest.raises(ConfigError, match="cycle"):
        load_config(tmp_path / "a.yaml")
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "missing.yaml")


def test_yaml_round_trip():
    cfg = load_config(None, ["data.queries=x", "seed=7"])
    assert yaml.safe_load(to_yaml(cfg))["data"]["queries"] == ["x"]


def test_config_show_cli(tmp_path, capsys):
    (tmp_path / "c.yaml").write_text("name: shown\n")
    assert main(["config", "show", str(tmp_path / "c.yaml"), "data.window=9"]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["name"] == "shown" and shown["data"]["window"] == 9
    assert main(["config", "show", "data.bogus=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown key 'data.bogus'" in err[0]


def test_every_shipped_config_resolves():
    root = REPO_ROOT / "configs"
    configs = sorted(p for p in root.rglob("*.yaml") if "grids" not in p.parts)  # grids: tests/commands/grid/test_grid.py
    assert configs
    for path in configs:
        load_config(path)


# spellings float() takes; YAML 1.1 reads the ones without a dot or a signed exponent as strings
FLOAT_SPELLINGS = [
    ("1e-4", 1e-4),
    ("1E-4", 1e-4),
    ("1.e-4", 1e-4),
    ("1.0e-4", 1e-4),
    ("1e+4", 1e4),
    ("1e4", 1e4),
    (".5", 0.5),
    ("5.", 5.0),
    ("-2e-3", -2e-3),
    ("+3", 3.0),
    ("7", 7.0),
    ("0", 0.0),
    ("-0.0", 0.0),
    ("1_000.5", 1000.5),
    (" 2e1 ", 20.0),
]


@pytest.mark.parametrize("spelling, value", FLOAT_SPELLINGS)
def test_float_fields_take_every_python_float(spelling, value, tmp_path):
    assert load_config(None, [f"head.salad.dustbin_init={spelling}"]).head.salad.dustbin_init == value
    (tmp_path / "c.yaml").write_text(f"head:\n  salad:\n    dustbin_init: {spelling}\n")
    assert load_config(tmp_path / "c.yaml").head.salad.dustbin_init == value


@pytest.mark.parametrize("spelling", ["1e-4", "1E-4", "1.e-4", "5e-4", ".001", "3e-05"])
def test_lr_as_ml_users_type_it(spelling, tmp_path):
    assert load_config(None, [f"optim.lr={spelling}"]).optim.lr == float(spelling)
    (tmp_path / "c.yaml").write_text(f"optim:\n  lr: {spelling}\n  min_lr: 1e-6\n")
    cfg = load_config(tmp_path / "c.yaml")
    assert (cfg.optim.lr, cfg.optim.min_lr) == (float(spelling), 1e-6)


def test_float_tuples_take_every_python_float():
    assert load_config(None, ["crops.global_scale=[4e-1,1]"]).crops.global_scale == (0.4, 1.0)
    assert load_config(None, ["crops.local_scale=5e-2,4E-1"]).crops.local_scale == (0.05, 0.4)
    # comma-separated items are parsed by their element type, as a YAML list's are
    assert load_config(None, ["data.image_size=64,96"]).data.image_size == (64, 96)


@pytest.mark.parametrize(
    "override, message",
    [
        ("optim.lr=nan", "optim.lr=nan: must be a finite number"),
        ("optim.lr=.nan", "optim.lr=nan: must be a finite number"),
        ("head.salad.dustbin_init=inf", "head.salad.dustbin_init=inf: must be a finite number"),
        ("head.salad.dustbin_init=-Infinity", "head.salad.dustbin_init=-inf: must be a finite number"),
        ("optim.lr=1e999", "optim.lr=inf: must be a finite number"),
        ("optim.lr=-1e-4", "optim.lr=-0.0001: must be > 0"),
        ("optim.lr=1e-4x", "optim.lr: expected float, got '1e-4x'"),
        ("optim.lr=1e", "optim.lr: expected float, got '1e'"),
        ("optim.lr=true", "optim.lr: expected float, got True"),
        ("optim.lr=[1e-4]", "optim.lr: expected float, got ['1e-4']"),
        ("train.epochs=1e3", "train.epochs: expected int, got '1e3'"),
        ("train.epochs=10.0", "train.epochs: expected int, got 10.0"),
        ("train.epochs=true", "train.epochs: expected int, got True"),
        ("train.epochs='5'", "train.epochs: expected int, got '5'"),
    ],
)
def test_float_parsing_rejects_what_is_not_a_finite_number(override, message):
    with pytest.raises(ConfigError) as e:
        load_config(None, [override])
    assert str(e.value) == message


YAML_NOT_NUMBERS = ["train.epochs: '5'", "train.epochs: 1e3", "train.epochs: true", "optim.lr: false", "optim.lr: .inf", "optim.lr: .nan", "optim.lr: 'fast'"]


@pytest.mark.parametrize("text", YAML_NOT_NUMBERS)
def test_yaml_file_numbers_are_not_strings_or_bools(text, tmp_path):
    section, entry = text.split(".", 1)
    (tmp_path / "c.yaml").write_text(f"{section}:\n  {entry}\n")
    with pytest.raises(ConfigError, match=f"^{text.split(':')[0]}"):
        load_config(tmp_path / "c.yaml")


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_flat_key_fails_naming_its_new_place(old, tmp_path):
    new = MOVED[old]
    with pytest.raises(ConfigError, match=rf"^'{re.escape(old)}' has moved to '{re.escape(new)}'"):
        load_config(None, [f"{old}=1"])
    section, key = old.split(".")
    (tmp_path / "old.yaml").write_text(f"{section}:\n  {key}: 1\n")
    with pytest.raises(ConfigError, match=rf"'{re.escape(old)}' has moved to '{re.escape(new)}'"):
        load_config(tmp_path / "old.yaml")


def test_every_new_place_is_a_key_of_the_schema():
    # MOVED names real keys: following its advice must load
    for new in set(MOVED.values()):
        node = Config()
        for part in new.split("."):
            assert hasattr(node, part), new
            node = getattr(node, part)


def test_the_split_sections_hold_what_the_flat_train_section_held():
    # the old 53-field train section is now train plus eight sections, none of them large
    sections = {
        f.name: len(dataclasses.fields(getattr(Config(), f.name))) for f in dataclasses.fields(Config) if dataclasses.is_dataclass(getattr(Config(), f.name))
    }
    assert {"train", "optim", "dino", "infonce", "crops", "video", "lowlight", "cache", "runtime"} <= set(sections)
    assert max(n for name, n in sections.items() if name != "head") <= 20
