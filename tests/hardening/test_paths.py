"""Paths are confined: every user-given name is one folder name, and no command deletes,
replaces or writes outside its root, whatever name it is given."""

from __future__ import annotations

import json
import os

import pytest

from adapt.cli import main
from adapt.commands.grid import load_grid
from adapt.errors import ConfigError, DataError
from adapt.routes.store import RouteStore
from adapt.utils.confine import check_name, confined, remove_tree, replace_folder
from tests.conftest import place_image, write_image
from tests.hardening.conftest import tree_of

HOSTILE = ["..", "../x", "../../../escaped", "ABS", "sub/dir", "", ".", "a\x00b", "näme", " space", ".hidden", "x" * 201, "ok\n", "a\\b"]


@pytest.fixture
def box(tmp_path, monkeypatch):
    """An ingested route ``r`` (traversal ``day``) under ``box/a/b/routes``, a victim traversal
    beside it, a frames folder to ingest, run dirs ``box/a/b/runs``; the cwd is deep inside, so
    '../../../x' from any of them stays under tmp_path, where the snapshot sees it."""
    root = tmp_path / "box" / "a" / "b" / "routes"
    trav = root / "r" / "traversals" / "day"
    for i in range(3):
        write_image(trav / "frames" / f"{i:06d}.jpg", place_image(i, size=(16, 16)))
    (trav / "timestamps.csv").write_text("frame,t\n" + "".join(f"{i:06d}.jpg,{i}.0\n" for i in range(3)))
    (trav / "meta.json").write_text(json.dumps({"name": "day", "frames": 3}))
    victim = tmp_path / "box" / "victim" / "day"
    write_image(victim / "frames" / "000000.jpg", place_image(9, size=(16, 16)))
    (victim / "meta.json").write_text("{}")
    src = tmp_path / "box" / "src"
    for i in range(3):
        write_image(src / f"{i:06d}.jpg", place_image(i, size=(16, 16)))
    work = tmp_path / "box" / "a" / "b" / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    return {"root": str(root), "src": str(src), "out": str(tmp_path / "box" / "a" / "b" / "runs"), "abs": str(tmp_path / "abs" / "x")}


def _commands(box, name):
    root, src, out = ["--root", box["root"]], box["src"], box["out"]
    run = [f"out_dir={out}", f"name={name}", "data.root=" + box["root"]]
    return {
        "ingest --route": ["route", "ingest", src, "--route", name, *root],
        "ingest --name": ["route", "ingest", src, "--route", "r", "--name", name, *root],
        "adapt NAME": ["route", "adapt", name, *root],
        "map NAME": ["route", "map", name, "--traversal", "day", *root],
        "map --traversal": ["route", "map", "r", "--traversal", name, *root],
        "localize NAME": ["route", "localize", name, src, *root],
        "localize --map": ["route", "localize", "r", src, "--map", name, *root],
        "eval NAME": ["route", "eval", name, "--query", "day", "--database", "night", *root],
        "eval --query": ["route", "eval", "r", "--query", name, "--database", "day", *root],
        "eval --database": ["route", "eval", "r", "--query", "day", "--database", name, *root],
        "train name=": ["train", *run],
        "eval name=": ["eval", *run],
        "pretrain name=": ["pretrain", *run],
        "eval data.database=": ["eval", f"out_dir={out}", "data.root=" + box["root"], f"data.database={name}"],
        "eval data.queries=": ["eval", f"out_dir={out}", "data.root=" + box["root"], f"data.queries={name}"],
        "train train.traversals=": ["train", f"out_dir={out}", "data.root=" + box["root"], f"train.traversals={name}"],
    }


COMMANDS = list(_commands({"root": "", "src": "", "out": "", "abs": ""}, "n"))
WHAT = {
    "ingest --route": "route name",
    "adapt NAME": "route name",
    "map NAME": "route name",
    "localize NAME": "route name",
    "eval NAME": "route name",
    "ingest --name": "--name",
    "map --traversal": "--traversal",
    "localize --map": "--map",
    "eval --query": "--query",
    "eval --database": "--database",
}


LISTS = {"eval data.queries=", "train train.traversals="}  # comma-separated items are stripped: ' space' is 'space'
# an empty name= is no hostile name: it is the default, a name derived from the config
CASES = [(c, n) for n in HOSTILE for c in COMMANDS if not (c in LISTS and n.strip() != n) and not (c.endswith(" name=") and n == "")]


