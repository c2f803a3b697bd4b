"""The markdown of reports/bench/compute_cuda.md from gpu_check.py's figures."""

from __future__ import annotations

import math

from _common import fmt
from _gpu_runs import kill_resume
from _gpu_steps import CARD_GIB, CONTEXT_GIB, ST_LUCIA

STEPS = {
    "joint": "joint step, multi-crop DINO",
    "dora_joint": "joint step, DoRA",
    "dora_distill": "DoRA distillation alone (backbone regime)",
    "head": "head alone on cached tokens (frozen regime)",
}


def _versions(v: dict | None) -> list[str]:
    if not v:
        return ["(versions not read)"]
    keys = ("gpu", "gpus", "capability", "memory_gib", "multiprocessors", "driver", "cuda", "cudnn", "nccl", "torch", "triton", "timm", "python")
    return ["| | |", "| --- | --- |", *(f"| {k} | {v[k]} |" for k in keys if k in v)]


def _peak(peak: dict) -> list[str]:
    rows = ["| GEMM | median (min-max) | TFLOP/s |", "| --- | --- | --- |"]
    for dtype, p in peak.items():
        rows += [f"| {shape} {dtype} | {fmt(g, 1e3, ' ms')} | {g['gflops'] / 1e3:.1f} |" for shape, g in p["shapes"].items()]
    return rows


def _memory(r: dict) -> str:
    if "peak_reserved_gib" not in r:
        return "- | -"
    return f"{r['peak_allocated_gib']:.1f} / {r['peak_reserved_gib']:.1f} GiB | {'yes' if r['fits_24gb'] else '**no**'}"


