"""Is ``precision=auto`` the faster choice on this machine? bf16 against fp32, in one process.

    python benchmarks/precision.py [--runs 3]

``auto`` is bf16 where the device multiplies bf16 natively (AMX-BF16, AVX512-BF16, bf16 GPUs)
and fp32 elsewhere (``adapt.utils.device.native_bf16``). This measures, under both
precisions: one ViT-S/16 linear layer of a 32-image batch (6304 x 384 against 1152 outputs)
as a plain matmul and under autocast; descriptor extraction of ViT-S/16 + SALAD at 224 px,
batch 32, through evaluation's own forward; and the joint training step of compute.md. Each
CPU kind keeps its own section: the machine's rows replace those of the same kind, and the
other kinds' stay (reports/bench/precision.json holds them all).
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from _common import BENCH, fmt, machine, timed, write
from _step import JOINT, build_step, make_batch, vpr

from adapt.models.inference import inference_forward
from adapt.utils.device import autocast, native_bf16, resolve_precision


def cpu_kind(info: dict) -> str:
    """The kind of CPU the numbers hold for: vendor and its bf16 instructions."""
    vendor = "AMD" if "AMD" in info["cpu"] else "Intel" if "Intel" in info["cpu"] else info["cpu"]
    isa = "AMX-BF16" if info["amx_bf16"] else "AVX512-BF16" if info["avx512_bf16"] else f"no native bf16 (ATen {torch.backends.cpu.get_cpu_capability()})"
    return f"{vendor}, {isa}"


def linear(precision: str, runs: int, matmul: bool) -> dict:
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    x, w = torch.randn(6304, 384), torch.randn(1152, 384)
    if matmul:
        x, w = x.to(dtype), w.to(dtype)
        return timed(lambda: x @ w.T, runs=runs)
    with autocast(torch.device("cpu"), precision):
        return timed(lambda: torch.nn.functional.linear(x, w), runs=runs)


def extraction(precision: str, runs: int) -> dict:
    model = vpr(torch.device("cpu")).eval()
    x = torch.randn(32, 3, 224, 224)
    forward = inference_forward(model, torch.device("cpu"), precision)
    with torch.no_grad():
        return timed(lambda: forward(x), runs=runs)


def train_step(precision: str, runs: int) -> dict:
    step = build_step(torch.device("cpu"), precision, JOINT, lambda s, t: None)
    batch = make_batch(JOINT)
    return timed(lambda: step.run(batch), runs=runs)


FIGURES = {  # label -> measure(precision, runs)
    "ViT-S linear 6304x384x1152, plain matmul": lambda p, r: linear(p, r, True),
    "ViT-S linear 6304x384x1152, under autocast": lambda p, r: linear(p, r, False),
    "extraction ViT-S/16 + SALAD, 224 px, batch 32 (adapt eval)": extraction,
    "joint train step, 16 pairs + 8 clips (adapt train)": train_step,
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--runs", type=int, default=3)
    args = p.parse_args()
    torch.manual_seed(0)
    info = machine()
    kind = cpu_kind(info)
    auto = resolve_precision("auto", torch.device("cpu"))
    t0 = time.perf_counter()
    rows = {}
    for label, measure in FIGURES.items():
        rows[label] = {}
        for prec in ("fp32", "bf16"):
            rows[label][prec] = measure(prec, args.runs)
            # emulated bf16 can take many minutes a figure: the log shows what is done so far
            print(f"{label}, {prec}: median {rows[label][prec]['median'] * 1e3:.1f} ms", flush=True)
    section = {"machine": info, "auto": auto, "native_bf16": native_bf16(torch.device("cpu")), "rows": rows, "seconds": time.perf_counter() - t0}
    path = BENCH / "precision.json"
    kinds = json.loads(path.read_text())["kinds"] if path.is_file() else {}
    kinds[kind] = section
    body = []
    for name, s in kinds.items():
        m = s["machine"]
        body += [
            f"## {name}",
            "",
            f"{m['cpu']} ({m['cores']} cores), torch {m['torch']}, {m['date']}: `precision=auto` resolves to **{s['auto']}** here.",
            "",
            "| figure | fp32 median (min-max) | bf16 median (min-max) | bf16 / fp32 time | auto | auto is the faster |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for label, r in s["rows"].items():
            ratio = r["bf16"]["median"] / r["fp32"]["median"]
            faster = "bf16" if ratio < 1 else "fp32"
            body.append(
                f"| {label} | {fmt(r['fp32'], 1e3, ' ms')} | {fmt(r['bf16'], 1e3, ' ms')} | {ratio:.2f} | {s['auto']} | "
                f"{'yes' if faster == s['auto'] else 'no'} |"
            )
        body.append("")
    write("precision", "Precision: bf16 against fp32, per CPU kind", "\n".join(body), {"kinds": kinds})


if __name__ == "__main__":
    main()
