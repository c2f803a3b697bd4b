"""The in-process measurements of gpu_check.py: versions, GEMM peak, training steps at the
paper's batches, batch extraction, and the time of a Table I cell extrapolated from them."""

from __future__ import annotations

import platform
import subprocess
import time
from importlib import metadata

import torch
from _common import gemm_peak, salad_flops, sync, timed, vit_flops
from _step import StepShape, build_step, make_batch, step_flops, tokens, vpr

from adapt.augment.clips import clip_frames
from adapt.augment.dora_crops import DoRAClipCrops
from adapt.models.inference import inference_forward
from adapt.training.step import LossParams, retrieval_loss
from adapt.training.student import make_optimizer
from adapt.utils.device import autocast

GIB = 2**30
# a 24 GB card (RTX 3090/4090, A5000) holds 24 GiB; the CUDA context and the allocator's
# fragmentation take about 1 GiB of it before PyTorch's first tensor
CARD_GIB, CONTEXT_GIB = 24, 1.0
LR = 5e-4 * 16 / 256  # configs/paper.yaml: 5e-4 * bs / 256, bs the distillation batch
# configs/paper.yaml's joint step: 64 retrieval pairs, 16 distillation samples of 1 global 224 px
# and 8 local 112 px crops, 256-cluster SALAD, DoRA's 65536-prototype DINO head, drop path 0.1
PAPER = StepShape(64, 16, (224,), (224,) + (112,) * 8, (65536, 2048, 256), 0.1, False, LR, clusters=256)


def shapes(dry: bool) -> dict[str, StepShape]:
    """The measured steps: multi-crop DINO at the paper's batches (the issue's step), DoRA's
    (every sample a clip of 8 frames, each global crop also seen masked per object), and
    DoRA's distillation alone (the backbone regime). The dry run's are toys of the same kind."""
    if dry:
        toy = StepShape(4, 2, (32,), (32, 16, 16), (64, 64, 32), 0.1, False, LR, clusters=4, depth=2, image=32)
        return {"joint": toy, "dora_joint": _with(toy, clip_len=2), "dora_distill": _with(toy, clip_len=2, pairs=0)}
    return {"joint": PAPER, "dora_joint": _with(PAPER, clip_len=8), "dora_distill": _with(PAPER, clip_len=8, pairs=0)}


def describe(s: StepShape) -> str:
    crops = f"{len(s.teacher)} x {s.teacher[0]} + {len(s.student) - len(s.teacher)} x {s.student[-1]} px"
    samples = f"{s.samples} clips x {s.clip_len} frames" if s.clip_len else f"{s.samples} samples"
    return (f"{s.pairs} pairs + " if s.pairs else "") + f"{samples} x ({crops})" + ("" if s.depth == 12 else f", {s.depth}-block ViT")


def _with(s: StepShape, **changes) -> StepShape:
    return StepShape(**{**s.__dict__, **changes})


def versions(device: torch.device) -> dict:
    """The GPU and every version a figure depends on."""
    info = {"python": platform.python_version(), "torch": torch.__version__, "cuda": torch.version.cuda}
    for pkg in ("timm", "triton"):
        try:
            info[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            info[pkg] = None
    if device.type != "cuda":
        return {**info, "gpu": None}
    p = torch.cuda.get_device_properties(device)
    info |= {
        "gpu": p.name,
        "gpus": torch.cuda.device_count(),
        "capability": f"{p.major}.{p.minor}",
        "memory_gib": round(p.total_memory / GIB, 1),
        "multiprocessors": p.multi_processor_count,
        "cudnn": torch.backends.cudnn.version(),
    }
    try:
        v = torch.cuda.nccl.version()  # a tuple in recent torch, an int in older ones
        info["nccl"] = ".".join(map(str, v)) if isinstance(v, tuple) else str(v)
    except (AttributeError, RuntimeError):
        info["nccl"] = None
    try:
        smi = subprocess.run(["nvidia-smi", "--query-gpu=driver_version", "--format=csv,noheader"], capture_output=True, text=True, timeout=20)
        info["driver"] = smi.stdout.strip().splitlines()[0] if smi.returncode == 0 and smi.stdout.strip() else None
    except (OSError, subprocess.TimeoutExpired):
        info["driver"] = None
    return info


def peaks(device: torch.device, dry: bool) -> dict:
    """bf16 and fp16 GEMM peaks (the first is the one every fraction divides by): square GEMMs
    and ViT-S's own at 128 images of 197 tokens. The dry run's: fp32, small."""
    if dry:
        return {"fp32": gemm_peak(torch.float32, device, 2, ((256, 256, 256), (512, 384, 384)))}
    gemms = ((8192, 8192, 8192), (4096, 4096, 4096), (25216, 384, 1152), (25216, 384, 1536), (25216, 1536, 384))
    return {k: gemm_peak(d, device, 10, gemms) for k, d in (("bf16", torch.bfloat16), ("fp16", torch.float16))}


def _memory_start(device) -> None:
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)