def _steps(rows: dict) -> list[str]:
    out = [
        "| step | precision | median (min-max) | samples/s | TFLOP/s | fraction of peak | peak memory (allocated / reserved) | fits 24 GB |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key, r in rows.items():
        kind, prec, *compiled = key.split(" ")
        label = STEPS[kind] + (f": {r['shape']}" if r and "shape" in r else "") + (", torch.compile" if compiled else "")
        precision = {"bf16": "bf16 autocast", "fp16": "fp16 autocast + grad scaler", "fp32": "fp32 (dry run)"}[prec]
        if r is None:
            out.append(f"| {label} | {precision} | not run | | | | | |")
        elif "error" in r:
            out.append(f"| {label} | {precision} | {r['error']} | | | | {_memory(r)} |")
        elif "samples_per_s" not in r:  # the head step: time only
            out.append(f"| {label} | {precision} | {fmt(r, 1e3, ' ms')} | | | | - | - |")
        else:
            first = f"; first step {r['first_step_s']:.1f} s" if compiled else ""
            first += "" if math.isfinite(r["loss"]) else f"; **loss {r['loss']}**"
            out.append(
                f"| {label} | {precision} | {fmt(r, 1e3, ' ms')}{first} | {r['samples_per_s']:.0f} | {r['gflops'] / 1e3:.1f} | {r['fraction_of_peak']:.2f} | {_memory(r)} |"
            )
    return out


def _extraction(ext: dict) -> list[str]:
    out = ["| extraction (through adapt eval's forward) | median (min-max) | images/s | TFLOP/s | fraction of peak |"]
    out.append("| --- | --- | --- | --- | --- |")
    for px, r in ext.items():
        if r:
            out.append(
                f"| {r['model']}, {px} px, batch {r['batch']} | {fmt(r, 1e3, ' ms')} | {r['images_per_s']:.0f} | {r['gflops'] / 1e3:.1f} | {r['fraction_of_peak']:.2f} |"
            )
    return out


def _ddp(d: dict | None) -> str:
    if not d:
        return "DDP: not run."
    if "error" in d:
        return f"DDP through torchrun: **failed** on {d['ranks']} rank(s): {' '.join(d['error'])}"
    one = " (one GPU: identical by construction; this run checks that NCCL starts and DDP's wrapper trains on CUDA)" if d["ranks"] == 1 else ""
    return (
        f"DDP through torchrun ({d['backend']}, {d['ranks']} rank(s), {d['steps']} steps of a joint step of {d['shape']}, each rank its own batches): "
        f"weights of student and teacher {'**identical**' if d['identical'] else '**differ**'} across ranks{one}; weights moved: {d['changed']}. "
        f"{'PASS' if d['ok'] else '**FAIL**'}."
    )


def _resume(r: dict | None) -> str:
    if not r:
        return "Kill and resume: not run."
    if "error" in r:
        return f"Kill and resume: **failed**: {r['error']}"
    why = " ".join(kill_resume.__doc__.split("\n\n")[1].split())
    return (
        f"Kill and resume (`adapt train` of configs/paper.yaml, joint + DoRA, small batches, {r['precision']}, {r['steps']} steps): SIGKILLed, resumed "
        f"from the checkpoint of step {r['resumed_from_step']}; the largest relative difference of the loss from an unkilled run is "
        f"{r['max_rel_diff_after_resume']:.2g} after the resume (tolerance {r['rtol']:g}) and {r['max_rel_diff_before_kill']:.2g} before the kill, "
        f"where the two were separate processes running the same steps: {'PASS' if r['ok'] else '**FAIL**'}. {why}"
    )


def _st_lucia(cells: dict) -> list[str]:
    n = sum(ST_LUCIA.values())
    out = [
        f"Extrapolated time per Table I cell on St Lucia (configs/grids/table1.yaml; {ST_LUCIA['database']} + {ST_LUCIA['queries']} frames, "
        "60 % of each traversal trains, 20 epochs, 8-frame clips 3 frames apart, one seed; the grid runs 3): GPU minutes from the measured "
        f"steps, then with the loader counted, at least the CPU augmentation of a step spread over {cells['workers']} workers "
        f"(JPEG decoding left out). Every cell ends by extracting all {n} frames.",
        "",
        "| setting | precision | steps | s/step | GPU minutes | with the loader |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for prec, rows in cells.items():
        if prec == "workers":
            continue
        for c in rows:
            if c["minutes"] is None:
                out.append(f"| {c['setting']} | {prec} | {c['steps']} | not measured | | |")
            else:
                out.append(f"| {c['setting']} | {prec} | {c['steps']} | {c['step_s']:.3f} | {c['minutes']:.1f} | {c['bound_min']:.1f} |")
    return out


def body(data: dict) -> str:
    fits = [k for k, r in data["steps"].items() if r and "fits_24gb" in r]
    verdict = ", ".join(f"{k}: {'fits' if data['steps'][k]['fits_24gb'] else 'does not fit'}" for k in fits) or "not measured (no CUDA memory figures)"
    b = data["budget"]
    parts = ", ".join(f"{k} {v:.0f} s" for k, v in b["parts_s"].items())
    lines = [
        "Run by `make gpu-check` (`python benchmarks/gpu_check.py`), issue 24 §3.",
        "",
        *_versions(data.get("versions")),
        "",
        *_peak(data.get("peak") or {}),
        "",
        *_steps(data["steps"]),
        "",
        f"Do the paper's batches fit a 24 GB card (peak reserved + {CONTEXT_GIB:g} GiB of CUDA context <= {CARD_GIB} GiB)? {verdict}.",
        "",
        *_extraction(data.get("extraction") or {}),
        "",
        _ddp(data.get("ddp")),
        "",
        _resume(data.get("resume")),
        "",
        *_st_lucia(data["st_lucia"]),
        "",
        f"Budget {b['seconds']:.0f} s; parts: {parts}.",
    ]
    lines += [f"Skipped: {k} ({v})." for k, v in b["skipped"].items()] + [f"Failed: {k}: {v}." for k, v in b["failed"].items()]
    lines += [
        "",
        "FLOPs are counted from the shapes (benchmarks/_step.py: 2 per multiply-add, backward = 2x forward; DoRA's masked views "
        "counted, its tracking not); a sample is a retrieval image or a distillation sample (a clip for DoRA). The fraction is of the "
        "best bf16 GEMM measured in this run (the dry run's: fp32).",
    ]
    return "\n".join(lines)
