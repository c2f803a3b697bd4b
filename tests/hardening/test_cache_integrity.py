"""Rule 3: nothing tampered or stale is trusted. A descriptor or token cache entry is reused
only when its frame count, frame names and checksum match; the key carries the bad-image
policy; ``adapt synth`` never mixes two worlds in one folder."""

from __future__ import annotations

import json
import logging
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from adapt.cli import main
from adapt.commands.build import build_model
from adapt.commands.eval import run_eval
from adapt.config import load_config
from adapt.errors import BadImageError
from adapt.evaluation.extract import ExtractOptions, cache_key, extract_descriptors
from adapt.training.feature_cache import FeatureCache
from tests.conftest import TINY_MODEL, write_generic_traversal


def tiny_cfg(root: Path, tmp_path: Path, *extra: str):
    return load_config(
        None,
        [
            *TINY_MODEL,
            f"data.root={root}",
            "data.format=generic",
            "data.database=day",
            "data.queries=[night]",
            "eval.split=all",
            f"cache.descriptors_dir={tmp_path / 'cache'}",
            f"out_dir={tmp_path / 'runs'}",
            *extra,
        ],
    )


@pytest.fixture
def nine_frames(tmp_path) -> Path:
    root = tmp_path / "route"
    for seed, name in enumerate(["day", "night"]):
        write_generic_traversal(root / name, 9, seed, spacing=10.0)
    return root


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return build_model(load_config(None, TINY_MODEL))[0].eval()


def frames_of(folder: Path) -> list[Path]:
    return sorted((folder / "frames").iterdir())


def opts(cache: Path, skip_bad: bool = False) -> ExtractOptions:
    return ExtractOptions(size=(32, 32), batch_size=8, precision="fp32", cache_dir=str(cache), skip_bad=skip_bad)


def test_zero_descriptors_in_a_database_entry_are_recomputed(nine_frames, tmp_path, caplog):
    cfg = tiny_cfg(nine_frames, tmp_path)
    _, clean = run_eval(cfg)
    entries = sorted((tmp_path / "cache").glob("*.npz"))
    assert len(entries) == 2
    for entry in entries:  # what the issue placed there: three zero rows under the key
        with open(entry, "wb") as f:
            np.savez(f, desc=np.zeros((3, 384), np.float32), ok=np.ones(3, bool))
    with caplog.at_level(logging.WARNING):
        _, again = run_eval(cfg)
    assert again.metrics == clean.metrics
    assert again.metrics["night"]["database_size"] == 9
    assert caplog.text.count("recomputing") == 2


def _tamper_zero_rows(z):
    z["desc"] = np.zeros((3, z["desc"].shape[1]), np.float32)
    z["ok"], z["count"] = np.ones(3, bool), np.int64(3)


def _tamper_values(z):
    z["desc"] = z["desc"] * 0  # same shape and names, stale checksum


def _tamper_names(z):
    z["frames"] = np.array([b"/elsewhere/%d.jpg" % i for i in range(len(z["ok"]))])


def _tamper_count(z):
    z["count"] = np.int64(int(z["count"]) + 1)


def _tamper_ok(z):
    z["ok"] = ~z["ok"]


def _tamper_missing_checksum(z):
    del z["checksum"]


@pytest.mark.parametrize("tamper", [_tamper_zero_rows, _tamper_values, _tamper_names, _tamper_count, _tamper_ok, _tamper_missing_checksum])
def test_a_tampered_entry_is_recomputed(tamper, model, nine_frames, tmp_path, caplog):
    frames = frames_of(nine_frames / "day")
    want, _ = extract_descriptors(model, frames, opts(tmp_path), fingerprint="fp")
    (entry,) = tmp_path.glob("*.npz")
    with np.load(entry) as z:
        arrays = dict(z)
    tamper(arrays)
    with open(entry, "wb") as f:
        np.savez(f, **arrays)
    with caplog.at_level(logging.WARNING):
        got, ok = extract_descriptors(model, frames, opts(tmp_path), fingerprint="fp")
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert ok.all() and "recomputing" in caplog.text
    caplog.clear()
    extract_descriptors(model, frames, opts(tmp_path), fingerprint="fp")  # the rewritten entry is trusted again
    assert "recomputing" not in caplog.text


