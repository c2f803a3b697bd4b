"""`make gpu-check` and `make gpu-pretrain` cannot rot between lent GPUs: their scripts run end to
end here on CPU at toy sizes (``--dry-run``: gloo for DDP, torch.compile's eager backend, a
2-route corpus), and without CUDA each says so in one line and exits 0."""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from adapt.utils.paths import REPO_ROOT

BENCHMARKS = REPO_ROOT / "benchmarks"
STATE_PARTS = ("student", "student_dino_head", "teacher_dino_head")

pytestmark = pytest.mark.slow


def fingerprint(tensors) -> str:
    """As benchmarks/_pretrain_state.py fingerprints a module: float32 values in name order."""
    h = hashlib.sha1()
    for k in sorted(tensors):
        h.update(k.encode() + tensors[k].float().numpy().tobytes())
    return h.hexdigest()


def script(name: str, *args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    return subprocess.run([sys.executable, str(BENCHMARKS / name), *args], capture_output=True, text=True, env=env, timeout=timeout, cwd=REPO_ROOT)


def ok(done: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done


@pytest.fixture(scope="module")
def scripts():
    """gpu_check.py and gpu_pretrain.py as modules of this process (benchmarks/ on the path, as
    when they run), for what needs no subprocess."""
    sys.path.insert(0, str(BENCHMARKS))
    try:
        yield importlib.import_module("gpu_check"), importlib.import_module("gpu_pretrain")
    finally:
        sys.path.remove(str(BENCHMARKS))


@pytest.mark.parametrize("which, says", [(0, "gpu-check: no CUDA device"), (1, "gpu-pretrain: no CUDA device")])
def test_without_cuda_one_line_and_exit_0(scripts, monkeypatch, capsys, which, says):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert scripts[which].main([]) == 0
    out = capsys.readouterr().out
    assert out.startswith(says) and out.count("\n") == 1, out


def test_a_dry_run_never_writes_the_committed_report_or_checkpoint(scripts, capsys):
    gpu_check, gpu_pretrain = scripts
    with pytest.raises(SystemExit) as e:
        gpu_check.main(["--dry-run", "--out", str(REPO_ROOT / "reports" / "bench")])
    assert e.value.code == 2 and "give it an --out other than reports/bench" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        gpu_pretrain.main(["--dry-run", "--checkpoint", str(REPO_ROOT / "experiments" / "pretrain" / "generic_vits16.safetensors")])
    assert e.value.code == 2 and "give it a --checkpoint outside experiments/pretrain" in capsys.readouterr().err


def test_the_budget_skips_what_no_longer_fits_and_goes_on_after_a_failure(scripts):
    budget = scripts[0].Budget(60)
    assert budget.run("fits", 1, lambda: 7) == 7
    assert budget.run("too long", 120, lambda: pytest.fail("ran")) is None and "the part takes about 120 s" in budget.skipped["too long"]
    assert budget.run("breaks", 1, lambda: 1 / 0) is None and budget.failed == {"breaks": "division by zero"}
    assert budget.run("after it", 1, lambda: 8) == 8 and set(budget.times) == {"fits", "breaks", "after it"}


@pytest.fixture(scope="module")
def check(tmp_path_factory):
    out = tmp_path_factory.mktemp("gpu_check")
    done = ok(script("gpu_check.py", "--dry-run", "--out", str(out), "--budget-s", "900"))
    return done.stdout, (out / "compute_cuda.md").read_text(), json.loads((out / "compute_cuda.json").read_text())


def test_every_part_runs_and_reports_its_row(check):
    stdout, md, data = check
    assert data["budget"]["skipped"] == {} and data["budget"]["failed"] == {}
    # each part printed its own time
    assert all(f"[gpu-check] {part}: " in stdout for part in data["budget"]["parts_s"]) and "all checks passed" in stdout
    steps = data["steps"]
    assert set(steps) == {"joint fp32", "dora_joint fp32", "dora_distill fp32", "head fp32", "joint fp32 compiled"}
    for key in ("joint fp32", "dora_joint fp32", "dora_distill fp32", "joint fp32 compiled"):
        assert steps[key]["samples_per_s"] > 0 and 0 < steps[key]["fraction_of_peak"] and steps[key]["loss"] == steps[key]["loss"]
    assert "2 clips x 2 frames" in steps["dora_joint fp32"]["shape"] and steps["dora_distill fp32"]["shape"].startswith("2 clips")
    assert all(r["images_per_s"] > 0 for r in data["extraction"].values()) and len(data["extraction"]) == 2
    cells = data["st_lucia"]["fp32"]
    assert [c["steps"] for c in cells] == [0, 2200, 560, 2200] and all(c["minutes"] > 0 for c in cells)
    for row in (
        "GEMM",
        "joint step, multi-crop DINO",
        "joint step, DoRA",
        "torch.compile",
        "extraction",
        "DDP through torchrun",
        "Kill and resume",
        "St Lucia",
    ):
        assert row in md, row


def test_ddp_ranks_end_with_identical_weights(check):
    ddp = check[2]["ddp"]
    assert ddp["ok"] and ddp["ranks"] == 2 and ddp["backend"] == "gloo"
    # two ranks on different batches: identical only because DDP averaged their gradients
    assert ddp["identical"] and ddp["distinct_batches"] and ddp["changed"] and len(set(ddp["fingerprints"])) == 1


def test_a_killed_run_resumes_onto_the_unkilled_losses(check):
    r = check[2]["resume"]
    assert r["ok"] and r["logged_steps"] and 0 < r["resumed_from_step"] < r["steps"]
    # on CPU the resume is exact; the tolerance is CUDA's concern
    assert r["max_rel_diff_after_resume"] <= r["rtol"] == 1e-6 and len(r["losses"]["resumed"]) == r["steps"]


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """Two dry-run sessions in one folder: the first replaces the copied checkpoint whatever
    its monitor says, the second continues from what the first wrote."""
    out = tmp_path_factory.mktemp("gpu_pretrain")

    def session(*extra):
        ok(script("gpu_pretrain.py", "--dry-run", "--out", str(out), "--minutes", "5", "--max-steps", "2", *extra))
        return json.loads(sorted((out / "runs" / "gpu_pretrain").glob("*/gpu_pretrain.json"))[-1].read_text())

    first = session("--commit", "always")
    state = load_file(str(out / "generic_vits16.train.safetensors"))
    written = {p: fingerprint({k[len(p) + 1 :]: v for k, v in state.items() if k.startswith(p + ".")}) for p in STATE_PARTS}
    first_files = (out / "generic_vits16.md").read_text(), (out / "generic_vits16.safetensors").read_bytes()
    return out, (first, session()), written, *first_files


def test_student_teacher_and_heads_carry_over_between_sessions(sessions):
    out, (first, second), written, _, _ = sessions
    assert first["committed"] and first["carried"].startswith("student copied from the teacher")
    assert second["carried"].startswith("student, both DINO heads and the centre carried over")
    assert second["started"] == written  # what the second session trained from is what the first wrote


def test_the_card_lists_every_session_and_the_checkpoint_moves_only_when_beaten(sessions):
    out, (first, second), _, first_card, first_sha = sessions
    assert "## Sessions" in first_card and "1. `adapt pretrain configs/pretrain/generic.yaml`: 1400 optimiser steps" in first_card
    assert "2. GPU session on CPU (dry run): 2 steps" in first_card and "AdamW restarted from zero moments" in first_card
    card, sha = (out / "generic_vits16.md").read_text(), (out / "generic_vits16.safetensors").read_bytes()
    assert second["committed"] == (second["end_mean_r1"] > second["start_mean_r1"])
    assert (card == first_card and sha == first_sha) != second["committed"]
    if second["committed"]:
        assert "3. GPU session on CPU (dry run)" in card
    # the candidate of every session stays in its run dir, with its card
    assert all((Path(r["run_dir"]) / "candidate.md").is_file() for r in (first, second))
