import dataclasses
import re
import typing

import pytest
import yaml

from adapt.cli import main
from adapt.config import MOVED, Config, load_config, to_yaml
from adapt.config.schema import MAX_IMAGE_SIDE, MAX_RETRIEVED
from adapt.errors import ConfigError
from adapt.utils.fields import INT_MAX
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
    # the valid names are the registry's, so that adding a head is its own file and its tests
    from adapt.models.heads import HEADS

    assert err == [f"adapt: error: head.name: unknown name 'saladd' (did you mean 'salad'?); valid: {', '.join(sorted(HEADS))}"]
    assert {"cls", "crisalad", "gem", "mean", "netvlad", "salad", "vlad"} <= set(HEADS)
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


NOT_FILE_NAMES = [
    ("5", "_base_ must be a file name or a list of file names, got 5"),
    ("null", "_base_ must be a file name or a list of file names, got None"),
    ("{a: 1}", "_base_ must be a file name or a list of file names, got {'a': 1}"),
    ("[null]", "_base_[0] must be a file name, got None"),
    ("[base.yaml, 3]", "_base_[1] must be a file name, got 3"),
    ("[[base.yaml]]", "_base_[0] must be a file name, got ['base.yaml']"),
    ("''", "_base_ must be a file name, got ''"),
    ('"a\\0b.yaml"', "_base_ must be a file name, got 'a\\x00b.yaml'"),
]


@pytest.mark.parametrize("value, message", NOT_FILE_NAMES, ids=[v for v, _ in NOT_FILE_NAMES])
def test_a_base_that_is_no_file_name_fails_naming_the_file_and_value(value, message, tmp_path, capsys):
    (tmp_path / "base.yaml").write_text("seed: 1\n")
    child = tmp_path / "child.yaml"
    child.write_text(f"_base_: {value}\n")
    with pytest.raises(ConfigError) as e:
        load_config(child)
    assert str(e.value) == f"{child.resolve()}: {message}"
    assert main(["config", "show", str(child)]) == 2
    assert capsys.readouterr().err.splitlines() == [f"adapt: error: {child.resolve()}: {message}"]


# the first bytes of a PNG: 0x89 starts no UTF-8 character
BINARY = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe"


def test_a_binary_file_as_config_or_base_fails_naming_it(tmp_path, capsys):
    logo = tmp_path / "logo.png"
    logo.write_bytes(BINARY)
    (tmp_path / "child.yaml").write_text("_base_: logo.png\n")
    (tmp_path / "list.yaml").write_text("_base_: [ok.yaml, logo.png]\n")
    (tmp_path / "ok.yaml").write_text("seed: 2\n")
    message = f"{logo.resolve()}: not a YAML file (not UTF-8 text: byte 0x89 at offset 0)"
    for path in (logo, tmp_path / "child.yaml", tmp_path / "list.yaml"):
        with pytest.raises(ConfigError) as e:
            load_config(path)
        assert str(e.value) == message
        assert main(["config", "show", str(path)]) == 2
        assert capsys.readouterr().err.splitlines() == [f"adapt: error: {message}"]
    # text that turns binary later names the offset of its first bad byte
    (tmp_path / "late.yaml").write_bytes(b"seed: 1\n\xff\n")
    with pytest.raises(ConfigError, match=r"late.yaml: not a YAML file \(not UTF-8 text: byte 0xff at offset 8\)$"):
        load_config(tmp_path / "late.yaml")


def test_config_files_are_read_as_utf8_with_or_without_a_bom(tmp_path):
    (tmp_path / "bom.yaml").write_bytes(b"\xef\xbb\xbfseed: 3\n")
    (tmp_path / "accented.yaml").write_bytes("data:\n  root: data/caf\u00e9\n".encode())
    assert load_config(tmp_path / "bom.yaml").seed == 3
    assert load_config(tmp_path / "accented.yaml").data.root == "data/caf\u00e9"


def test_a_folder_as_config_or_base_fails_naming_it(tmp_path):
    (tmp_path / "child.yaml").write_text("_base_: .\n")
    for path in (tmp_path, tmp_path / "child.yaml"):
        with pytest.raises(ConfigError) as e:
            load_config(path)
        assert str(e.value) == f"config file {tmp_path.resolve()} is a folder, not a YAML file"


def test_grid_files_read_through_the_same_checks(tmp_path):
    from adapt.commands.grid.spec import load_grid

    (tmp_path / "logo.png").write_bytes(BINARY)
    axes = "axes:\n  s:\n    key: seed\n    values: [1]\n"
    (tmp_path / "binary_base.yaml").write_text("base: logo.png\n" + axes)
    (tmp_path / "grid.yaml").write_bytes(BINARY)
    binary = f"{(tmp_path / 'logo.png').resolve()}: not a YAML file (not UTF-8 text: byte 0x89 at offset 0)"
    with pytest.raises(ConfigError) as e:
        load_grid(tmp_path / "binary_base.yaml")
    assert str(e.value) == f"{tmp_path / 'binary_base.yaml'}: cell s1: {binary}"
    with pytest.raises(ConfigError) as e:
        load_grid(tmp_path / "grid.yaml")
    assert str(e.value) == f"{tmp_path / 'grid.yaml'}: not a YAML file (not UTF-8 text: byte 0x89 at offset 0)"
    for base in ("5", "[null]"):
        (tmp_path / "odd_base.yaml").write_text(f"base: {base}\n" + axes)
        with pytest.raises(ConfigError, match=r"odd_base.yaml: base: config file not found"):
            load_grid(tmp_path / "odd_base.yaml")


