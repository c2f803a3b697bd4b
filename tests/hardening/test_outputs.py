"""Outputs: a folder a command may not write, or a "folder" that is a file, ends in one line
naming it before the command's work starts, and the command leaves nothing behind."""

from __future__ import annotations

import contextlib
import ctypes
import io
import json
import os
import subprocess
import sys
import traceback

import pytest
import yaml

from adapt.cli import main
from adapt.config import load_config, to_yaml
from adapt.utils.paths import REPO_ROOT
from tests.conftest import TINY_MODEL
from tests.hardening.conftest import tree_of

METRICS = {"name": "x", "backbone": "b", "weights": "w", "head": "gem", "database": "day", "queries": {"night": {"R@1": 0.5, "queries": 3}}}
PR_CAPBSET_DROP, CAP_SETPCAP = 24, 8
# the capabilities by which root writes into (and searches) any folder, whatever its mode
CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH = 1, 2


def _drop_root_override() -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH):
        if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            os._exit(125)  # an exception here would reach the parent without its reason


def _can_drop_capabilities() -> bool:
    bounding = next(line for line in open("/proc/self/status") if line.startswith("CapBnd:"))
    return bool(int(bounding.split()[1], 16) >> CAP_SETPCAP & 1)


def run_commands(commands: dict[str, list[str]]) -> dict[str, tuple[int, list[str]]]:
    """Each command's exit status and stderr lines, by name, from ``adapt.cli.main`` in this
    process (an escaped exception is its traceback and status 1)."""
    out = {}
    for name, argv in commands.items():
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            try:
                status = main(argv)
            except Exception:  # noqa: BLE001 - what the test is there to catch
                traceback.print_exc()
                status = 1
        out[name] = (status, err.getvalue().strip().splitlines())
    return out


CHILD = "import json, sys\nfrom tests.hardening.test_outputs import run_commands\nprint(json.dumps(run_commands(json.loads(sys.argv[1]))))"


@pytest.fixture
def read_only_adapt():
    """``run(commands, folders)``: ``run_commands`` with ``folders`` made read-only. Root
    writes into a 0o555 folder all the same, so as root the commands run in a child without
    the capabilities that let it (root then has only the owner's mode bits); other users run
    them in this process. A child as user nobody could not start: this interpreter lives
    under /root, which only root may enter."""
    root = os.geteuid() == 0
    if root and not _can_drop_capabilities():
        pytest.skip("root without CAP_SETPCAP: cannot make a folder read-only to itself")

    def run(commands, folders):
        commands = {name: [str(a) for a in argv] for name, argv in commands.items()}
        for folder in folders:
            folder.chmod(0o555)
        try:
            if not root:
                return run_commands(commands)
            env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
            argv = [sys.executable, "-c", CHILD, json.dumps(commands)]
            done = subprocess.run(argv, env=env, cwd=REPO_ROOT, capture_output=True, text=True, preexec_fn=_drop_root_override)
            assert done.returncode == 0, done.stderr[-2000:] if done.returncode != 125 else "prctl(PR_CAPBSET_DROP) failed"
            return {name: (status, err) for name, (status, err) in json.loads(done.stdout.splitlines()[-1]).items()}
        finally:
            for folder in folders:
                folder.chmod(0o755)

    return run


@pytest.fixture
def inputs(tmp_path):
    """A reported run (metrics.json only), a run dir with a tiny model's config.yaml (what
    ``adapt export`` converts) and the base config of a grid."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.json").write_text(json.dumps(METRICS))
    model = tmp_path / "model"
    model.mkdir()
    (model / "config.yaml").write_text(to_yaml(load_config(None, [*TINY_MODEL, "name=model"])))
    (tmp_path / "base.yaml").write_text("data:\n  queries: [night]\n")
    return {"tmp": tmp_path, "run": run, "model": model, "base": tmp_path / "base.yaml"}


def _grid(w, out):
    spec = {"base": str(w["base"]), "out_dir": str(w["tmp"] / "runs"), "report_dir": str(out / "reports"), "axes": {"seed": {"key": "seed", "values": [0]}}}
    path = w["tmp"] / "g.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def _pretrain(w):
    """A pretraining run whose outputs lie in ``w["tmp"]`` until the case's own override."""
    where = [f"pretrain.export={w['tmp'] / 'vit.safetensors'}", f"pretrain.report_dir={w['tmp'] / 'pretrain'}", f"out_dir={w['tmp'] / 'runs'}"]
    return ["pretrain", "train.regime=backbone", f"pretrain.val_root={w['tmp'] / 'val'}", "name=p", *where]


