"""Rule 5: a bad file gets one line on stderr and exit 2, never a traceback. Most cases run
the in-process ``main``; a handful run ``python -m adapt`` in a subprocess, where the whole of
stderr is what a user sees."""

from __future__ import annotations

import errno
import json
import os
import pickle
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import av
import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from adapt.cli import main
from adapt.commands.loading import off_the_shelf
from adapt.config import load_config, to_yaml
from adapt.errors import DataError
from adapt.training.checkpoint import RESUME_KEYS, save_checkpoint
from adapt.utils.io import atomic_path
from tests.conftest import TINY_MODEL, place_image, write_generic_traversal, write_image
from tests.training.conftest import train_args

REPO = Path(__file__).resolve().parents[2]


def one_line(rc: int, err: str, *names: str) -> str:
    # what a terminal shows: a progress bar erased with carriage returns leaves nothing
    lines = [line.split("\r")[-1] for line in err.split("\n")]
    lines = [line for line in lines if line.strip()]
    assert "Traceback" not in err, err
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("adapt: error: "), err
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    assert "weights_only=False" not in err and "weights_only" not in lines[0]
    return lines[0]


def run(capsys, *argv) -> tuple[int, str]:
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err


def fails(capsys, names, *argv) -> str:
    return one_line(*run(capsys, *argv), *names)


