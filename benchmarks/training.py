"""Training-side figures on the demo config: head epoch with and without the frozen-feature
cache, the data pipeline's sample rate against the training step's, and peak memory.

    python benchmarks/training.py [--runs 3]

Uses the procedural world in data/synth (rendered first when missing) and the config of
``configs/demo_train.yaml``; every figure goes through the normal training code path.
"""

from __future__ import annotations

import argparse
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import torch
from _common import ROOT, machine, salad_flops, timed, vit_flops, write

from adapt.commands import build
from adapt.commands.build import train_traversals
from adapt.config import load_config
from adapt.training.batches import StepBatches
from adapt.training.distributed import World
from adapt.training.feature_cache import FeatureCache
from adapt.training.plan import TrainFrames
from adapt.training.step import LossParams, retrieval_loss, student_inputs
from adapt.training.student import Student, Teacher, make_optimizer, set_trainable
from adapt.utils.device import autocast

WORLD = ROOT / "data" / "synth"


def ensure_world() -> None:
    if not (WORLD / "world.json").is_file():
        subprocess.run([sys.executable, "-m", "adapt", "synth", "--out", str(WORLD)], check=True)


def setup(*overrides):
    cfg = load_config(ROOT / "configs" / "demo_train.yaml", [f"data.root={WORLD}", "model.weights=none", *overrides])
    route = build.build_route(cfg.data)
    data = TrainFrames(train_traversals(route, cfg))
    model, _ = build.build_model(cfg)
    return cfg, data, model


