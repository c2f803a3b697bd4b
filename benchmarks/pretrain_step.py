"""What could make the pretraining step faster, each candidate against adapt's own step.

    python benchmarks/pretrain_step.py --candidates compile,tanh_gelu [--steps 20]
    python benchmarks/pretrain_step.py              # every group of GROUPS in turn (~10 min)
    python benchmarks/pretrain_step.py --report     # the report again from the stored runs

The step is that of configs/pretrain/generic.yaml (benchmarks/_step.py). Every candidate and
the baseline start from the same seeded weights and take the same ``--steps`` seeded batches
with the same drop-path draws, step by step in turn (interleaved), so one pass gives both the
speed (median step time after two warm-up steps) and the agreement (the largest |loss
difference| over the run and the cosine of the final student weights to the baseline's).
``noise`` is the baseline with other drop-path draws: the scale of a difference that does not
matter. Each run adds its rows to reports/bench/pretrain_step.json and rewrites the .md from
all rows, each with the baseline of its own run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import torch
from _common import BENCH, gemm_peak, machine, write
from _step import FusedAttentionBackbone, build_step, make_batch, pretrain_shape, step_flops
from torch import nn


def fused_sdpa(student, teacher):
    """PyTorch's fused attention kernel in the student too (the teacher already has it)."""
    student.backbone.__class__ = FusedAttentionBackbone


def per_crop(student, teacher):
    """One ViT forward per crop instead of one per resolution (what adapt's batching saves)."""
    student.distill_outputs = lambda crops: [student.dino_head(student.backbone(c)[0]) for c in crops]
    teacher.forward = torch.no_grad()(lambda crops: [teacher.dino_head(teacher.backbone(c)[0]) for c in crops])


def channels_last(student, teacher):
    for b in (student.backbone, teacher.backbone):
        proj = b.vit.patch_embed.proj.to(memory_format=torch.channels_last)
        proj.register_forward_pre_hook(lambda m, args: (args[0].contiguous(memory_format=torch.channels_last),))


def patch_conv(student, teacher):
    """The patch embedding as the convolution it was before ``PatchConv`` (a plain Conv2d)."""
    for b in (student.backbone, teacher.backbone):
        b.vit.patch_embed.proj.__class__ = nn.Conv2d


def tanh_gelu(student, teacher):
    """The tanh approximation of GELU in every MLP: other numerics, judged by the agreement."""
    for b in (student.backbone, teacher.backbone):
        for block in b.vit.blocks:
            block.mlp.act = nn.GELU(approximate="tanh")


def compiled_blocks(mode: str | None):
    def prepare(student, teacher):
        # inductor's own random numbers would change every drop-path draw
        torch._inductor.config.fallback_random = True
        torch._dynamo.config.cache_size_limit = 64
        for b in (student.backbone, teacher.backbone):
            for block in b.vit.blocks:
                block.compile(mode=mode)

    return prepare


CANDIDATES = {  # name -> (row label, prepare)
    "noise": ("baseline with other drop-path draws (the noise floor)", None),
    "per_crop": ("one forward per crop, not per resolution", per_crop),
    "fused_sdpa": ("fused SDPA attention in the student too", fused_sdpa),
    "channels_last": ("channels-last patch embedding", channels_last),
    "tanh_gelu": ("tanh-approximate GELU", tanh_gelu),
    "patch_conv": ("patch embedding as a convolution (adapt before PatchConv)", patch_conv),
    "compile": ("torch.compile of each block, default mode", compiled_blocks(None)),
    "compile_autotune": ('torch.compile of each block, mode="max-autotune-no-cudagraphs"', compiled_blocks("max-autotune-no-cudagraphs")),
}


NOTES = """
What the rows say, and what was not a candidate:

- Batching: adapt already sends the crops of one resolution through the ViT together
  (`Student.distill_outputs`, as DINO's multi-crop wrapper; the teacher's globals likewise), so
  all 192 local crops are one forward; one forward per crop is the slower row. Crops of two
  sizes cannot share a forward without padding tokens, which would change the outputs.
- Attention: in the matmul path that training uses on CPU (`ViTBackbone.choose_attention`),
  the softmax under bf16 autocast already takes and returns bf16 (the kernel accumulates in
  fp32): the lower-precision softmax is what runs. The fused SDPA kernel in the student is the
  slower row at these 50- and 10-token crops too, so the choice stands.
- Fused QKV: timm's attention already projects q, k and v with one 384x1152 linear. Channels
  last only touches the patch-embedding convolution (the only 4-D op): no gain, bit-identical.
- oneDNN linear+GELU fusion: eager PyTorch has none (only inductor fuses, and its weight-freezing
  path is for inference); the tanh GELU alone is slower in eager bf16, so it was not pursued.
- torch.compile of the blocks (either mode): a few per cent within the run-to-run spread of
  the noise-floor row, after ~1 min of compiling on every start, with a loss difference above
  the noise floor (inductor keeps fused intermediates in fp32): not adopted; training keeps no
  compile option.
- Adopted: `PatchConv`, the patch embedding as one matmul where its weights train on CPU (the
  same sums; oneDNN's bf16 weight gradient of the stride-16 convolution is the slow part).
- What remains outside the GEMMs (profile of one step): ~14 % in fp32<->bf16 casts of
  activations and weights around each autocast linear, ~9 % in erf-GELU forward and backward,
  ~5 % in LayerNorm; cutting the casts means a bf16 residual stream, a change of numerics not
  tried here.
"""


# the runs of `make bench`: a few candidates per run keeps each run near 2 min
GROUPS = ("noise,per_crop,channels_last", "fused_sdpa,tanh_gelu", "compile", "compile_autotune", "patch_conv,noise")