def int_fields(cls=Config, prefix=""):
    """(key, type) of every int and tuple-of-int field, through the nested sections (the heads'
    own sections included)."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            yield from int_fields(tp, f"{prefix}{f.name}.")
        elif tp is int or (typing.get_origin(tp) is tuple and int in typing.get_args(tp)):
            yield f"{prefix}{f.name}", tp


INT_FIELDS = list(int_fields())


# fields whose rule takes more than INT_MAX on purpose, and the first value they refuse
WIDER = {"seed": 2**32}  # numpy's and torch's seeds take 32 unsigned bits


def too_big(key: str, tp) -> tuple[int, str]:
    """The first value past the field's range in the first int slot of its shape (small ints
    elsewhere), and its command-line spelling."""
    big = WIDER.get(key, INT_MAX + 1)
    if tp is int:
        return big, str(big)
    args = typing.get_args(tp)
    rest = [] if args[-1] is Ellipsis else ["64"] * (len(args) - 1)
    return big, f"[{','.join([str(big), *rest])}]"


def test_every_int_field_is_found():
    keys = {k for k, _ in INT_FIELDS}
    assert {"data.image_size", "crops.global_size", "train.batch_ret", "train.steps_per_epoch", "eval.recall_ks", "head.salad.clusters"} <= keys
    assert len(keys) > 40


@pytest.mark.parametrize("key, tp", INT_FIELDS, ids=[k for k, _ in INT_FIELDS])
def test_an_int_past_what_c_takes_is_refused_naming_the_key(key, tp, tmp_path):
    # sizes, counts and steps go to PIL, torch and faiss as 32-bit ints: past 2**31 - 1 they
    # raised OverflowError deep inside a run
    big, spelled = too_big(key, tp)
    with pytest.raises(ConfigError) as e:
        load_config(None, [f"{key}={spelled}"])
    slot = f"{key}[0]" if tp is not int else key
    assert str(e.value).startswith(f"{slot}={big}: must be ") and "\n" not in str(e.value)
    # the same number in a YAML file fails the same way
    *sections, leaf = key.split(".")
    text = "".join(f"{'  ' * i}{s}:\n" for i, s in enumerate(sections)) + f"{'  ' * len(sections)}{leaf}: {spelled}\n"
    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(ConfigError, match=rf"^{re.escape(slot)}={big}: must be "):
        load_config(tmp_path / "c.yaml")


def test_the_issue_image_size_is_one_line_and_image_sides_stop_at_max_image_side(capsys):
    assert main(["config", "show", "data.image_size=[2147483648,64]"]) == 2
    assert capsys.readouterr().err.splitlines() == [f"adapt: error: data.image_size[0]=2147483648: must be in [1, {MAX_IMAGE_SIDE}]"]
    for key in ("data.image_size=[8192,64]", "pretrain.monitor_size=[64,8192]", "crops.global_size=8192", "crops.local_size=8192"):
        load_config(None, [key])
    for key, slot in (
        ("data.image_size=[8193,64]", "data.image_size[0]"),
        ("pretrain.monitor_size=[64,8193]", "pretrain.monitor_size[1]"),
        ("crops.local_size=8193", "crops.local_size"),
    ):
        with pytest.raises(ConfigError, match=rf"^{re.escape(slot)}=8193: must be in \[1, {MAX_IMAGE_SIDE}\]$"):
            load_config(None, [key])


def test_counts_take_int_max_itself():
    cfg = load_config(None, [f"train.batch_ret={INT_MAX}", f"train.checkpoint_every={INT_MAX}", f"head.salad.clusters={INT_MAX}"])
    assert (cfg.train.batch_ret, cfg.train.checkpoint_every, cfg.head.salad.clusters) == (INT_MAX, INT_MAX, INT_MAX)
    with pytest.raises(ConfigError) as e:
        load_config(None, [f"train.batch_ret={INT_MAX + 1}"])
    assert str(e.value) == f"train.batch_ret={INT_MAX + 1}: must be <= {INT_MAX} (2**31 - 1, the largest size or count torch, faiss and PIL take)"


def test_retrievals_per_query_stop_at_max_retrieved(capsys):
    # the search holds K retrievals per query however small the map: K = 2**31 - 1 asked numpy
    # for 240 GiB on a 30-frame map
    cfg = load_config(None, [f"eval.recall_ks=[1,{MAX_RETRIEVED}]", f"eval.save_top_k={MAX_RETRIEVED}"])
    assert (cfg.eval.recall_ks, cfg.eval.save_top_k) == ((1, MAX_RETRIEVED), MAX_RETRIEVED)
    for override, slot in ((f"eval.recall_ks=[1,{MAX_RETRIEVED + 1}]", "eval.recall_ks[1]"), (f"eval.save_top_k={MAX_RETRIEVED + 1}", "eval.save_top_k")):
        assert main(["config", "show", override]) == 2
        assert capsys.readouterr().err.splitlines() == [f"adapt: error: {slot}={MAX_RETRIEVED + 1}: must be in [{1 if 'ks' in slot else 0}, {MAX_RETRIEVED}]"]
