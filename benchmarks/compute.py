"""Descriptor extraction and the joint training step against this machine's GEMM peak.

    python benchmarks/compute.py [--runs 5]

Measures, in one process: the fp32 and bf16 (AMX on CPU) matmul peak; ViT-S/16 + SALAD
descriptor extraction at 224 px, batch 32, through evaluation's own forward
(``adapt.evaluation.extract.inference_forward``) in plain fp32 and in bf16; one joint training step (InfoNCE on 16 pairs + DINO on 8
video clips of 1 global 224 px and 4 local 112 px crops, backward, AdamW, EMA) in fp32 and
bf16. Each throughput is converted to a fraction of the bf16 peak from FLOP counts.
"""

from __future__ import annotations

import argparse
import copy
import time

import timm
import torch

from _common import dino_head_flops, fmt, gemm_peak, machine, salad_flops, timed, vit_flops, write

from adapt.evaluation.extract import inference_forward
from adapt.models.backbone import ViTBackbone
from adapt.models.dino_head import DINOHead
from adapt.models.heads.salad import SALAD
from adapt.models.vpr import VPRModel
from adapt.training.ema import ema_update
from adapt.training.model import Student, Teacher, param_groups
from adapt.training.step import LossParams, distill_loss, retrieval_loss
from adapt.utils.device import autocast


def vpr(device) -> VPRModel:
    vit = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0, dynamic_img_size=True)
    backbone = ViTBackbone(vit)
    return VPRModel(backbone, SALAD(backbone.embed_dim, clusters=64, cluster_dim=128, token_dim=256)).to(device)


def extraction(device, precision: str, runs: int) -> dict:
    model = vpr(device).eval()
    x = torch.randn(32, 3, 224, 224, device=device)
    forward = inference_forward(model, device, precision)  # what adapt eval runs

    def run():
        with torch.no_grad():
            forward(x)

    t = timed(run, runs=runs, warmup=2, device=device)
    flops = 32 * (vit_flops(197) + salad_flops(196))
    return {**t, "images_per_s": 32 / t["median"], "gflops": flops / t["median"] / 1e9}


def compiled_extraction(device, runs: int) -> dict:
    """torch.compile (inductor with weight freezing, which prepacks weights for oneDNN and fuses
    bias/GELU into the GEMMs) of the bf16 backbone: timed to decide whether adapt needs it."""
    import torch._inductor.config as inductor

    inductor.freezing = True
    model = vpr(device).eval()
    backbone = torch.compile(copy.deepcopy(model.backbone).to(torch.bfloat16))
    x = torch.randn(32, 3, 224, 224, device=device).to(torch.bfloat16)

    def run():
        with torch.no_grad():
            cls, patches, grid = backbone(x)
            with autocast(device, "bf16"):
                model.head(patches.float(), cls.float(), grid)

    t0 = time.perf_counter()
    run()
    compile_s = time.perf_counter() - t0
    t = timed(run, runs=runs, warmup=1, device=device)
    flops = 32 * (vit_flops(197) + salad_flops(196))
    return {**t, "images_per_s": 32 / t["median"], "gflops": flops / t["median"] / 1e9, "compile_s": compile_s}


