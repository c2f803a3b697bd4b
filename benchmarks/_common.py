"""Shared by the performance benchmarks: machine description, timing, FLOP counts, reports.

Every figure is the median (and min-max) of several runs after warm-up, and every figure that
has a limit is divided by that limit measured in the same process (the GEMM peak), so the
ratios stay meaningful on a loaded or different machine.
"""

from __future__ import annotations

import contextlib
import datetime
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from adapt.utils.device import cpu_name, keep_freed_memory  # noqa: E402
from adapt.utils.io import atomic_write_json, atomic_write_text  # noqa: E402

# the allocator setting adapt's CLI makes at start-up, so the figures are those of `adapt ...`;
# BENCH_DEFAULT_MALLOC=1 leaves glibc's defaults, for the with/without comparison
MALLOC_TUNED = False if os.environ.get("BENCH_DEFAULT_MALLOC") == "1" else keep_freed_memory()

BENCH = ROOT / "reports" / "bench"


def machine() -> dict:
    cpu, flags = cpu_name(), set()
    try:
        flags = next((set(line.split(":", 1)[1].split()) for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("flags")), set())
    except OSError:
        pass
    ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    info = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "amx_bf16": "amx_bf16" in flags,
        "avx512_bf16": "avx512_bf16" in flags,
        "ram_gib": round(ram, 1),
        "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "malloc_keeps_freed_memory": MALLOC_TUNED,
    }
    for pkg in ("torch", "timm", "faiss-cpu", "numpy"):
        try:
            info[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            info[pkg] = None
    info["python"] = platform.python_version()
    info["date"] = datetime.date.today().isoformat()
    return info


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def timed(fn, runs: int = 5, warmup: int = 1, device: torch.device = torch.device("cpu")) -> dict:
    """Median, min and max wall seconds of ``fn()`` over ``runs`` after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    sync(device)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    return {"median": statistics.median(times), "min": min(times), "max": max(times), "runs": runs}


# square GEMMs and ViT-S/16's own (batch 32 x 197 tokens against its qkv, fc1 and fc2 weights):
# on AMX the skinny ViT shapes can run faster than a big square one, so the peak is the best
GEMM_SHAPES = ((4096, 4096, 4096), (2048, 2048, 2048), (6304, 384, 1152), (6304, 384, 1536), (6304, 1536, 384))


def gemm_peak(dtype: torch.dtype, device: torch.device, runs: int = 5, gemms: tuple[tuple[int, int, int], ...] = GEMM_SHAPES) -> dict:
    """Best matmul throughput over ``gemms``: the practical compute limit for this dtype."""
    shapes = {}
    for m, k, n in gemms:
        a = torch.randn(m, k, device=device).to(dtype)
        b = torch.randn(k, n, device=device).to(dtype)
        t = timed(lambda a=a, b=b: torch.matmul(a, b), runs=runs, warmup=2, device=device)
        shapes[f"{m}x{k}x{n}"] = {**t, "gflops": 2 * m * k * n / t["median"] / 1e9}
    best = max(shapes, key=lambda s: shapes[s]["gflops"])
    return {"gflops": shapes[best]["gflops"], "best_shape": best, "shapes": shapes}


def vit_flops(tokens: int, dim: int = 384, depth: int = 12, patch: int = 16, mlp_ratio: float = 4.0) -> float:
    """Forward FLOPs (2 per multiply-add) of a ViT on ``tokens`` tokens (CLS included):
    per block qkv + proj (4 N C^2), MLP (2 r N C^2), attention scores and mixing (2 N^2 C);
    plus the patch embedding."""
    n, c = tokens, dim
    block = 4 * n * c * c + 2 * mlp_ratio * n * c * c + 2 * n * n * c
    embed = (n - 1) * 3 * patch * patch * c
    return 2 * (depth * block + embed)


def salad_flops(patches: int, dim: int = 384, clusters: int = 64, cluster_dim: int = 128, token_dim: int = 256, hidden: int = 512) -> float:
    """Forward FLOPs of SALAD: the three MLPs and the P-weighted aggregation."""
    n = patches
    mlps = n * (dim * hidden + hidden * clusters) + n * (dim * hidden + hidden * cluster_dim) + (dim * hidden + hidden * token_dim)
    return 2 * (mlps + n * clusters * cluster_dim)


def dino_head_flops(dim: int = 384, hidden: int = 2048, bottleneck: int = 256, out_dim: int = 65536) -> float:
    return 2 * (dim * hidden + hidden * hidden + hidden * bottleneck + bottleneck * out_dim)


def fmt(t: dict, scale: float = 1.0, unit: str = "") -> str:
    return f"{t['median'] * scale:.3g}{unit} ({t['min'] * scale:.3g}-{t['max'] * scale:.3g})"


def write(name: str, title: str, body: str, data: dict, script: str | None = None, folder: Path = BENCH) -> Path:
    """reports/bench/<name>.md (with the command and machine) and <name>.json; ``script``
    names the generating script when it differs from ``name``; ``folder`` replaces
    reports/bench (dry runs)."""
    info = data.setdefault("machine", machine())
    header = (
        f"# {title}\n\nGenerated by `python benchmarks/{script or name}.py` on {info['cpu']} "
        f"({info['cores']} cores, AMX-bf16: {info['amx_bf16']}, {info['ram_gib']} GiB"
        + (f", GPU: {info['gpu']}" if info["gpu"] else "")
        + f"), torch {info['torch']}, timm {info['timm']}, faiss {info['faiss-cpu']}, {info['date']}.\n\n"
    )
    md = Path(folder) / f"{name}.md"
    atomic_write_text(md, header + body.rstrip() + "\n")
    atomic_write_json(Path(folder) / f"{name}.json", data)
    print(md.read_text())
    return md


@contextlib.contextmanager
def busy_cores(n: int) -> Iterator[None]:
    """``n`` busy-loop processes for the block: a CPU shared with other work, as a robot's
    is. They are killed on the way out, on an error or Ctrl-C too."""
    procs = []
    try:
        for _ in range(n):
            procs.append(subprocess.Popen([sys.executable, "-c", "while True: pass"]))
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def device_arg() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")