@pytest.mark.parametrize("damage", ["truncate", "garble", "empty", "not_zip", "folder_in_zip"])
def test_a_damaged_npz_is_recomputed(damage, model, nine_frames, tmp_path, caplog):
    frames = frames_of(nine_frames / "day")
    want, _ = extract_descriptors(model, frames, opts(tmp_path), fingerprint="fp")
    (entry,) = tmp_path.glob("*.npz")
    data = entry.read_bytes()
    if damage == "truncate":
        entry.write_bytes(data[: len(data) // 2])
    elif damage == "garble":
        entry.write_bytes(data[:200] + bytes(b ^ 0xFF for b in data[200:400]) + data[400:])
    elif damage == "empty":
        entry.write_bytes(b"")
    elif damage == "not_zip":
        entry.write_bytes(b"\x93NUMPY not an archive")
    else:
        with zipfile.ZipFile(entry, "w") as z:
            z.writestr("desc.npy/", "")
    with caplog.at_level(logging.WARNING):
        got, _ = extract_descriptors(model, frames, opts(tmp_path), fingerprint="fp")
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert "recomputing" in caplog.text


def test_error_policy_after_a_skip_run_still_errors(nine_frames, tmp_path):
    bad = nine_frames / "day" / "frames" / "000004.jpg"
    bad.write_bytes(b"not a jpeg")
    _, result = run_eval(tiny_cfg(nine_frames, tmp_path, "data.on_bad_image=skip"))
    assert result.skipped == [str(bad)]
    with pytest.raises(BadImageError, match="000004.jpg"):
        run_eval(tiny_cfg(nine_frames, tmp_path, "data.on_bad_image=error"))


def test_a_skip_entry_under_the_error_key_is_not_trusted(model, nine_frames, tmp_path):
    frames = frames_of(nine_frames / "day")
    frames[2].write_bytes(b"")
    extract_descriptors(model, frames, opts(tmp_path, skip_bad=True), fingerprint="fp")
    (entry,) = tmp_path.glob("*.npz")
    # the skip run's entry copied to where an error run looks
    entry.rename(tmp_path / f"{cache_key('fp', frames, (32, 32), 'fp32', 1.0, skip_bad=False)}.npz")
    with pytest.raises(BadImageError, match=frames[2].name):
        extract_descriptors(model, frames, opts(tmp_path), fingerprint="fp")


def test_policy_is_in_the_key(nine_frames):
    frames = frames_of(nine_frames / "day")
    assert cache_key("fp", frames, (32, 32), "bf16", 1.0, skip_bad=True) != cache_key("fp", frames, (32, 32), "bf16", 1.0, skip_bad=False)


NON_UTF8 = [b"caf\xe9.jpg", b"\xff\xfe.png", b"\xc3(.jpg", b"a\x80b.jpg"]


@pytest.mark.parametrize("raw", NON_UTF8)
def test_non_utf8_frame_names_key_and_cache(raw, model, tmp_path, nine_frames):
    frames = frames_of(nine_frames / "day")[:3]
    odd = Path(os.fsdecode(os.fsencode(tmp_path) + b"/" + raw))
    odd.write_bytes(frames[0].read_bytes())
    listed = [odd, *frames[1:]]
    assert cache_key("fp", listed, (32, 32), "bf16") != cache_key("fp", frames, (32, 32), "bf16")
    first, _ = extract_descriptors(model, listed, opts(tmp_path / "cache"), fingerprint="fp")
    again, _ = extract_descriptors(model, listed, opts(tmp_path / "cache"), fingerprint="fp")
    np.testing.assert_array_equal(first, again)
    tokens = FeatureCache.build(model.backbone, listed, (32, 32), precision="fp32", disk_dir=tmp_path / "tokens", fingerprint="fp")
    reread = FeatureCache.build(model.backbone, listed, (32, 32), precision="fp32", disk_dir=tmp_path / "tokens", fingerprint="fp")
    np.testing.assert_array_equal(np.asarray(tokens.tokens), np.asarray(reread.tokens))


def _flip_bytes(path: Path, record: Path) -> None:
    data = bytearray(path.read_bytes())
    data[10:20] = bytes(20 - 10)
    path.write_bytes(bytes(data))


def _drop_record(path: Path, record: Path) -> None:
    record.unlink()


def _other_frames(path: Path, record: Path) -> None:
    rec = json.loads(record.read_text())
    rec["names"] = rec["names"][::-1]
    record.write_text(json.dumps(rec))


def _short_file(path: Path, record: Path) -> None:
    path.write_bytes(path.read_bytes()[:-2])


def _garbled_record(path: Path, record: Path) -> None:
    record.write_bytes(b"\xff[")


def _record_is_a_list(path: Path, record: Path) -> None:
    record.write_text("[]")


@pytest.mark.parametrize("tamper", [_flip_bytes, _drop_record, _other_frames, _short_file, _garbled_record, _record_is_a_list])
def test_a_tampered_token_cache_is_rebuilt(tamper, model, nine_frames, tmp_path, caplog):
    frames = frames_of(nine_frames / "day")
    build = lambda: FeatureCache.build(model.backbone, frames, (32, 32), precision="fp32", disk_dir=tmp_path, fingerprint="fp")  # noqa: E731
    want = np.array(build().tokens)
    (path,) = tmp_path.glob("*.f16")
    tamper(path, path.with_suffix(".json"))
    with caplog.at_level(logging.WARNING):
        got = np.array(build().tokens)
    np.testing.assert_array_equal(got, want)
    assert "recomputing" in caplog.text


def test_a_changed_frame_file_is_a_new_token_cache_key(model, nine_frames, tmp_path):
    frames = frames_of(nine_frames / "day")
    FeatureCache.build(model.backbone, frames, (32, 32), precision="fp32", disk_dir=tmp_path, fingerprint="fp")
    frames[0].write_bytes(frames[1].read_bytes())  # same path, other content
    FeatureCache.build(model.backbone, frames, (32, 32), precision="fp32", disk_dir=tmp_path, fingerprint="fp")
    assert len(list(tmp_path.glob("*.f16"))) == 2


SYNTH = ["synth", "--frames", "4", "--size", "16", "--traversals", "day"]


def synth(out: Path, *extra: str) -> int:
    return main([*SYNTH, "--out", str(out), *extra])


def test_synth_refuses_another_world_and_overwrite_replaces_it(tmp_path, capsys):
    out = tmp_path / "world"
    assert synth(out, "--traversals", "day,night") == 0
    assert synth(out, "--traversals", "day,night") == 0  # the same world again: same bytes
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    capsys.readouterr()
    for other in (["--seed", "1"], ["--traversals", "day"], ["--frames", "5"]):
        assert synth(out, *other, "--traversals", ",".join(["day", "night"][: 1 + (other != ["--traversals", "day"])])) == 2
        err = capsys.readouterr().err
        assert "not empty" in err and "--overwrite" in err and err.count("\n") == 1
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    (out / "notes.txt").write_text("mine")
    (out / "night" / "frames" / "keep.txt").write_text("mine too")
    assert synth(out, "--seed", "1", "--overwrite") == 0
    assert json.loads((out / "world.json").read_text())["seed"] == 1
    assert (out / "notes.txt").read_text() == "mine" and (out / "night" / "frames" / "keep.txt").read_text() == "mine too"
    assert not (out / "night" / "meta.json").exists() and not list((out / "night" / "frames").glob("*.jpg"))
    assert sorted(p.name for p in (out / "day" / "frames").iterdir()) == [f"{i:06d}.jpg" for i in range(4)]


def test_synth_overwrite_never_deletes_what_it_did_not_write(tmp_path, capsys):
    out, elsewhere = tmp_path / "world", tmp_path / "elsewhere"
    assert synth(out) == 0
    assert synth(elsewhere) == 0
    foreign = out / "mine" / "frames" / "000000.jpg"
    foreign.parent.mkdir(parents=True)
    foreign.write_bytes(b"x")
    (out / "linked").symlink_to(elsewhere / "day")  # written by synth, but outside --out
    snapshot = sorted(str(p) for p in tmp_path.rglob("*"))
    assert synth(out, "--seed", "2", "--overwrite") == 2
    assert "adapt synth did not write" in capsys.readouterr().err
    assert sorted(str(p) for p in tmp_path.rglob("*")) == snapshot
    foreign.parent.parent.rename(tmp_path / "moved")
    assert synth(out, "--seed", "2", "--overwrite") == 2  # the link still points outside
    (out / "linked").unlink()
    assert synth(out, "--seed", "2", "--overwrite") == 0
    assert len(list((elsewhere / "day" / "frames").glob("*.jpg"))) == 4
