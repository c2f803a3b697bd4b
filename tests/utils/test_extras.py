"""Optional dependencies: the extras in pyproject.toml provide what adapt.utils.extras says they
do, nothing outside the commands that need them imports them, and each command family says in
one line which pip install brings a missing one."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from importlib import metadata

import pytest

import adapt
from adapt.cli import main
from adapt.utils import extras
from adapt.utils.extras import DIST, EXTRAS, MissingExtra, install_command, require, version
from adapt.utils.paths import REPO_ROOT

PYPROJECT = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
OPTIONAL = sorted({m for modules in EXTRAS.values() for m in modules})
# the modules that import an extra at their top: each is imported only by a command that has
# called require first (the subprocess test below keeps this list exact)
EXTRA_BOUND = {
    "adapt.visualization.rerun_views",
    "adapt.inspect.record",
    "adapt.routes.recording",
    "adapt.routes.sources.video",
    "adapt.routes.sources.mcap",
    "adapt.routes.sources.rosbag1",
}


def _dist(requirement: str) -> str:
    return re.split(r"[\[<>=!~; ]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def _requirements(extra: str) -> set[str]:
    return {_dist(r) for r in PYPROJECT["optional-dependencies"][extra]}


@pytest.mark.parametrize("extra", EXTRAS)
def test_each_extra_installs_the_modules_it_is_said_to(extra):
    provided = metadata.packages_distributions()
    for module in EXTRAS[extra]:
        dists = {d.lower().replace("_", "-") for d in provided[module]}
        assert dists & _requirements(extra), f"{module} ({dists}) is not in [{extra}]"


def test_core_needs_no_extra_and_all_and_dev_hold_every_extra():
    core = {_dist(r) for r in PYPROJECT["dependencies"]}
    optional = set().union(*(_requirements(e) for e in EXTRAS))
    assert not core & optional
    assert PYPROJECT["name"] == DIST
    (everything,) = PYPROJECT["optional-dependencies"]["all"]
    assert everything.startswith(f"{DIST}[") and set(everything[len(DIST) + 1 : -1].split(",")) >= set(EXTRAS)
    assert f"{DIST}[all]" in PYPROJECT["optional-dependencies"]["dev"]


@pytest.mark.parametrize("module", OPTIONAL)
def test_a_missing_module_names_its_extra(monkeypatch, module):
    extra = next(e for e, ms in EXTRAS.items() if module in ms)
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(MissingExtra) as e:
        require(f"{module}.sub" if module == "matplotlib" else module, "doing x", extra)
    assert str(e.value) == f"doing x needs {module} (not installed): {install_command(extra)}"


def test_a_broken_install_says_why_not_that_it_is_absent(monkeypatch):
    class Broken:
        def find_spec(self, name, path=None, target=None):
            if name == "av":
                raise ImportError("libavformat.so.61: cannot open shared object file\nNo such file")

    monkeypatch.delitem(sys.modules, "av", raising=False)
    monkeypatch.setattr(sys, "meta_path", [Broken(), *sys.meta_path])
    with pytest.raises(MissingExtra, match=r"needs av \(libavformat.so.61: cannot open shared object file No such file\)"):
        require("av", "reading v.mp4", "ros")


def test_a_module_outside_its_extra_is_a_bug():
    with pytest.raises(ValueError, match="not in extra 'plots'"):
        require("rerun", "x", "plots")


def test_install_command_from_a_checkout_and_from_a_wheel(monkeypatch):
    assert install_command("viz") == f"pip install -e '{REPO_ROOT}[viz]'"
    monkeypatch.setattr(extras, "checkout_root", lambda: None)
    assert install_command("viz") == "pip install 'adapt-vpr[viz]'"


def test_version(capsys):
    assert version().split()[0] == adapt.__version__
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"adapt {version()}"


def _fails_naming(capsys, argv, needs, extra) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"needs {needs} (not installed): {install_command(extra)}" in err, err


@pytest.mark.parametrize("module", ["rerun", "matplotlib"])
def test_viewer_commands_without_viz(monkeypatch, tmp_path, capsys, module):
    monkeypatch.setitem(sys.modules, module, None)
    _fails_naming(capsys, ["inspect", str(tmp_path / "run")], module, "viz")
    query = tmp_path / "q.jpg"
    query.write_bytes(b"")
    argv = ["route", "localize", "campus", str(query), "--rerun", str(tmp_path / "m.rrd"), "--root", str(tmp_path / "routes")]
    _fails_naming(capsys, argv, module, "viz")


@pytest.mark.parametrize("name, module", [("drive.mp4", "av"), ("drive.mcap", "mcap"), ("drive.mcap", "mcap_ros2"), ("drive.bag", "rosbags")])
def test_ingest_of_a_recording_without_ros(monkeypatch, tmp_path, capsys, name, module):
    monkeypatch.setitem(sys.modules, module, None)
    (tmp_path / name).write_bytes(b"")
    _fails_naming(capsys, ["route", "ingest", str(tmp_path / name), "--route", "r", "--root", str(tmp_path / "routes")], module, "ros")
    assert not list((tmp_path / "routes").glob("r/traversals/*"))


@pytest.mark.parametrize("argv", [["grid", "demo"], ["grid", "demo", "--report-only"], ["pretrain", "pretrain/generic"]])
def test_plotting_commands_without_plots_fail_before_any_work(monkeypatch, tmp_path, capsys, argv):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.chdir(tmp_path)
    _fails_naming(capsys, argv, "matplotlib", "plots")
    assert not (tmp_path / "runs").exists() and not (tmp_path / "reports").exists()


BLOCKED_RUN = """
import importlib, json, pkgutil, sys
for m in {optional!r}:
    sys.modules[m] = None
import adapt
failed = {{}}
for info in pkgutil.walk_packages(adapt.__path__, "adapt."):
    if info.name == "adapt.__main__":  # runs the CLI
        continue
    try:
        importlib.import_module(info.name)
    except ImportError as e:
        failed[info.name] = str(e)
from adapt.cli import main
print(json.dumps({{"failed": failed, "show": main(["config", "show", "demo"])}}))
"""


def test_everything_else_imports_and_runs_without_any_extra(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "OMP_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, "-c", BLOCKED_RUN.format(optional=OPTIONAL)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300, check=True
    ).stdout
    result = json.loads(out.strip().splitlines()[-1])
    assert result["show"] == 0
    assert set(result["failed"]) == EXTRA_BOUND, result["failed"]