def head_epoch(runs: int) -> dict:
    """One epoch of head training (SALAD, frozen backbone): tokens from the cache vs the ViT."""
    cfg, data, model = setup("train.regime=head", "head.name=salad")
    student = Student(model.backbone, model.head, None)
    set_trainable(student, backbone=False, head=True, dino_head=False)
    optimizer = make_optimizer(student, lr=1e-4)
    planner = build.build_plan_maker(cfg, data, World())
    plan = planner.plan(0, 0, retrieval=True, distill=False)
    device, params = torch.device("cpu"), LossParams()

    def epoch(cache):
        batches = StepBatches(plan, data.frames, cfg.data.image_size, load_retrieval_images=cache is None)
        for i in range(len(batches)):
            batch = batches[i]
            with autocast(device, "bf16"):
                loss = retrieval_loss(student(student_inputs(batch, True, cache, None, device)).descriptors, batch, params)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()

    t0 = time.perf_counter()
    cache = FeatureCache.build(model.backbone, data.frames, cfg.data.image_size, precision="bf16", batch_size=64)
    build_s = time.perf_counter() - t0
    cached = timed(lambda: epoch(cache), runs=runs, warmup=1)
    plain = timed(lambda: epoch(None), runs=max(1, runs - 1), warmup=0)
    # what the cache can save at best: the frozen ViT forward, against a head step costing
    # forward + backward (~3x its forward) in both cases
    h, w = cfg.data.image_size
    patches, c = (h // 16) * (w // 16), cfg.head.salad
    head = 3 * salad_flops(patches, clusters=c.clusters, cluster_dim=c.cluster_dim, token_dim=c.token_dim, hidden=c.hidden)
    ceiling = (vit_flops(patches + 1) + head) / head
    return {
        "steps": len(plan),
        "cached": cached,
        "uncached": plain,
        "cache_build_s": build_s,
        "speedup": plain["median"] / cached["median"],
        "flop_ceiling": ceiling,
    }


def pipeline_vs_step(runs: int) -> dict:
    """Samples/s of preparing joint-training batches (decode, crops, augmentation, one
    process) against samples/s of the joint step itself on prepared batches."""
    cfg, data, model = setup("train.regime=joint", "head.name=salad")
    student = build.build_student(cfg, model, distill=True)
    teacher = Teacher(student)
    optimizer = make_optimizer(student, lr=1e-4)
    planner = build.build_plan_maker(cfg, data, World())
    plan = planner.plan(0, 0, retrieval=True, distill=True)
    method = build.distill_method(cfg)
    batches = StepBatches(plan, data.frames, cfg.data.image_size, multicrop=method.crops, crop_source_side=2 * cfg.crops.global_size)
    samples = 2 * cfg.train.batch_ret + cfg.train.batch_dist
    steps = min(len(batches), 4)
    prepared = [batches[i] for i in range(steps)]
    data_t = timed(lambda: [batches[i] for i in range(steps)], runs=runs, warmup=0)
    params = LossParams()
    center = torch.zeros(1, student.dino_head.out_dim)
    device = torch.device("cpu")

    def step_all():
        for b in prepared:
            with autocast(device, "bf16"):
                targets = method.targets(teacher, b, device)
                out = student(student_inputs(b, True, None, targets, device))
                loss = retrieval_loss(out.descriptors, b, params) + method.loss(out.distill, targets, center, 0.04)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()

    step_t = timed(step_all, runs=runs, warmup=1)
    data_rate, step_rate = steps * samples / data_t["median"], steps * samples / step_t["median"]
    return {
        "samples_per_step": samples,
        "steps": steps,
        "data": data_t,
        "step": step_t,
        "data_samples_per_s": data_rate,
        "step_samples_per_s": step_rate,
        "ratio": data_rate / step_rate,
    }


def peak_rss_of_demo_training() -> dict:
    """Peak resident memory of one joint demo cell, run as a child process in a scratch dir."""
    out = tempfile.mkdtemp(prefix="adapt_bench_")
    cmd = [
        sys.executable,
        "-m",
        "adapt",
        "train",
        str(ROOT / "configs" / "demo_train.yaml"),
        f"data.root={WORLD}",
        "train.regime=joint",
        "head.name=salad",
        "model.weights=none",
        "name=bench_rss",
        f"out_dir={out}",
        "cache.descriptors_dir=",
    ]
    t0 = time.perf_counter()
    try:
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    wall = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20
    return {"peak_rss_gib": rss, "wall_s": wall}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--runs", type=int, default=3)
    args = p.parse_args()
    ensure_world()
    torch.manual_seed(0)
    head = head_epoch(args.runs)
    pipe = pipeline_vs_step(args.runs)
    rss = peak_rss_of_demo_training()
    body = f"""| figure | value | target |
| --- | --- | --- |
| head epoch ({head["steps"]} steps, SALAD, frozen ViT-S) with the feature cache | {head["cached"]["median"]:.2f} s ({head["cached"]["min"]:.2f}-{head["cached"]["max"]:.2f}) | - |
| the same epoch running the backbone every step | {head["uncached"]["median"]:.2f} s ({head["uncached"]["min"]:.2f}-{head["uncached"]["max"]:.2f}) | - |
| speed-up of the cache (one-off build: {head["cache_build_s"]:.1f} s) | **{head["speedup"]:.1f}x** | >= 20x |
| its FLOP ceiling: (ViT-S forward + SALAD fwd+bwd) / SALAD fwd+bwd per image | {head["flop_ceiling"]:.1f}x | - |
| data pipeline, joint batches (decode, crops, augmentation; 1 process) | {pipe["data_samples_per_s"]:.1f} samples/s | - |
| joint training step on prepared batches (bf16) | {pipe["step_samples_per_s"]:.1f} samples/s | - |
| pipeline / step sample rate | **{pipe["ratio"]:.1f}x** | >= 3x |
| peak RSS of a joint demo cell (`adapt train configs/demo_train.yaml train.regime=joint`) | {rss["peak_rss_gib"]:.2f} GiB | <= 8 GB |

Config: `configs/demo_train.yaml` on the procedural world (112 px, ViT-S/16, SALAD 16 clusters,
DINO head 4096). A sample is one retrieval image or one distillation clip. Timings are medians
(min-max) of {args.runs} runs after a warm-up.
"""
    write(
        "training",
        "Training: feature cache, data pipeline and memory (demo config)",
        body,
        {"machine": machine(), "head_epoch": head, "pipeline": pipe, "memory": rss},
    )


if __name__ == "__main__":
    main()
