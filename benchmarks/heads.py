"""CPU cost of the SALAD head, its Sinkhorn step and the DINO projection head.

Writes reports/bench/heads.md. Run from the repository root: ``python benchmarks/heads.py``
(about a minute on two cores).

Timings run in this process with the default allocator. Memory is measured in a child
process (``--memory``) as the growth of the resident set during one step after a warm-up
step: the kernel's peak-RSS mark (VmHWM) is reset through /proc/self/clear_refs and compared
with the RSS just before the step. The child pins glibc's mmap threshold at 64 KiB, so every
tensor buffer is its own mapping and returns to the kernel when freed (a warm heap would
otherwise hide the step's allocations); the page faults that costs would distort timings,
hence the separate process.
"""

from __future__ import annotations

import ctypes
import datetime
import gc
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import timm
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from adapt.losses import dino_loss, info_nce  # noqa: E402
from adapt.models.dino_head import DINOHead  # noqa: E402
from adapt.models.heads.salad import SALAD, salad_log_marginals  # noqa: E402
from adapt.models.heads.sinkhorn import sinkhorn  # noqa: E402
from adapt.utils.io import atomic_write_text  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "reports" / "bench" / "heads.md"
WARMUP, RUNS = 2, 7
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def pin_malloc() -> bool:
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    return bool(libc.mallopt(_M_MMAP_THRESHOLD, 1 << 16)) and bool(libc.mallopt(_M_TRIM_THRESHOLD, 1 << 16))


