"""The GPU acceptance run (issue 24 §3): `make gpu-check`, at most 8 minutes on one GPU.

    python benchmarks/gpu_check.py [--budget-s 450]
    python benchmarks/gpu_check.py --dry-run [--out DIR]      # CPU, toy sizes (tests/benchmarks)

On CUDA, in this order, each part printing its time: the GPU and the versions; the bf16 and
fp16 GEMM peaks; the joint ViT-S/16 + SALAD step at the paper's batches (64 pairs, 16
distillation samples of 1 global 224 px + 8 local 112 px crops) and DoRA's step on 8-frame
clips, in bf16 autocast and in fp16 with a grad scaler, eager (samples/s, fraction of the
bf16 peak, peak memory, whether it fits a 24 GB card); batch extraction at 224 and 320 px;
DDP through torchrun and NCCL on every GPU (identical weights across ranks); SIGKILL and
resume of ``adapt train`` (losses within a stated tolerance of an unkilled run); the joint
step torch.compiled, in a child process that the budget can stop; and the time of each Table
I cell on St Lucia extrapolated from them. Writes reports/bench/compute_cuda.md and .json.

A part whose estimate no longer fits ``--budget-s`` is skipped with a note. Exit status 1
when a check fails (a part errors, ranks differ, the resumed losses leave the tolerance).
Without CUDA it says so in one line and exits 0. ``--dry-run`` runs every part on CPU at toy
sizes (gloo for DDP, torch.compile's eager backend) and writes to ``--out`` (default: a new
temp folder), never to reports/.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import torch
from _common import BENCH, write
from _gpu_report import body
from _gpu_runs import ddp_check, ddp_worker, kill_resume
from _gpu_steps import augmentation, extraction, head_step, peaks, shapes, st_lucia_cells, train_step, versions

from adapt.utils.io import atomic_write_json, first_line

NO_CUDA = "gpu-check: no CUDA device here (torch.cuda.is_available() is False): nothing to check, see docs/reproducing.md"


class Budget:
    """Runs parts while their estimate fits what is left of ``seconds``; records each part's
    time, the parts skipped and the parts that failed (with the first line of their error)."""

    def __init__(self, seconds: float):
        self.t0, self.seconds = time.monotonic(), seconds
        self.times: dict[str, float] = {}
        self.skipped: dict[str, str] = {}
        self.failed: dict[str, str] = {}

    def left(self) -> float:
        return self.seconds - (time.monotonic() - self.t0)

    def run(self, name: str, estimate_s: float, fn):
        if self.left() < estimate_s:
            self.skipped[name] = f"{self.left():.0f} s of the budget left, the part takes about {estimate_s:.0f} s"
            print(f"[gpu-check] {name}: skipped ({self.skipped[name]})", flush=True)
            return None
        t = time.monotonic()
        try:
            result = fn()
        except Exception as e:  # noqa: BLE001 - one failed part must not cost the others
            traceback.print_exc()
            self.failed[name] = first_line(e)
            result = None
        self.times[name] = time.monotonic() - t
        status = f"FAILED: {self.failed[name]}" if name in self.failed else "ok"
        print(f"[gpu-check] {name}: {self.times[name]:.1f} s, {status} ({time.monotonic() - self.t0:.0f} of {self.seconds:.0f} s used)", flush=True)
        return result


def compile_row(precision: str, dry: bool, peak: float, budget: Budget, work: Path) -> dict:
    """The paper's joint step with its ViTs torch.compiled, in a child process (its own
    process group) killed when the budget runs out: compiling has no progress to wait on."""
    out = work / f"compile_{precision}.json"
    cmd = [sys.executable, __file__, "--compile-row", precision, "--json", str(out), "--peak", str(peak)] + (["--dry-run"] if dry else [])
    child = subprocess.Popen(cmd, start_new_session=True)
    try:
        child.wait(timeout=max(1.0, budget.left() - 5))
    except subprocess.TimeoutExpired:
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
        return {"error": "still compiling when the budget ran out"}
    if child.returncode or not out.is_file():
        raise RuntimeError(f"the compiled step's process exited with {child.returncode}")
    return json.loads(out.read_text())


def run_parts(dry: bool, budget: Budget, work: Path) -> dict:
    device = torch.device("cpu") if dry else torch.device("cuda", 0)
    steps, runs, data = shapes(dry), (2 if dry else 10), {"dry_run": dry}
    est = (lambda cuda_s, cpu_s: cpu_s) if dry else (lambda cuda_s, cpu_s: cuda_s)
    data["versions"] = budget.run("versions", est(5, 1), lambda: versions(device))
    # fp16 autocast is CUDA's, and a CPU without AMX only emulates bf16: the dry run is fp32
    precisions = ("fp32",) if dry else ("bf16", "fp16")
    data["peak"] = budget.run("GEMM peak", est(20, 2), lambda: peaks(device, dry)) or {}
    peak = next(iter(data["peak"].values()), {}).get("gflops", float("nan"))
    rows = data["steps"] = {}
    for key, cuda_s in (("joint", 15), ("dora_joint", 25), ("dora_distill", 20)):
        for prec in precisions:
            rows[f"{key} {prec}"] = budget.run(f"{key} step {prec}", est(cuda_s, 5), lambda k=key, p=prec: train_step(device, p, steps[k], peak, runs))
    for prec in precisions:
        rows[f"head {prec}"] = budget.run(f"head step {prec}", est(5, 2), lambda p=prec: head_step(device, p, steps["joint"], runs))
    batch = 8 if dry else 128
    data["extraction"] = {
        px: budget.run(
            f"extraction {px} px", est(10, 2), lambda px=px: extraction(device, px, batch, peak, runs, *((4, 2, "fp32") if dry else (256, 12, "bf16")))
        )
        for px in ((32, 48) if dry else (224, 320))
    }
    data["augmentation"] = budget.run("CPU augmentation", est(10, 3), lambda: augmentation(steps["dora_joint"], (48, 64) if dry else (480, 640)))
    if device.type == "cuda":
        torch.cuda.empty_cache()  # what the steps above cached goes back to the child processes below
    data["ddp"] = budget.run("DDP through torchrun", est(60, 60), lambda: ddp_check(dry, work, min(180.0, max(10.0, budget.left()))))
    data["resume"] = budget.run("kill and resume", est(120, 120), lambda: kill_resume(dry, work, max(10.0, budget.left())))
    for prec in precisions:
        rows[f"joint {prec} compiled"] = budget.run(f"joint step {prec}, torch.compile", est(90, 30), lambda p=prec: compile_row(p, dry, peak, budget, work))
    workers = max(1, (os.cpu_count() or 2) - 2)
    ext = data["extraction"].get(32 if dry else 224)
    data["st_lucia"] = {p: st_lucia_cells(rows, ext, data["augmentation"], workers, p) for p in precisions[::-1]} | {"workers": workers}
    checks = {"ddp": (data["ddp"] or {}).get("ok"), "resume": (data["resume"] or {}).get("ok")}
    data["checks"] = checks
    data["budget"] = {"seconds": budget.seconds, "parts_s": budget.times, "skipped": budget.skipped, "failed": budget.failed}
    return data


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--budget-s", type=float, default=450.0, help="wall seconds for the parts (default 450: 8 minutes with start-up and the report)")
    p.add_argument("--dry-run", action="store_true", help="CPU, toy sizes, report to --out; what the tests run")
    p.add_argument("--out", default="", help="folder of compute_cuda.md/.json (default reports/bench; a dry run's: a new temp folder)")
    p.add_argument("--ddp-worker", metavar="JSON", help=argparse.SUPPRESS)  # one torchrun rank of ddp_check
    p.add_argument("--compile-row", choices=["bf16", "fp16", "fp32"], help=argparse.SUPPRESS)  # the child of compile_row
    p.add_argument("--json", help=argparse.SUPPRESS)
    p.add_argument("--peak", type=float, default=float("nan"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.budget_s <= 0:
        p.error(f"--budget-s must be > 0, got {args.budget_s:g}")
    if args.ddp_worker:
        ddp_worker(Path(args.ddp_worker), args.dry_run)
        return 0
    if args.compile_row:
        device = torch.device("cpu") if args.dry_run else torch.device("cuda", 0)
        shape = shapes(args.dry_run)["joint"]
        row = train_step(device, args.compile_row, shape, args.peak, 2 if args.dry_run else 10, "eager" if args.dry_run else "inductor")
        atomic_write_json(args.json, row)
        return 0
    if not args.dry_run and not torch.cuda.is_available():
        print(NO_CUDA)
        return 0
    out = Path(args.out) if args.out else (Path(tempfile.mkdtemp(prefix="gpu_check_")) if args.dry_run else BENCH)
    if args.dry_run and out.resolve() == BENCH.resolve():
        p.error("--dry-run writes toy figures: give it an --out other than reports/bench")
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    budget = Budget(args.budget_s)
    with tempfile.TemporaryDirectory(prefix="gpu_check_work_") as work:
        data = run_parts(args.dry_run, budget, Path(work))
    title = "GPU acceptance run: training steps, extraction, DDP and resume on CUDA" + (" (DRY RUN: CPU, toy sizes)" if args.dry_run else "")
    write("compute_cuda", title, body(data), data, script="gpu_check", folder=out)
    bad = [k for k, ok in data["checks"].items() if ok is False] + list(budget.failed)
    print(f"[gpu-check] {'FAILED: ' + ', '.join(bad) if bad else 'all checks passed'}; report {out / 'compute_cuda.md'}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