def _routes(w):
    return ["--root", w["tmp"] / "routes"]


# every command's output, placed in the folder ``out``; ``w`` is what ``inputs`` made
COMMANDS = {
    "report --out": lambda w, out: ["report", w["run"], "--out", out / "table"],
    "inspect --out": lambda w, out: ["inspect", w["run"], "--out", out / "x.rrd"],
    "synth --out": lambda w, out: ["synth", "--out", out / "world", "--frames", 2, "--size", 8],
    "synth corpus --out": lambda w, out: ["synth", "corpus", "--out", out / "corpus", "--frames", 2, "--size", 8, "--seeds", "1000"],
    "synth --montage": lambda w, out: ["synth", "--out", w["tmp"] / "world", "--frames", 2, "--size", 8, "--montage", out / "m.png"],
    "route localize --json": lambda w, out: ["route", "localize", "r", w["run"], *_routes(w), "--json", out / "m.json"],
    "route localize --rerun": lambda w, out: ["route", "localize", "r", w["run"], *_routes(w), "--rerun", out / "m.rrd"],
    "route eval --json": lambda w, out: ["route", "eval", "r", "--query", "a", "--database", "b", *_routes(w), "--json", out / "e.json"],
    "route ingest --root": lambda w, out: ["route", "ingest", w["run"], "--route", "r", "--root", out],
    "export --out": lambda w, out: ["export", w["model"], "--format", "onnx", "--out", out / "onnx"],
    "grid report_dir": lambda w, out: ["grid", _grid(w, out)],
    "pretrain pretrain.export": lambda w, out: [*_pretrain(w), f"pretrain.export={out / 'vit.safetensors'}"],
    "pretrain pretrain.report_dir": lambda w, out: [*_pretrain(w), f"pretrain.report_dir={out / 'pretrain'}"],
}


def _one_error(err: list[str], folder) -> str:
    errors = [line for line in err if line.startswith("adapt: error:")]
    assert len(errors) == 1 and not any("Traceback" in line for line in err), err
    assert str(folder) in errors[0], errors[0]
    return errors[0]


def test_a_read_only_output_folder_is_one_line_before_any_work(tmp_path, inputs, read_only_adapt):
    """Every command at once: one child process, whose start is most of the time."""
    ro = tmp_path / "ro"
    ro.mkdir()
    commands = {name: command(inputs, ro) for name, command in COMMANDS.items()}
    # a colleague's run dir, read-only to this user: the recording's default place
    commands["inspect"] = ["inspect", inputs["run"]]
    results = read_only_adapt(commands, [ro, inputs["run"]])
    for name, (status, err) in results.items():
        folder = inputs["run"] if name == "inspect" else ro
        assert status == 2, (name, err)
        assert "(Permission denied)" in _one_error(err, folder), name
    assert _one_error(results["inspect"][1], inputs["run"]).startswith("adapt: error: --out (default RUN_DIR/inspect.rrd): cannot write in")
    assert not any(ro.iterdir()) and sorted(p.name for p in inputs["run"].iterdir()) == ["metrics.json"]
    # no work started elsewhere either: no world rendered beside a montage it could not
    # write, no grid cell run
    assert not (tmp_path / "world").exists() and not (tmp_path / "runs").exists()


@pytest.mark.parametrize("command", COMMANDS)
def test_an_output_folder_that_is_a_file_is_one_line(command, tmp_path, inputs, capsys):
    (tmp_path / "file").write_text("x")
    before = tree_of(tmp_path)
    assert main([str(a) for a in COMMANDS[command](inputs, tmp_path / "file")]) == 2
    message = _one_error(capsys.readouterr().err.strip().splitlines(), tmp_path / "file")
    assert "is a file, not a folder" in message or "(Not a directory)" in message
    assert {k: v for k, v in tree_of(tmp_path).items() if k != "g.yaml"} == {k: v for k, v in before.items() if k != "g.yaml"}
