"""The multi-process checks of gpu_check.py: DDP under torchrun, and kill and resume of
``adapt train`` on the device."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import torch
from _common import ROOT
from _gpu_steps import describe
from _step import StepShape, build_step, make_batch

SCRIPT = Path(__file__).resolve().parent / "gpu_check.py"
# bit-identity is not expected on CUDA (see kill_resume); CPU resumes exactly
RESUME_RTOL = {"cuda": 0.02, "cpu": 1e-6}


def _env(dry: bool) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # one thread per process: on CPU the same reduction order in every process, and no
    # oversubscription of a shared machine by the ranks and runs side by side
    return env | {"OMP_NUM_THREADS": "1"} if dry else env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fingerprint(*modules: torch.nn.Module) -> str:
    h = hashlib.sha1()
    for m in modules:
        for t in m.state_dict().values():
            h.update(t.detach().float().cpu().numpy().tobytes())
    return h.hexdigest()


def ddp_check(dry: bool, out: Path, timeout: float) -> dict:
    """``ranks`` processes under torchrun (every GPU of the machine; 2 on CPU) train a few
    steps through DistributedDataParallel on different batches; rank 0 writes what it saw."""
    ranks = 2 if dry else max(1, torch.cuda.device_count())
    result = out / "ddp.json"
    cmd = [sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={ranks}", f"--master_port={_free_port()}", "--master_addr=127.0.0.1"]
    cmd += [str(SCRIPT), "--ddp-worker", str(result)] + (["--dry-run"] if dry else [])
    done = subprocess.run(cmd, env=_env(dry), capture_output=True, text=True, timeout=timeout)
    if done.returncode or not result.is_file():
        return {"ok": False, "ranks": ranks, "error": (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]}
    return json.loads(result.read_text())


def ddp_worker(result: Path, dry: bool) -> None:
    """One rank: NCCL on CUDA (gloo on CPU) also for one rank, the student wrapped as
    adapt.training.distributed wraps it, each rank its own batches."""
    import torch.distributed as dist
    from torch.nn.parallel import DistributedDataParallel

    cuda = torch.cuda.is_available() and not dry
    dist.init_process_group("nccl" if cuda else "gloo")
    rank, size, local = dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0"))
    device = torch.device("cuda", local) if cuda else torch.device("cpu")
    if cuda:
        torch.cuda.set_device(device)
    torch.manual_seed(0)
    if dry:
        shape = StepShape(2, 2, (32,), (32, 16), (64, 64, 32), 0.0, False, 1e-3, clusters=4, depth=2, image=32)
    else:
        shape = StepShape(16, 8, (224,), (224,) + (112,) * 4, (4096, 2048, 256), 0.0, False, 1e-3)
    wrap = lambda s: DistributedDataParallel(s, device_ids=[local] if cuda else None, find_unused_parameters=False)
    step = build_step(device, "bf16" if cuda else "fp32", shape, wrap=wrap)
    start = fingerprint(step.student)
    gen = torch.Generator().manual_seed(1000 + rank)
    batches = [make_batch(shape, gen) for _ in range(3)]
    for b in batches:
        step.run(b)
    if cuda:
        torch.cuda.synchronize()
    mine = {"weights": fingerprint(step.student, step.teacher), "batch": hashlib.sha1(batches[0]["student"][0].numpy().tobytes()).hexdigest()}
    seen: list = [None] * size
    dist.all_gather_object(seen, mine)
    if rank == 0:
        weights = {s["weights"] for s in seen}
        report = {
            "ranks": size,
            "backend": dist.get_backend(),
            "steps": len(batches),
            "shape": describe(shape),
            "identical": len(weights) == 1,
            "changed": fingerprint(step.student) != start,
            "distinct_batches": len({s["batch"] for s in seen}) == size,
            "fingerprints": [s["weights"] for s in seen],
        }
        report["ok"] = report["identical"] and report["changed"] and report["distinct_batches"]
        result.write_text(json.dumps(report))
    dist.destroy_process_group()


def _rows(run_dir: Path) -> list[dict]:
    log = run_dir / "train_log.jsonl"
    rows = []
    for line in log.read_text().splitlines() if log.is_file() else []:
        try:
            rows.append(json.loads(line))
        except ValueError:  # a line cut short by the kill
            pass
    return rows


def _last_line(log: Path, default: str) -> str:
    lines = log.read_text().strip().splitlines() if log.is_file() else []
    return lines[-1] if lines else default


def resume_args(world: Path, out: Path, dry: bool) -> list[str]:
    """configs/paper.yaml (joint, DoRA, SALAD) on a rendered world with small batches, in the
    precision adapt picks on a bf16 GPU (bf16); toy sizes on CPU."""
    common = [
        "data.format=generic",
        f"data.root={world}",
        "data.database=day",
        "data.queries=[day_offset]",
        "data.match=radius",
        "data.radius_m=3.5",
        f"out_dir={out}",
        "cache.descriptors_dir=",
        "train.epochs=1",
        "train.steps_per_epoch=12" if dry else "train.steps_per_epoch=30",
        "train.checkpoint_every=4" if dry else "train.checkpoint_every=10",
    ]
    if dry:
        tiny = ["model.weights=none", "model.depth=2", "data.image_size=[32,32]", "crops.global_size=32", "crops.local_size=16", "crops.n_local=2"]
        tiny += ["dino.out_dim=64", "dino.hidden=64", "dino.bottleneck=32", "train.batch_ret=4", "train.batch_dist=2", "video.clip_len=2"]
        tiny += [f"head.salad.{k}" for k in ("clusters=4", "cluster_dim=8", "token_dim=16", "hidden=32")] + ["runtime.precision=fp32", "eval.batch_size=16"]
        return ["configs/paper.yaml", *common, *tiny]
    generic = ROOT / "experiments" / "pretrain" / "generic_vits16.safetensors"
    sizes = ["train.batch_ret=16", "train.batch_dist=4", "video.clip_len=4", "runtime.precision=bf16", "runtime.num_workers=4", "eval.batch_size=64"]
    return ["configs/paper.yaml", *common, f"model.weights={generic}", *sizes]


def kill_resume(dry: bool, work: Path, timeout: float) -> dict:
    """An unkilled run and one SIGKILLed after a checkpoint, side by side, then the killed one
    resumed (``adapt train --resume``); their losses per step compared.

    Bit-identity is not expected on CUDA: cuBLAS and cuDNN choose their kernels per process
    (heuristics, split-K, workspace), and the backward of the fused attention and of gathers
    and scatters adds with atomics in whatever order the threads arrive, so two unkilled runs
    already differ in the last bits, which bf16 rounding and the steps that follow amplify."""
    from adapt.synth import render_route

    deadline = time.monotonic() + timeout
    world = work / "world"
    if not (world / "world.json").is_file():
        render_route(world, seed=0, frames=40 if dry else 120, traversals=("day", "day_offset"), image_size=(48, 48) if dry else (224, 224), progress=False)
    args = resume_args(world, work / "runs", dry)
    steps, kill_at = (12, 6) if dry else (30, 12)  # a checkpoint after steps 4 (10) is last.pt once step 5 (11) runs
    train = [sys.executable, "-m", "adapt", "train"]
    logs = {name: open(work / f"{name}.log", "w") for name in ("full", "killed")}  # a pipe nobody reads could fill and stall a run
    full, killed = (subprocess.Popen([*train, *args, f"name={n}"], stdout=f, stderr=subprocess.STDOUT, env=_env(dry), cwd=ROOT) for n, f in logs.items())
    run_dir = work / "runs" / "killed"
    try:
        while killed.poll() is None and len(_rows(run_dir)) < kill_at and time.monotonic() < deadline:
            time.sleep(0.005)
        ended = killed.poll()
        killed.send_signal(signal.SIGKILL)
        killed.wait()
        full.wait(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        for proc in (full, killed):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        for f in logs.values():
            f.close()
    if ended:
        return {"ok": False, "error": _last_line(work / "killed.log", "adapt train failed")}
    ckpt = run_dir / "checkpoints" / "last.pt"
    state = torch.load(ckpt, map_location="cpu", weights_only=True) if ckpt.is_file() else {"global_step": 0}
    if ended is not None or not 0 < state["global_step"] < steps:
        return {
            "ok": False,
            "error": f"the kill missed: {'the run had ended' if ended is not None else 'no checkpoint in time'} (last.pt at step {state['global_step']})",
        }
    resumed = subprocess.run(
        [*train, "--resume", str(run_dir)], capture_output=True, text=True, env=_env(dry), cwd=ROOT, timeout=max(1.0, deadline - time.monotonic())
    )
    if full.returncode:
        return {"ok": False, "error": _last_line(work / "full.log", "adapt train failed")}
    if resumed.returncode:
        return {"ok": False, "error": (resumed.stderr.strip().splitlines() or ["adapt train --resume failed"])[-1]}
    ref = {r["global_step"]: r["loss"] for r in _rows(work / "runs" / "full")}
    got = {r["global_step"]: r["loss"] for r in _rows(run_dir)}
    rel = {k: abs(got[k] - ref[k]) / max(abs(ref[k]), 1e-12) for k in ref if k in got}
    at = state["global_step"]
    before = max((v for k, v in rel.items() if k <= at), default=0.0)
    after = max((v for k, v in rel.items() if k > at), default=float("nan"))
    rtol = RESUME_RTOL["cpu" if dry else "cuda"]
    return {
        "steps": steps,
        "resumed_from_step": at,
        "logged_steps": sorted(got) == list(range(1, steps + 1)),
        "max_rel_diff_before_kill": before,
        "max_rel_diff_after_resume": after,
        "rtol": rtol,
        "precision": "fp32" if dry else "bf16",
        "ok": sorted(got) == list(range(1, steps + 1)) and after <= rtol,
        "losses": {"unkilled": [ref[k] for k in sorted(ref)], "resumed": [got[k] for k in sorted(got)]},
    }
