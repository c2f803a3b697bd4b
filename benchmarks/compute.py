"""Descriptor extraction and the joint training step against this machine's GEMM peak.

    python benchmarks/compute.py [--runs 5] [--only pretrain]

Measures, in one process: the fp32 and bf16 (AMX on CPU) matmul peak; ViT-S/16 + SALAD
descriptor extraction at 224 px, batch 32, through evaluation's own forward
(``adapt.models.inference.inference_forward``) in plain fp32, in bf16 and with
``eval.compile``; one joint training step (InfoNCE on 16 pairs + DINO on 8 video clips of 1
global 224 px and 4 local 112 px crops, backward, AdamW, EMA) in plain fp32, in bf16 with the
fused attention kernel everywhere, in bf16 as adapt trains, and torch.compiled; the
pretraining step of configs/pretrain/generic.yaml (image DINO on 32 images of 2 global 112 px
and 6 local 48 px crops, drop path 0.1, backward, AdamW, EMA) as ``adapt pretrain`` runs it.
Each throughput is converted to a fraction of the bf16 peak from FLOP counts.
``--only pretrain`` measures the peak and the pretraining row and prints them, writing nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import torch
from _common import fmt, gemm_peak, machine, salad_flops, timed, vit_flops, write
from _step import JOINT, FusedAttentionBackbone, StepShape, build_step, make_batch, pretrain_shape, step_flops, vpr

from adapt.models.inference import inference_forward


def extraction(device, precision: str, runs: int, compile: bool = False) -> dict:
    model = vpr(device).eval()
    x = torch.randn(32, 3, 224, 224, device=device)
    t0 = time.perf_counter()
    forward = inference_forward(model, device, precision, compile)  # what adapt eval runs

    def run():
        with torch.no_grad():
            forward(x)

    run()
    first_s = time.perf_counter() - t0
    t = timed(run, runs=runs, warmup=1, device=device)
    flops = 32 * (vit_flops(197) + salad_flops(196))
    return {**t, "images_per_s": 32 / t["median"], "gflops": flops / t["median"] / 1e9, "first_batch_s": first_s}


def default_malloc_extraction(runs: int) -> dict:
    """The bf16 extraction row again in a child process whose glibc malloc keeps its defaults
    (adapt's CLI calls ``keep_freed_memory`` at start-up)."""
    env = {**os.environ, "BENCH_DEFAULT_MALLOC": "1"}
    out = subprocess.run([sys.executable, __file__, "--extraction-json", "--runs", str(runs)], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def train_step(device, precision: str, runs: int, shape: StepShape = JOINT, fused_attention: bool = False, compile: bool = False) -> dict:
    def prepare(student, teacher):
        for b in (student.backbone, teacher.backbone):
            if fused_attention:
                b.__class__ = FusedAttentionBackbone
            if compile:
                b.vit.forward_features = torch.compile(b.vit.forward_features)

    step = build_step(device, precision, shape, prepare)
    batch = make_batch(shape)
    t0 = time.perf_counter()
    step.run(batch)
    first_s = time.perf_counter() - t0
    t = timed(lambda: step.run(batch), runs=runs, warmup=1, device=device)
    samples = 2 * shape.pairs + shape.samples
    return {**t, "samples_per_s": samples / t["median"], "gflops": step_flops(shape) / t["median"] / 1e9, "samples": samples, "first_step_s": first_s}


EXTRACTION = {  # row label -> (precision, eval.compile)
    "fp32 (plain eager)": ("fp32", False),
    "bf16 (adapt eval)": ("bf16", False),
    "bf16, eval.compile=true": ("bf16", True),
}
TRAINING = {  # row label -> (precision, fused SDPA attention everywhere, torch.compile)
    "fp32 (plain eager: timm's fused SDPA)": ("fp32", True, False),
    "bf16, fused SDPA everywhere": ("bf16", True, False),
    "bf16 (adapt train: matmul attention where backward runs)": ("bf16", False, False),
    "bf16, torch.compile of the ViT": ("bf16", False, True),
}
PRETRAINING = {  # row label -> precision
    "bf16 (adapt pretrain)": "bf16",
}


def pretrain_rows(device, runs: int, bf16_peak: float) -> tuple[dict, list[str]]:
    shape = pretrain_shape()
    step = {label: train_step(device, prec, runs, shape) for label, prec in PRETRAINING.items()}
    crops = f"{shape.samples} images x ({len(shape.teacher)} x {shape.teacher[0]} px + {len(shape.student) - len(shape.teacher)} x {shape.student[-1]} px)"
    rows = [
        f"| pretrain step ({crops}), {label} | {fmt(st, 1, ' s')} | {st['samples_per_s']:.1f} img/s | {st['gflops']:.0f} | {st['gflops'] / bf16_peak:.2f} | >= 0.35 (bf16) |"
        for label, st in step.items()
    ]
    return step, rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--skip-compiled-training", action="store_true", help="leave out the torch.compile training row (2-3 min of compiling on CPU)")
    p.add_argument("--only", choices=["pretrain"], help="only the GEMM peak and the pretraining step, printed, no report written")
    p.add_argument("--extraction-json", action="store_true", help=argparse.SUPPRESS)  # the child of default_malloc_extraction
    args = p.parse_args()
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    torch.manual_seed(0)
    if args.extraction_json:
        print(json.dumps(extraction(device, "bf16", args.runs)))
        return
    peak = {"fp32": gemm_peak(torch.float32, device), "bf16": gemm_peak(torch.bfloat16, device)}
    bf16_peak = peak["bf16"]["gflops"]
    if args.only == "pretrain":
        print(f"bf16 peak: {bf16_peak:.0f} GFLOP/s ({peak['bf16']['best_shape']})")
        print("\n".join(pretrain_rows(device, max(3, args.runs - 2), bf16_peak)[1]))
        return
    ext = {label: extraction(device, prec, args.runs, comp) for label, (prec, comp) in EXTRACTION.items()}
    if device.type == "cpu":
        ext["bf16, glibc malloc defaults (child process)"] = default_malloc_extraction(args.runs)
    step = {
        label: train_step(device, prec, max(3, args.runs - 2), fused_attention=fused, compile=comp)
        for label, (prec, fused, comp) in TRAINING.items()
        if not (comp and args.skip_compiled_training)
    }
    pre, pre_rows = pretrain_rows(device, max(3, args.runs - 2), bf16_peak)
    rows = [
        "| figure | median (min-max) | throughput | GFLOP/s | fraction of bf16 peak | target |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for k in ("fp32", "bf16"):
        for shape, g in peak[k]["shapes"].items():
            rows.append(f"| GEMM {shape} {k} | {fmt(g, 1e3, ' ms')} | - | {g['gflops']:.0f} | {g['gflops'] / bf16_peak:.2f} | - |")
    for label, e in ext.items():
        rows.append(
            f"| extraction ViT-S/16+SALAD 224 px b32, {label} | {fmt(e, 1e3, ' ms')} | {e['images_per_s']:.1f} img/s | {e['gflops']:.0f} | {e['gflops'] / bf16_peak:.2f} | >= 0.6 (bf16) |"
        )
    for label, st in step.items():
        rows.append(
            f"| joint train step (16 pairs + 8 clips), {label} | {fmt(st, 1, ' s')} | {st['samples_per_s']:.1f} samples/s | {st['gflops']:.0f} | {st['gflops'] / bf16_peak:.2f} | >= 0.35 (bf16) |"
        )
    rows += pre_rows
    e_fp32, e_bf16, e_comp = (ext[k] for k in EXTRACTION)
    malloc_label = "bf16, glibc malloc defaults (child process)"
    s_fp32, s_fused, s_bf16 = (step[k] for k in list(TRAINING)[:3])
    speed = {
        "extraction_bf16_vs_fp32": e_fp32["median"] / e_bf16["median"],
        "extraction_compiled_vs_eager": e_bf16["median"] / e_comp["median"],
        "train_bf16_vs_fp32": s_fp32["median"] / s_bf16["median"],
        "train_attention_choice": s_fused["median"] / s_bf16["median"],
    }
    notes = [
        f"bf16 as adapt runs it (bf16 weights for extraction, autocast for training) vs the plain fp32 eager path, measured in this run: "
        f"extraction **{speed['extraction_bf16_vs_fp32']:.2f}x** (target >= 2.5x), joint training step **{speed['train_bf16_vs_fp32']:.2f}x** (target >= 1.8x).",
        f"`eval.compile=true` (torch.compile of the bf16 backbone, inductor with weight freezing) runs **{speed['extraction_compiled_vs_eager']:.2f}x** "
        f"the eager bf16 extraction; its first batch took {e_comp['first_batch_s']:.0f} s (compilation) against {e_bf16['first_batch_s']:.1f} s eager.",
        f"Training attention: timm's matmul-softmax path where a backward pass runs on CPU (`ViTBackbone.choose_attention`) makes the bf16 step "
        f"**{speed['train_attention_choice']:.2f}x** faster than PyTorch's fused SDPA everywhere, whose CPU flash-attention backward is the slow part.",
    ]
    if malloc_label in ext:
        speed["extraction_malloc_tuning"] = ext[malloc_label]["median"] / e_bf16["median"]
        notes.append(
            f"Keeping freed buffers in the heap (`adapt.utils.device.keep_freed_memory`, called by the CLI) makes bf16 extraction "
            f"**{speed['extraction_malloc_tuning']:.2f}x** faster than glibc's default malloc, which page-faults every activation buffer afresh."
        )
    compiled_label = list(TRAINING)[3]
    if compiled_label in step:
        c = step[compiled_label]
        speed["train_compiled_vs_eager"] = s_bf16["median"] / c["median"]
        notes.append(
            f"torch.compile of the ViT for training runs {speed['train_compiled_vs_eager']:.2f}x the eager bf16 step after "
            f"{c['first_step_s']:.0f} s of compiling" + (", so training has no compile option." if speed["train_compiled_vs_eager"] < 1.1 else ".")
        )
    body = (
        f"bf16 peak: {bf16_peak:.0f} GFLOP/s ({peak['bf16']['best_shape']}), fp32 peak: {peak['fp32']['gflops']:.0f} GFLOP/s.\n\n"
        + "\n".join(rows)
        + "\n\n"
        + "\n\n".join(notes)
        + (
            "\n\nFLOPs are counted from the shapes (2 per multiply-add: ViT blocks, patch embedding, SALAD MLPs and "
            "aggregation, DINO head; backward = 2x forward). A sample of the training step is one retrieval image "
            "or one distillation clip; one of the pretraining step is an image with all its crops.\n"
        )
    )
    # on a CUDA machine the figures land beside the CPU ones instead of replacing them, and beside
    # compute_cuda.md, the GPU acceptance run's (gpu_check.py, at the paper's batches)
    name = "compute" if device.type == "cpu" else "compute_cuda_cpu_batches"
    write(
        name,
        "Compute: extraction and training step vs the GEMM peak" + ("" if device.type == "cpu" else " (CUDA, the CPU benchmark's batches)"),
        body,
        script="compute",
        data={"machine": machine(), "peak": peak, "extraction": ext, "train_step": step, "pretrain_step": pre, "speedup": speed},
    )


if __name__ == "__main__":
    main()