def run_cli(*argv, cwd: Path) -> subprocess.CompletedProcess:
    # no progress bars: a bar the error interrupts stays on a pipe's stderr as its own line,
    # while the rule under test is about the error line
    env = {**os.environ, "PYTHONPATH": str(REPO), "TQDM_DISABLE": "1"}
    return subprocess.run([sys.executable, "-m", "adapt", *map(str, argv)], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def png_header(width: int, height: int) -> bytes:
    """A PNG that declares width x height pixels (a decompression bomb's header)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 16)) + chunk(b"IEND", b"")


BOMB = png_header(20000, 20000)


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory) -> Path:
    """The tiny backbone's weights as a file: model.weights=none would print its loud
    random-init banner on stderr."""
    import timm

    from adapt.models.weights import save_backbone

    path = tmp_path_factory.mktemp("weights") / "tiny.safetensors"
    save_backbone(timm.create_model("vit_small_patch16_224", pretrained=False, depth=2, num_classes=0), path)
    return path


def tiny_model(weights: Path) -> list[str]:
    return [a if not a.startswith("model.weights=") else f"model.weights={weights}" for a in TINY_MODEL]


@pytest.fixture
def route(tmp_path) -> Path:
    root = tmp_path / "route"
    for seed, name in enumerate(["day", "night"]):
        write_generic_traversal(root / name, 6, seed, spacing=10.0)
    return root


@pytest.fixture
def eval_args(route, tmp_path, tiny_weights) -> list[str]:
    """Config overrides of a tiny evaluation of ``route``, everything written under tmp_path."""
    return [
        *tiny_model(tiny_weights),
        f"data.root={route}",
        "data.format=generic",
        "data.database=day",
        "data.queries=[night]",
        "eval.split=all",
        f"cache.descriptors_dir={tmp_path / 'cache'}",
        f"out_dir={tmp_path / 'runs'}",
    ]


# ---- data files --------------------------------------------------------------------------

POSES = "frame,t,x,y\n" + "".join(f"{i:06d}.jpg,{i},{10 * i},0\n" for i in range(6))
BAD_DATA = {
    "meta_not_utf8": ("meta.json", b"\xff\xfe{\x00}"),
    "meta_list": ("meta.json", b'["condition", "day"]'),
    "meta_number": ("meta.json", b"3"),
    "meta_not_json": ("meta.json", b"{condition: day"),
    "poses_empty": ("poses.csv", b""),
    "poses_blank_lines": ("poses.csv", b"\n\n"),
    "poses_header_only": ("poses.csv", b"frame,t,x,y\n"),
    "poses_no_x": ("poses.csv", POSES.replace(",x,", ",east,").encode()),
    "poses_unclosed_quote": ("poses.csv", b'frame,t,x,y\n000000.jpg,0,"1,0\n'),
    "poses_not_utf8": ("poses.csv", b"frame,t,x,y\n\xff\xfe.jpg,0,0,0\n"),
    "poses_all_nan": ("poses.csv", POSES.replace(",0\n", ",nan\n").encode()),
    "poses_text_x": ("poses.csv", POSES.replace("000003.jpg,3,30", "000003.jpg,3,thirty").encode()),
    "poses_nan_t": ("poses.csv", POSES.replace("000002.jpg,2,", "000002.jpg,,").encode()),
    "poses_repeated_frame": ("poses.csv", ("frame,t,x,y\n" + "".join(f"000000.jpg,{i},{10 * i},0\n" for i in range(6))).encode()),
    "poses_inf": ("poses.csv", POSES.replace("000001.jpg,1,10", "000001.jpg,1,inf").encode()),
}


@pytest.mark.parametrize("case", sorted(BAD_DATA))
def test_bad_data_files(case, route, tmp_path, capsys, eval_args):
    name, data = BAD_DATA[case]
    (route / "night" / name).write_bytes(data)
    fails(capsys, [route / "night" / name], "data", "show", *eval_args)


def write_vprbench(root: Path, gt) -> Path:
    for i in range(4):
        write_image(root / "ref" / f"{i:07d}.jpg", place_image(i))
        write_image(root / "query" / f"{i:07d}.jpg", place_image(i, seed=1))
    np.save(root / "ground_truth_new.npy", gt, allow_pickle=True)
    return root / "ground_truth_new.npy"


def object_rows(rows) -> np.ndarray:
    gt = np.empty((len(rows), 2), dtype=object)
    for i, r in enumerate(rows):
        gt[i] = r
    return gt


BAD_GT = {
    "float": np.array([[0.0, 1.0], [1.0, 2.0]]),
    "zero_d": np.array(7),
    "zero_d_object": np.array(None, dtype=object),
    "int_above_2_63": object_rows([[0, [2**64]], [1, [1]]]),
    "query_above_2_63": object_rows([[2**64, [0]]]),
    "uint64_above_2_63": np.array([[0, 2**63 + 5]], dtype=np.uint64),
    "empty": np.empty((0, 2), dtype=object),
    "empty_int": np.array([], dtype=np.int64),
    "duplicated_query_row": object_rows([[0, [0]], [1, [1]], [0, [3]]]),
    "strings": np.array([["0", "1"]]),
    "three_columns": np.array([[0, 1, 2]]),
    "flat_ints": np.array([0, 1, 2]),
}


@pytest.mark.parametrize("case", sorted(BAD_GT))
def test_bad_ground_truth(case, tmp_path, capsys):
    path = write_vprbench(tmp_path / "vpr", BAD_GT[case])
    fails(capsys, [path], "data", "show", f"data.root={tmp_path / 'vpr'}", "data.format=vprbench", "data.database=ref", "data.queries=[query]")


# ---- images ------------------------------------------------------------------------------


@pytest.mark.parametrize("workers", [0, 1])
def test_decompression_bomb_in_eval(workers, route, tmp_path, capsys, eval_args):
    bomb = route / "day" / "frames" / "000003.jpg"
    bomb.write_bytes(BOMB)
    line = fails(capsys, [bomb, "MAX_IMAGE_PIXELS"], "eval", *eval_args, f"eval.num_workers={workers}")
    assert "decompression bomb" in line


@pytest.mark.parametrize("workers", [0, 1])
def test_decompression_bomb_in_training(workers, train_route, tmp_path, capsys, tiny_weights):
    """Training reads its frames in DataLoader workers too: the bomb is named, not a worker traceback."""
    frames = train_route / "day_offset" / "frames"
    for f in frames.iterdir():  # every frame: the first that training reads is a bomb
        f.write_bytes(BOMB)
    args = [*train_args(train_route, tmp_path / "runs", "run", "train.regime=joint", f"runtime.num_workers={workers}"), f"model.weights={tiny_weights}"]
    line = fails(capsys, [frames, "MAX_IMAGE_PIXELS"], "train", *args)
    assert "decompression bomb" in line
    assert not (tmp_path / "runs" / "run" / "model.pt").exists()


def test_decompression_bomb_in_ingest(tmp_path, capsys):
    src = tmp_path / "src"
    src.mkdir()
    (src / "000000.png").write_bytes(BOMB)
    fails(capsys, [src / "000000.png", "MAX_IMAGE_PIXELS"], "route", "ingest", src, "--route", "r", "--root", tmp_path / "routes")
    write_image(src / "000001.png", place_image(1))
    assert run(capsys, "route", "ingest", src, "--route", "r", "--root", tmp_path / "routes")[0] == 0


def adapted_route(tmp_path: Path, weights: Path) -> Path:
    """A route with one ingested traversal and an off-the-shelf tiny model as its 'adapted'
    model: enough for route map and localize, without training."""
    src, root = tmp_path / "src", tmp_path / "routes"
    for i in range(4):
        write_image(src / f"{i:06d}.png", place_image(i))
    assert main(["route", "ingest", str(src), "--route", "r", "--name", "walk", "--root", str(root)]) == 0
    cfg = load_config(None, [*tiny_model(weights), "cache.descriptors_dir="])
    model_dir = root / "r" / "model"
    model_dir.mkdir(parents=True)
    (model_dir / "config.yaml").write_text(to_yaml(cfg))
    torch.save(off_the_shelf(cfg).state_dict(), model_dir / "model.pt")
    return root


def test_decompression_bomb_in_localize(tmp_path, capsys, tiny_weights):
    root = adapted_route(tmp_path, tiny_weights)
    assert main(["route", "map", "r", "--traversal", "walk", "--root", str(root)]) == 0
    (tmp_path / "bomb.png").write_bytes(BOMB)
    fails(capsys, [tmp_path / "bomb.png", "MAX_IMAGE_PIXELS"], "route", "localize", "r", tmp_path / "bomb.png", "--root", root)


# ---- checkpoints -------------------------------------------------------------------------


class Payload:
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _vit_state() -> dict:
    import timm

    return timm.create_model("vit_small_patch16_224", pretrained=False, depth=2, num_classes=0).state_dict()


def write_weights(path: Path, case: str, marker: Path) -> Path:
    if case == "empty":
        path.write_bytes(b"")
    elif case == "payload":
        torch.save({"model": Payload(marker)}, path)
    elif case == "raw_pickle":
        path.write_bytes(pickle.dumps(Payload(marker)))
    elif case == "truncated":
        torch.save(_vit_state(), path)
        path.write_bytes(path.read_bytes()[:5000])
    elif case == "folder":
        path.mkdir()
    elif case == "garbage":
        path.write_bytes(os.urandom(300))
    elif case.startswith("safetensors_"):
        bad = {
            "pos1d": {"pos_embed": torch.zeros(384)},
            "pos4d": {"pos_embed": torch.zeros(1, 1, 7, 384)},
            "qkv": {"blocks.0.attn.qkv.weight": torch.zeros(10, 10)},
        }[case.removeprefix("safetensors_")]
        save_file({**_vit_state(), **bad}, path)
    elif case == "empty_safetensors":
        path.write_bytes(b"")
    return path


WEIGHTS = ["empty", "payload", "raw_pickle", "truncated", "folder", "garbage", "safetensors_pos1d", "safetensors_pos4d", "safetensors_qkv", "empty_safetensors"]


@pytest.mark.parametrize("case", WEIGHTS)
def test_bad_model_weights(case, route, tmp_path, capsys, eval_args):
    suffix = ".safetensors" if "safetensors" in case else ".pth"
    weights = write_weights(tmp_path / f"w{suffix}", case, tmp_path / "ran")
    fails(capsys, [weights], "eval", *eval_args, f"model.weights={weights}")
    assert not (tmp_path / "ran").exists()


@pytest.mark.parametrize("case", ["empty", "payload", "raw_pickle", "garbage", "truncated"])
def test_bad_route_model(case, tmp_path, capsys, tiny_weights):
    root = adapted_route(tmp_path, tiny_weights)
    model = root / "r" / "model" / "model.pt"
    model.unlink()
    write_weights(model, case, tmp_path / "ran")
    fails(capsys, [model], "route", "map", "r", "--traversal", "walk", "--root", root)
    assert not (tmp_path / "ran").exists()


def _checkpoint(case: str, cfg, marker: Path):
    full = {k: 0 for k in RESUME_KEYS} | {"config": to_yaml(cfg), "rng": {"python": 0, "numpy": 0, "torch": 0, "cuda": []}}
    if case == "no_rng":
        return {k: v for k, v in full.items() if k != "rng"}
    if case == "rng_incomplete":
        return {**full, "rng": {"python": 0}}
    if case == "no_student":
        return {k: v for k, v in full.items() if k != "student"}
    if case == "a_list":
        return [1, 2, 3]
    return None


@pytest.mark.parametrize("case", ["empty", "folder", "payload", "garbage", "no_rng", "rng_incomplete", "no_student", "a_list"])
def test_bad_last_checkpoint_fails_before_training(case, train_route, tmp_path, capsys, tiny_weights):
    args = [*train_args(train_route, tmp_path / "runs", "run", "train.regime=head", "head.name=salad"), f"model.weights={tiny_weights}"]
    cfg = load_config(None, args)
    last = tmp_path / "runs" / "run" / "checkpoints" / "last.pt"
    last.parent.mkdir(parents=True)
    state = _checkpoint(case, cfg, tmp_path / "ran")
    if state is None:
        write_weights(last, case, tmp_path / "ran")
    else:
        torch.save(state, last)
    line = fails(capsys, [last], "train", *args)
    if case in ("no_rng", "rng_incomplete", "no_student"):
        assert {"no_rng": "'rng'", "rng_incomplete": "'rng.numpy'", "no_student": "'student'"}[case] in line
    assert not (tmp_path / "runs" / "run" / "model.pt").exists() and not (tmp_path / "ran").exists()


# ---- disk full and read-only -------------------------------------------------------------


def test_disk_full_while_writing_the_cache(route, tmp_path, capsys, monkeypatch, eval_args):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    line = fails(capsys, [tmp_path / "cache"], "eval", *eval_args)
    assert "no space left on " in line and " while writing " in line and line.endswith(".npz")
    assert not list((tmp_path / "cache").glob("*"))  # no partial entry left


def test_torch_enforce_fail_on_a_full_disk_names_the_file(tmp_path, monkeypatch):
    def enforce_fail(obj, f):
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 512 vs 448")

    monkeypatch.setattr(torch, "save", enforce_fail)
    monkeypatch.setattr(os, "statvfs", lambda p: os.statvfs_result((4096, 4096, 100, 0, 0, 10, 0, 0, 0, 255)))
    with pytest.raises(DataError, match=r"^no space left on .* while writing .*last\.pt$"):
        save_checkpoint(tmp_path / "last.pt", {})
    assert list(tmp_path.iterdir()) == []
    # the same RuntimeError with free space left is not a full disk: it stays what it is
    monkeypatch.undo()
    monkeypatch.setattr(torch, "save", enforce_fail)
    with pytest.raises(RuntimeError, match="enforce fail"):
        save_checkpoint(tmp_path / "last.pt", {})


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT])
def test_disk_full_outside_an_atomic_write(code, tmp_path, capsys, monkeypatch):
    import adapt.reports.tables as tables

    def full(runs):
        raise OSError(code, os.strerror(code), str(tmp_path / "frames" / "000001.jpg"))

    monkeypatch.setattr(tables, "recall_rows", full)
    fails(capsys, ["no space left on", tmp_path / "frames" / "000001.jpg"], "report", tmp_path, "--out", tmp_path / "t")


def test_atomic_path_translates_enospc(tmp_path):
    with pytest.raises(DataError, match=f"no space left on .* while writing {tmp_path / 'x.json'}"):
        with atomic_path(tmp_path / "x.json"):
            raise OSError(errno.ENOSPC, "No space left on device")
    assert list(tmp_path.iterdir()) == []


READ_ONLY = [("out_dir", "/proc/adapt-runs"), ("cache.descriptors_dir", "/proc/adapt-cache"), ("out_dir", "FILE/runs"), ("cache.descriptors_dir", "FILE")]


@pytest.mark.parametrize("key,value", READ_ONLY)
def test_unwritable_dirs_fail_before_extraction(key, value, route, tmp_path, capsys, monkeypatch, eval_args):
    import adapt.evaluation.evaluate as evaluate

    (tmp_path / "FILE").write_text("x")
    value = value.replace("FILE", str(tmp_path / "FILE"))
    monkeypatch.setattr(evaluate, "extract_descriptors", lambda *a, **k: pytest.fail("extraction ran"))
    fails(capsys, [key], "eval", *eval_args, f"{key}={value}")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_cache_dir(route, tmp_path, capsys, eval_args):
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache").chmod(0o500)
    fails(capsys, ["cache.descriptors_dir", tmp_path / "cache"], "eval", *eval_args)


# ---- report and synth --------------------------------------------------------------------

METRICS = {"name": "x", "backbone": "b", "weights": "w", "head": "gem", "database": "day", "queries": {"night": {"R@1": 0.5, "queries": 3}}}
BAD_RUNS = {
    "missing": None,
    "not_a_run": {},
    "unfinished": {"config.yaml": b"name: x\n"},
    "empty_metrics": {"metrics.json": b""},
    "malformed_metrics": {"metrics.json": b'{"queries": '},
    "metrics_list": {"metrics.json": b"[]"},
    "metrics_not_utf8": {"metrics.json": b'{"name": "\xff"}'},
    "metrics_without_keys": {"metrics.json": b"{}"},
    "no_queries": {"metrics.json": json.dumps({**METRICS, "queries": {}}).encode()},
    "query_without_recall": {"metrics.json": json.dumps({**METRICS, "queries": {"night": {"queries": 3}}}).encode()},
    "metrics_is_a_folder": {"metrics.json/": b""},
}


@pytest.mark.parametrize("case", sorted(BAD_RUNS))
def test_report_of_a_bad_run(case, tmp_path, capsys):
    run_dir = tmp_path / "run"
    files = BAD_RUNS[case]
    if files is not None:
        run_dir.mkdir()
        for name, data in files.items():
            (run_dir / name).mkdir() if name.endswith("/") else (run_dir / name).write_bytes(data)
    fails(capsys, [run_dir], "report", run_dir, "--out", tmp_path / "table")
    assert not (tmp_path / "table.md").exists()


SYNTH_BAD = {
    "frames_0": (["--frames", "0"], "--frames"),
    "frames_negative": (["--frames", "-5"], "--frames"),
    "frames_1": (["--frames", "1"], "--frames"),
    "seed_negative": (["--seed", "-1"], "--seed"),
    "traversals_comma": (["--traversals", ","], "--traversals"),
    "traversals_blank": (["--traversals", " , "], "--traversals"),
    "size_0": (["--size", "0"], "--size"),
    "out_file": (["--out", "FILE"], "--out"),
    "corpus_frames_0": (["corpus", "--frames", "0"], "--frames"),
    "corpus_out_file": (["corpus", "--out", "FILE"], "--out"),
}


@pytest.mark.parametrize("case", sorted(SYNTH_BAD))
def test_synth_bad_arguments(case, tmp_path, capsys):
    argv, key = SYNTH_BAD[case]
    (tmp_path / "FILE").write_text("not a folder")
    argv = [str(tmp_path / "FILE") if a == "FILE" else a for a in argv]
    out = [] if "--out" in argv else ["--out", tmp_path / "world"]
    fails(capsys, [key], "synth", *argv, *out)
    assert not (tmp_path / "world").exists() and (tmp_path / "FILE").read_text() == "not a folder"


# ---- truncated video ---------------------------------------------------------------------


def write_video(path: Path, options=None) -> Path:
    with av.open(str(path), "w", options=options or {}) as c:
        s = c.add_stream("mpeg4", rate=10)
        s.width, s.height, s.pix_fmt = 64, 48, "yuv420p"
        for i in range(30):
            for p in s.encode(av.VideoFrame.from_ndarray(np.full((48, 64, 3), i * 8, np.uint8), format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    return path


def test_truncated_video(tmp_path, capsys):
    mp4 = write_video(tmp_path / "moov_at_end.mp4")
    line = fails(capsys, [mp4], "route", "ingest", mp4, "--route", "r", "--root", tmp_path / "routes")
    assert "moov atom" in line and "faststart" in line
    for kept in (write_video(tmp_path / "cut.mkv"), write_video(tmp_path / "fast.mp4", {"movflags": "faststart"})):
        assert run(capsys, "route", "ingest", kept, "--route", "r", "--root", tmp_path / "routes")[0] == 0


# ---- the real command line ---------------------------------------------------------------


def test_subprocess_one_line_exit_2(route, tmp_path, eval_args):
    """``python -m adapt``: the whole stderr of a failing command is one line, exit 2."""
    (route / "night" / "poses.csv").write_bytes(b"")
    (tmp_path / "bombs").mkdir()
    (tmp_path / "bombs" / "000000.png").write_bytes(BOMB)
    (tmp_path / "FILE").write_text("x")
    cases = [
        (["report", tmp_path / "absent", "--out", tmp_path / "t"], tmp_path / "absent"),
        (["synth", "--frames", "0", "--out", tmp_path / "w"], "--frames"),
        (["synth", "--out", tmp_path / "FILE"], tmp_path / "FILE"),
        (["data", "show", *eval_args], route / "night" / "poses.csv"),
        (["route", "ingest", tmp_path / "bombs", "--route", "r", "--root", tmp_path / "routes"], tmp_path / "bombs" / "000000.png"),
    ]
    for argv, name in cases:
        p = run_cli(*argv, cwd=tmp_path)
        one_line(p.returncode, p.stderr, name)


def test_subprocess_bad_weights(route, tmp_path, eval_args):
    write_weights(tmp_path / "payload.pth", "payload", tmp_path / "ran")
    (tmp_path / "empty.pth").write_bytes(b"")
    for weights in ("payload.pth", "empty.pth"):
        p = run_cli("eval", *eval_args, f"model.weights={tmp_path / weights}", cwd=tmp_path)
        one_line(p.returncode, p.stderr, tmp_path / weights)
    assert not (tmp_path / "ran").exists()