@pytest.mark.parametrize("command, name", CASES, ids=[f"{c}-{n!r:.12}" for c, n in CASES])
def test_hostile_names_exit_2_with_one_line_and_touch_nothing(box, tmp_path, capsys, command, name):
    name = box["abs"] if name == "ABS" else name
    before = tree_of(tmp_path)
    assert main(_commands(box, name)[command]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("adapt: error: ")
    if "=" in command:  # a config key: its rule names the key (an item of a list by its index)
        assert command.split()[-1].rstrip("=") in err[0], err[0]
    else:
        assert f"{WHAT[command]} {name!r}" in err[0], err[0]
    assert tree_of(tmp_path) == before
    assert not os.path.lexists(tmp_path.parent / "escaped")


@pytest.mark.parametrize("name", [n for n in HOSTILE if n != "ABS"])
@pytest.mark.parametrize("where", ["name", "setting"])
def test_grid_names_are_one_folder_name(tmp_path, name, where):
    """The grid's name (its runs/ and reports/ folders) and its settings (the cells' run dirs)."""
    (tmp_path / "base.yaml").write_text("{}\n")
    grid = tmp_path / "g.yaml"
    spec = {"base": "base.yaml", "name": name, "axes": {"a": {"s1": {}}}} if where == "name" else {"base": "base.yaml", "axes": {"a": {name: {}}}}
    grid.write_text(json.dumps(spec))
    before = tree_of(tmp_path)
    with pytest.raises(ConfigError):
        load_grid(grid)
    assert tree_of(tmp_path) == before


@pytest.mark.parametrize("name", ["day", "night-2", "0.10", "a_b.c-d", "x" * 200])
def test_ordinary_names_pass(name):
    assert check_name(name, "--name") == name


def test_remove_tree_refuses_the_root_and_anything_outside(tmp_path):
    root = tmp_path / "root"
    (root / "in" / "deep").mkdir(parents=True)
    (tmp_path / "outside").mkdir()
    (root / "link").symlink_to(tmp_path / "outside")
    for target in [root, root / ".", root / "in" / ".." / "..", tmp_path / "outside", root / "in" / ".." / ".." / "outside", "/"]:
        with pytest.raises(DataError, match="refusing"):
            remove_tree(target, root)
    assert (root / "in" / "deep").is_dir() and (tmp_path / "outside").is_dir()
    remove_tree(root / "link", root)  # the link goes, never what it points to
    assert not (root / "link").exists() and (tmp_path / "outside").is_dir()
    remove_tree(root / "in", root)
    assert not (root / "in").exists() and root.is_dir()
    remove_tree(root / "absent", root)


def test_confined_follows_links_in_the_folders(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    (tmp_path / "outside").mkdir()
    (root / "via").symlink_to(tmp_path / "outside")
    with pytest.raises(DataError):
        confined(root / "via" / "victim", root)
    assert confined(root / "a" / "b", root) == root / "a" / "b"


def test_publish_refuses_targets_outside_the_route(tmp_path):
    store = RouteStore(tmp_path / "routes", "r")
    staged = store.staging()
    (tmp_path / "victim").mkdir()
    (tmp_path / "victim" / "keep").write_text("x")
    for target in [tmp_path / "victim", store.dir, store.traversals_dir / ".." / ".." / ".." / "victim"]:
        with pytest.raises(DataError, match="refusing"):
            store.publish(staged, target, replace=True)
    assert (tmp_path / "victim" / "keep").read_text() == "x" and staged.is_dir()


def test_replace_folder_swaps_in_whole_and_stays_inside_its_root(tmp_path):
    root = tmp_path / "root"
    target, staged, aside = root / "maps" / "day", root / ".staging" / "new", root / ".staging" / "old"
    for folder, text in ((target, "old"), (staged, "new")):
        folder.mkdir(parents=True)
        (folder / "index").write_text(text)
    aside.mkdir()
    replace_folder(staged, target, root, aside)
    assert (target / "index").read_text() == "new" and not staged.exists() and not aside.exists()
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    again = root / ".staging" / "again"
    again.mkdir()
    with pytest.raises(DataError, match="not inside"):
        replace_folder(again, outside, root, aside)
    assert again.is_dir() and outside.is_dir()