def _memory(device) -> dict:
    if device.type != "cuda":
        return {}
    reserved = torch.cuda.max_memory_reserved(device) / GIB
    return {
        "peak_allocated_gib": round(torch.cuda.max_memory_allocated(device) / GIB, 2),
        "peak_reserved_gib": round(reserved, 2),
        "fits_24gb": reserved + CONTEXT_GIB <= CARD_GIB,
    }


def out_of_memory(e: BaseException) -> bool:
    return isinstance(e, torch.cuda.OutOfMemoryError) or "out of memory" in str(e)


def train_step(device, precision: str, shape: StepShape, peak_gflops: float, runs: int, compile_backend: str = "") -> dict:
    """One optimiser step as adapt trains (autocast, fp16 with a grad scaler): its median time,
    samples per second, fraction of the bf16 peak and peak memory; ``compile_backend``
    compiles the student's and the teacher's ViT."""

    def prepare(student, teacher):
        for b in (student.backbone, teacher.backbone):
            b.vit.forward_features = torch.compile(b.vit.forward_features, backend=compile_backend)

    _memory_start(device)
    try:
        step = build_step(device, precision, shape, prepare if compile_backend else None)
        batch = make_batch(shape, torch.Generator().manual_seed(0))
        t0 = time.perf_counter()
        loss = step.run(batch)
        sync(device)
        first = time.perf_counter() - t0
        t = timed(lambda: step.run(batch), runs=runs, warmup=1 if runs > 2 else 0, device=device)
    except RuntimeError as e:
        if not out_of_memory(e):
            raise
        return {"error": "out of memory", **_memory(device)}
    samples = 2 * shape.pairs + shape.samples
    gflops = step_flops(shape) / t["median"] / 1e9
    return {
        "shape": describe(shape),
        **t,
        "samples_per_s": samples / t["median"],
        "samples": samples,
        "gflops": gflops,
        "fraction_of_peak": gflops / peak_gflops,
        "first_step_s": first,
        "loss": float(loss),
        **_memory(device),
    }