def train_step(device, precision: str, runs: int, dino_out: int = 4096) -> dict:
    model = vpr(device)
    student = Student(model.backbone, model.head, DINOHead(384, dino_out, 2048, 256)).to(device).train()
    teacher = Teacher(student).to(device)
    optimizer = torch.optim.AdamW(param_groups(student), lr=1e-4)
    center = torch.zeros(1, dino_out, device=device)
    pairs, clips = 16, 8
    batch = {
        "anchor": torch.randn(pairs, 3, 224, 224),
        "positive": torch.randn(pairs, 3, 224, 224),
        "teacher": [torch.randn(clips, 3, 224, 224)],
        "student": [torch.randn(clips, 3, 224, 224)] + [torch.randn(clips, 3, 112, 112) for _ in range(4)],
    }
    params = LossParams(skip_same_view=False)

    def run():
        with autocast(device, precision):
            ret = retrieval_loss(student, batch, params, None, device)
            dist, _ = distill_loss(student, teacher, batch, center, 0.04, params, device)
        optimizer.zero_grad(set_to_none=True)
        (ret + dist).backward()
        optimizer.step()
        ema_update(teacher, student, 0.996)

    t = timed(run, runs=runs, warmup=2, device=device)
    # forward + backward ~ 3x forward for the student; the teacher only runs forward
    student_fwd = 2 * pairs * (vit_flops(197) + salad_flops(196)) + clips * (vit_flops(197) + 4 * vit_flops(50) + 5 * dino_head_flops(out_dim=dino_out))
    teacher_fwd = clips * (vit_flops(197) + dino_head_flops(out_dim=dino_out))
    flops = 3 * student_fwd + teacher_fwd
    samples = 2 * pairs + clips
    return {**t, "samples_per_s": samples / t["median"], "gflops": flops / t["median"] / 1e9, "samples": samples}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--runs", type=int, default=5)
    args = p.parse_args()
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    torch.manual_seed(0)
    peak = {"fp32": gemm_peak(torch.float32, device), "bf16": gemm_peak(torch.bfloat16, device)}
    ext = {k: extraction(device, k, args.runs) for k in ("fp32", "bf16")}
    ext["bf16 compiled"] = compiled_extraction(device, args.runs)
    step = {k: train_step(device, k, max(3, args.runs - 2)) for k in ("fp32", "bf16")}
    bf16_peak = peak["bf16"]["gflops"]
    rows = [
        "| figure | median (min-max) | throughput | GFLOP/s | fraction of bf16 peak | target |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for k in ("fp32", "bf16"):
        for shape, g in peak[k]["shapes"].items():
            rows.append(f"| GEMM {shape} {k} | {fmt(g, 1e3, ' ms')} | - | {g['gflops']:.0f} | {g['gflops'] / bf16_peak:.2f} | - |")
    for k in ("fp32", "bf16", "bf16 compiled"):
        e = ext[k]
        rows.append(f"| extraction ViT-S/16+SALAD 224 px b32, {k} | {fmt(e, 1e3, ' ms')} | {e['images_per_s']:.1f} img/s | {e['gflops']:.0f} | {e['gflops'] / bf16_peak:.2f} | >= 0.6 (bf16) |")
    for k in ("fp32", "bf16"):
        s = step[k]
        rows.append(f"| joint train step (16 pairs + 8 clips), {k} | {fmt(s, 1, ' s')} | {s['samples_per_s']:.1f} samples/s | {s['gflops']:.0f} | {s['gflops'] / bf16_peak:.2f} | >= 0.35 (bf16) |")
    speed_ext = ext["fp32"]["median"] / ext["bf16"]["median"]
    speed_step = step["fp32"]["median"] / step["bf16"]["median"]
    body = f"bf16 peak: {bf16_peak:.0f} GFLOP/s ({peak['bf16']['best_shape']}), fp32 peak: {peak['fp32']['gflops']:.0f} GFLOP/s.\n\n" + "\n".join(rows) + (
        f"\n\nbf16 (the path adapt runs: bf16 weights for extraction, autocast for training) vs the plain fp32 eager path, measured in this run: extraction **{speed_ext:.2f}x** "
        f"(target >= 2.5x), joint training step **{speed_step:.2f}x** (target >= 1.8x). torch.compile of the bf16 "
        f"backbone (inductor, freezing) runs {ext['bf16']['median'] / ext['bf16 compiled']['median']:.2f}x the eager bf16 "
        f"extraction after {ext['bf16 compiled']['compile_s']:.0f} s of compilation.\n\n"
        "FLOPs are counted from the shapes (2 per multiply-add: ViT blocks, patch embedding, SALAD MLPs and "
        "aggregation, DINO head; backward = 2x forward). A sample of the training step is one retrieval image "
        "or one distillation clip.\n"
    )
    write("compute", "Compute: extraction and training step vs the GEMM peak", body, {"machine": machine(), "peak": peak, "extraction": ext, "train_step": step, "speedup": {"extraction": speed_ext, "train_step": speed_step}})


if __name__ == "__main__":
    main()