def _status_kib(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    raise KeyError(key)


def peak_rss_mib(step) -> float | None:
    """Peak resident-set growth (MiB) while ``step()`` runs, or None where Linux's peak reset
    is unavailable."""
    gc.collect()
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return None
    before = _status_kib("VmRSS")
    step()
    return (_status_kib("VmHWM") - before) / 1024


# process CPU seconds and wall seconds of all timed runs: their ratio over the thread count is
# the share of the cores this benchmark actually got, the tell-tale of a busy machine
_USAGE = [0.0, 0.0]


def timed_ms(step) -> list[float]:
    for _ in range(WARMUP):
        step()
    times = []
    for _ in range(RUNS):
        cpu, t = time.process_time(), time.perf_counter()
        step()
        wall = time.perf_counter() - t
        _USAGE[0] += time.process_time() - cpu
        _USAGE[1] += wall
        times.append(wall * 1e3)
    return times


def fmt(times: list[float]) -> tuple[str, str]:
    return f"{statistics.median(times):.1f}", f"{min(times):.1f}-{max(times):.1f}"


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def salad_step(m: int, bf16: bool, b: int = 64, n: int = 196, c: int = 384):
    torch.manual_seed(0)
    head = SALAD(c, clusters=m, cluster_dim=128, token_dim=256).train()
    patches = torch.randn(b, n, c, requires_grad=True)
    cls = torch.randn(b, c, requires_grad=True)

    def step():
        head.zero_grad(set_to_none=True)
        patches.grad = cls.grad = None
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            desc = head(patches, cls, (14, 14))
        # anchors and positives are the two halves of the batch, as in the retrieval branch
        info_nce(desc[: b // 2], desc[b // 2 :]).backward()

    return step


def sinkhorn_step(m: int, n: int, b: int = 64):
    scores = torch.randn(b, m + 1, n, requires_grad=True)
    log_bins, log_patches = salad_log_marginals(n, m, 1e-3)

    def step():
        scores.grad = None
        sinkhorn(scores, log_bins, log_patches, iters=3).exp().sum().backward()

    return step


def vit_forward(b: int = 16):
    torch.manual_seed(0)
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0).train()
    x = torch.randn(b, 3, 224, 224)

    def step():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            vit.forward_features(x)

    return step


def dino_head_step(out_dim: int, student_rows: int, teacher_rows: int):
    """Student head forward + backward on ``student_rows`` CLS tokens; with ``teacher_rows``
    also the teacher head's forward without gradient and the DINO loss between the two."""
    torch.manual_seed(0)
    student, teacher = DINOHead(384, out_dim=out_dim), DINOHead(384, out_dim=out_dim)
    xs, xt = torch.randn(student_rows, 384), torch.randn(teacher_rows, 384)
    center = torch.zeros(1, out_dim)
    n_global = max(teacher_rows // 16, 1)

    def step():
        student.zero_grad(set_to_none=True)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            s = student(xs)
            with torch.no_grad():
                t = teacher(xt)
        if teacher_rows:
            loss = dino_loss(s, t, center, n_global=n_global, n_student=student_rows // 16)
        else:
            loss = s.float().sum()
        loss.backward()

    return step


def cases() -> dict:
    """Benchmark name -> builder of its step, in report order."""
    out = {}
    for m in (64, 256):
        for bf16 in (False, True):
            out[f"salad/{m}/{'bf16' if bf16 else 'fp32'}"] = lambda m=m, bf16=bf16: salad_step(m, bf16)
    for m in (64, 256):
        for n in (196, 392):
            out[f"sinkhorn/{m}/{n}"] = lambda m=m, n=n: sinkhorn_step(m, n)
    out["vit"] = vit_forward
    for out_dim in (65536, 4096):
        out[f"dino/{out_dim}/head"] = lambda d=out_dim: dino_head_step(d, 16, 0)
        out[f"dino/{out_dim}/multicrop"] = lambda d=out_dim: dino_head_step(d, 160, 32)
    return out


def measure_memory() -> None:
    """Child process: print {name: peak MiB or null} as JSON."""
    pinned = pin_malloc()
    result = {"pinned": pinned}
    for name, build in cases().items():
        step = build()
        step()
        result[name] = peak_rss_mib(step)
        del step
    print(json.dumps(result))


def main() -> None:
    started = time.perf_counter()
    load = os.getloadavg()[0]
    child = subprocess.run([sys.executable, __file__, "--memory"], capture_output=True, text=True, check=True)
    mem = json.loads(child.stdout.strip().splitlines()[-1])
    times = {name: timed_ms(build()) for name, build in cases().items()}

    def mib(name):
        return "n/a" if mem.get(name) is None else f"{mem[name]:.0f}"

    lines = [
        "# Head benchmarks",
        "",
        "Generated by `python benchmarks/heads.py`.",
        "",
        f"- machine: {cpu_model()}, {os.cpu_count()} cores, torch threads {torch.get_num_threads()}; "
        f"1-minute load average {load:.2f} at the start and {os.getloadavg()[0]:.2f} at the end "
        f"(this benchmark alone accounts for about {torch.get_num_threads()}; other work on the machine "
        "inflates medians, the minimum is the least affected)",
        f"- torch {torch.__version__}, timm {timm.__version__}, Python {platform.python_version()}",
        f"- date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"- timing: median and min-max over {RUNS} runs after {WARMUP} warm-up runs, wall clock; the timed "
        f"runs got {100 * _USAGE[0] / _USAGE[1] / torch.get_num_threads():.0f}% of {torch.get_num_threads()} "
        "cores (process CPU time over wall time)",
        "- memory: peak resident-set growth during one step after a warm-up step, in a separate process "
        "(VmHWM reset through /proc/self/clear_refs; glibc mmap threshold pinned at 64 KiB: "
        f"{'yes' if mem['pinned'] else 'no, so numbers are lower bounds'})",
        "",
        "## SALAD forward + backward",
        "",
        "Batch 64, 196 patches (ViT-S/16 at 224 px), C = 384, l = 128, g = 256, training mode, "
        "InfoNCE over the two halves of the batch, gradients to the patch tokens (joint training).",
        "",
        "| clusters m | descriptor | precision | median ms | min-max ms | peak MiB |",
        "|---:|---:|---|---:|---:|---:|",
    ]
    for m in (64, 256):
        for prec in ("fp32", "bf16"):
            name = f"salad/{m}/{prec}"
            med, rng = fmt(times[name])
            label = "bf16 autocast" if prec == "bf16" else "fp32"
            lines.append(f"| {m} | {m * 128 + 256} | {label} | {med} | {rng} | {mib(name)} |")
    lines += [
        "",
        "## Sinkhorn memory is O(B n m)",
        "",
        "Three log-space iterations on (64, m + 1, n) scores, forward + backward, fp32. Constant "
        "bytes per element of one (B, m + 1, n) plan while n and m vary means memory linear in B * n * m.",
        "",
        "| m | n | B * n * (m + 1) | median ms | peak MiB | bytes / element |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for m in (64, 256):
        for n in (196, 392):
            name = f"sinkhorn/{m}/{n}"
            elems = 64 * n * (m + 1)
            per = "n/a" if mem.get(name) is None else f"{mem[name] * 2**20 / elems:.1f}"
            lines.append(f"| {m} | {n} | {elems:,} | {fmt(times[name])[0]} | {mib(name)} | {per} |")
    vit_med = statistics.median(times["vit"])
    lines += [
        "",
        "## DINO head versus the backbone",
        "",
        f"ViT-S/16 forward at 224 px, batch 16, bf16 autocast: **{vit_med:.0f} ms** median "
        f"({fmt(times['vit'])[1]} ms, peak {mib('vit')} MiB), the reference for the ratios below. "
        "bf16 autocast throughout. `head only`: forward + backward of the student head on 16 CLS tokens. "
        "`multi-crop step`: one distillation step's head work for 16 images with 2 global + 8 local crops, "
        "i.e. the student head forward + backward on 160 rows, the teacher head forward on 32 rows without "
        "gradient, and the DINO loss.",
        "",
        "| output dim | workload | median ms | min-max ms | x ViT-S forward | peak MiB |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for out_dim in (65536, 4096):
        for key, label in (("head", "head only"), ("multicrop", "multi-crop step")):
            name = f"dino/{out_dim}/{key}"
            med, rng = fmt(times[name])
            ratio = statistics.median(times[name]) / vit_med
            lines.append(f"| {out_dim} | {label} | {med} | {rng} | {ratio:.2f} | {mib(name)} |")
    lines += [
        "",
        "65536 prototypes are DINO's setting; 4096 is the documented CPU option (`dino.out_dim=4096`): "
        "the last layer and the loss's softmax scale linearly with the output width, and the weight "
        "normalisation re-normalises the whole (out_dim, 256) matrix on every forward.",
        "",
        f"Total benchmark time: {time.perf_counter() - started:.0f} s.",
        "",
    ]
    atomic_write_text(OUT, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    if "--memory" in sys.argv[1:]:
        measure_memory()
    else:
        main()