def head_step(device, precision: str, shape: StepShape, runs: int) -> dict:
    """The frozen-backbone regime's step: SALAD on cached patch tokens of 2 x pairs images,
    InfoNCE, backward, AdamW."""
    model = vpr(device, clusters=shape.clusters, depth=shape.depth)
    head = model.head.train()
    n = shape.pairs
    grid = (shape.image // 16, shape.image // 16)
    patches = torch.randn(2 * n, grid[0] * grid[1], 384, device=device)
    cls = torch.randn(2 * n, 384, device=device)
    batch = make_batch(shape)
    optimizer = make_optimizer(head, lr=shape.lr)
    scaler = torch.amp.GradScaler(device.type) if precision == "fp16" else None

    def run():
        with autocast(device, precision):
            loss = retrieval_loss(head(patches, cls, grid), batch, LossParams())
        optimizer.zero_grad(set_to_none=True)
        (scaler.scale(loss) if scaler else loss).backward()
        if scaler:
            scaler.step(optimizer)
            scaler.update()
        else:
            optimizer.step()

    return {**timed(run, runs=runs, warmup=1, device=device), "shape": f"SALAD-{shape.clusters} on {2 * n} images' tokens"}


def extraction(device, px: int, batch: int, peak_gflops: float, runs: int, clusters: int = 256, depth: int = 12, precision: str = "bf16") -> dict:
    """Descriptors of a batch through evaluation's own forward (bf16: bf16 weights), as adapt eval runs."""
    model = vpr(device, clusters=clusters, depth=depth).eval()
    forward = inference_forward(model, device, precision)
    x = torch.randn(batch, 3, px, px, device=device)

    def run():
        with torch.no_grad():
            forward(x)

    t = timed(run, runs=runs, warmup=2, device=device)
    n = tokens(px)
    gflops = batch * (vit_flops(n, depth=depth) + salad_flops(n - 1, clusters=clusters)) / t["median"] / 1e9
    model_s = f"{depth}-block ViT-S/16 + SALAD-{clusters}, {precision}" + (" weights" if precision == "bf16" else "")
    return {**t, "px": px, "batch": batch, "model": model_s, "images_per_s": batch / t["median"], "gflops": gflops, "fraction_of_peak": gflops / peak_gflops}


def augmentation(shape: StepShape, frame_hw=(480, 640), reps: int = 2) -> dict:
    """CPU seconds one loader worker spends on the crops (decoding left out) of one DoRA clip
    (``clip_s``) and of one retrieval image, resized and centre-cropped (``image_s``), on St
    Lucia-sized frames (640 x 480)."""
    from PIL import Image
    from torchvision.transforms import v2

    g, s = shape.teacher[0], shape.student[-1]
    crops = DoRAClipCrops(len(shape.teacher), len(shape.student) - len(shape.teacher), g, s)
    frames = [Image.fromarray(torch.randint(0, 255, (*frame_hw, 3), dtype=torch.uint8).numpy()) for _ in range(max(1, shape.clip_len))]
    retrieval = v2.Compose([v2.ToImage(), v2.Resize(round(g * 256 / 224)), v2.CenterCrop(g), v2.ToDtype(torch.float32, scale=True)])
    return {"clip_s": _seconds(lambda: crops(frames), reps), "image_s": _seconds(lambda: retrieval(frames[0]), reps)}


def _seconds(fn, reps: int) -> float:
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps


# St Lucia as the VPR dataset downloaders write it (configs/datasets/st_lucia.yaml): one
# database and one query traversal of 1549 and 1464 frames, a frame every 5 m
ST_LUCIA = {"database": 1549, "queries": 1464}
TRAIN_FRACTION, CLIP_LEN, CLIP_STRIDE, EPOCHS, SEEDS = 0.6, 8, 3, 20, 3  # configs/paper.yaml; 15 m clip stride = 3 frames


def st_lucia_cells(rows: dict, ext224: dict | None, aug: dict | None, workers: int, precision: str) -> list[dict]:
    """Minutes per seed of every Table I setting on St Lucia (configs/grids/table1.yaml) from
    the measured steps: the paper's schedule (20 epochs; an epoch one pass of DoRA's clip pool,
    16 per step; the frozen-head row one pass of its +-1 pairs, 64 per step), then evaluation
    of every frame. ``bound_min`` also counts the loader: a step takes at least the CPU
    augmentation of its clips and images (``aug``) spread over ``workers``."""
    train = [int(n * TRAIN_FRACTION) for n in ST_LUCIA.values()]
    clip_steps = EPOCHS * (sum(len(clip_frames(n, CLIP_LEN, CLIP_STRIDE, 1)) for n in train) // 16)
    head_steps = EPOCHS * sum(round((n - 1) / 64) for n in train)
    ips = (ext224 or {}).get("images_per_s")
    eval_s = sum(ST_LUCIA.values()) / ips if ips else None

    def cell(name, steps, key, clips=0, images=0, extra_s=0.0):
        r = rows.get(f"{key} {precision}") if key else {"median": 0.0}
        if not r or "median" not in r or eval_s is None:
            return {"setting": name, "steps": steps, "minutes": None}
        loader = (clips * aug["clip_s"] + images * aug["image_s"]) / max(1, workers) if aug else 0.0
        gpu = steps * r["median"] + extra_s + eval_s
        return {"setting": name, "steps": steps, "step_s": r["median"], "minutes": gpu / 60, "bound_min": (gpu + steps * max(0.0, loader - r["median"])) / 60}

    return [
        cell("dino_gem / dinov2_gem / dora_gem (off the shelf)", 0, None),
        cell("dora_gem_video (backbone, DoRA)", clip_steps, "dora_distill", clips=16),
        cell("dora_salad_frozen (head on cached tokens)", head_steps, "head", extra_s=sum(train) / ips if ips else 0.0),
        cell("dora_salad_joint (ours)", clip_steps, "dora_joint", clips=16, images=128),
    ]