def flat(module: nn.Module) -> torch.Tensor:
    # float64: in fp32 the cosine of two 22M-long vectors is off by ~1e-3
    return torch.cat([p.detach().double().flatten() for p in module.parameters()])


def cosine(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(a @ b / (a.norm() * b.norm()))


def compare(names: list[str], steps: int, device) -> dict:
    shape = pretrain_shape()
    variants = {}
    for name in ["baseline", *names]:
        torch.manual_seed(0)
        variants[name] = build_step(device, "bf16", shape, CANDIDATES[name][1] if name != "baseline" else None)  # the config's precision
    init = flat(variants["baseline"].student)
    times = {n: [] for n in variants}
    losses = {n: [] for n in variants}
    for i in range(steps):
        batch = make_batch(shape, torch.Generator().manual_seed(i))
        for name, step in variants.items():
            torch.manual_seed(1000 + i + (7919 if name == "noise" else 0))
            t0 = time.perf_counter()
            losses[name].append(float(step.run(batch)))
            times[name].append(time.perf_counter() - t0)
    base = flat(variants["baseline"].student)  # weights after the run
    flops = step_flops(shape)
    out = {}
    for name, step in variants.items():
        t = times[name][2:]
        med = statistics.median(t)
        out[name] = {
            "label": "adapt's step (baseline)" if name == "baseline" else CANDIDATES[name][0],
            "median": med,
            "min": min(t),
            "max": max(t),
            "runs": len(t),
            "first_steps_s": times[name][:2],
            "images_per_s": shape.samples / med,
            "gflops": flops / med / 1e9,
            "speedup": statistics.median(times["baseline"][2:]) / med,
            "losses": losses[name],
            "max_abs_loss_diff": max(abs(a - b) for a, b in zip(losses[name], losses["baseline"])),
            "weight_cosine": cosine(flat(step.student), base),
            # the weights barely leave their init in a short run: the updates say more
            "update_cosine": cosine(flat(step.student) - init, base - init),
        }
    return out


def report(data: dict) -> None:
    rows = [
        "| candidate (run) | step median (min-max) | img/s | fraction of bf16 peak | speed-up vs baseline of its run | max abs loss diff | final weight cosine | weight update cosine | first two steps |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for run in data["runs"]:
        peak = run.get("peak_gflops")  # measured in the run; the early runs kept none
        for r in run["results"].values():
            fraction = f"{r['gflops'] / peak:.2f}" if peak else "-"
            rows.append(
                f"| {r['label']} ({run['id']}, {run['steps']} steps) | {r['median']:.2f} s ({r['min']:.2f}-{r['max']:.2f}) | {r['images_per_s']:.1f} | {fraction} | "
                f"{r['speedup']:.2f}x | {r['max_abs_loss_diff']:.2g} | {r['weight_cosine']:.6f} | {r['update_cosine']:.4f} | {r['first_steps_s'][0]:.1f} s, {r['first_steps_s'][1]:.1f} s |"
            )
    shape = data["shape"]
    body = (
        f"The step of configs/pretrain/generic.yaml: {shape['samples']} images x ({len(shape['teacher'])} global {shape['teacher'][0]} px + "
        f"{len(shape['student']) - len(shape['teacher'])} local {shape['student'][-1]} px crops), DINO head of {'/'.join(map(str, shape['dino']))} prototypes/hidden/bottleneck, drop path "
        f"{shape['drop_path']}, bf16 autocast, backward, fused AdamW, EMA teacher. The fraction of the bf16 peak is of the GEMM peak measured at the start of the same run.\n\n"
        + "\n".join(rows)
        + "\n\nEach run (one command, `--candidates ...`) times its candidates and a fresh baseline step by step in turn over the same "
        "seeded batches with the same drop-path draws; the step time is the median after two warm-up steps. "
        "Loss difference and weight cosine are against that run's baseline; the noise-floor row shows what other drop-path draws alone do.\n"
    )
    commands = "; ".join(f"`{r['command']}`" for r in data["runs"])
    body += f"\nCommands: {commands}.\n" + NOTES
    write("pretrain_step", "Pretraining step: candidates for a faster step", body, data=data)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--candidates", help=f"comma-separated, of: {', '.join(CANDIDATES)}; default: each of GROUPS in turn")
    p.add_argument("--report", action="store_true", help="measure nothing; rewrite the report from the stored runs")
    p.add_argument("--steps", type=int, default=20)
    args = p.parse_args()
    path = BENCH / "pretrain_step.json"
    data = json.loads(path.read_text()) if path.is_file() else {"runs": []}
    if args.report:
        return report(data)
    groups = [args.candidates] if args.candidates else GROUPS
    for group in groups:
        if unknown := [n for n in group.split(",") if n not in CANDIDATES]:
            sys.exit(f"unknown candidates {unknown}; known: {', '.join(CANDIDATES)}")
    for group in groups:
        measure(data, group, args.steps)
    report(data)


def measure(data: dict, group: str, steps: int) -> None:
    """One run: ``group``'s candidates against a fresh baseline; replaces an earlier run of it."""
    device = torch.device("cpu")
    peak = gemm_peak(torch.bfloat16, device)  # before the steps heat the chip
    results = compare(group.split(","), steps, device)
    command = f"python benchmarks/pretrain_step.py --candidates {group} --steps {steps}"
    data["runs"] = [r for r in data["runs"] if r["id"] != group] + [
        {"id": group, "command": command, "steps": steps, "peak_gflops": peak["gflops"], "results": results}
    ]
    s = pretrain_shape()
    data |= {"machine": machine(), "shape": {"samples": s.samples, "teacher": s.teacher, "student": s.student, "dino": s.dino, "drop_path": s.drop_path}}


if __name__ == "__main__":
    main()
