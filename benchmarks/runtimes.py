"""The CPU runtimes side by side: PyTorch fp32, PyTorch on bf16 weights (adapt's extraction
path), OpenVINO at its default CPU precision and ONNX Runtime, on one ViT-S/16 + SALAD.

    python benchmarks/runtimes.py [--depth 12] [--size 224] [--batch 32] [--rounds 7]

All four run in this process on the same normalised input batch. OpenVINO and ONNX Runtime
run the model as ``adapt export`` writes it (fp32 graph, dynamic batch) through
``adapt.deploy.runtime``, the PyTorch rows through ``inference_forward`` as ``adapt eval``
does. Rounds are interleaved (each round times every runtime once, in turn), so a load that
comes and goes on a shared machine touches all of them alike; figures are medians (min-max)
over the rounds. Each runtime's descriptors are compared with fp32 PyTorch's (lowest cosine
over the batch). Decoding and resizing are left out: they are the same numpy/PIL work for all.
Needs the [deploy] extra.
"""

from __future__ import annotations

import argparse
import shlex
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from _common import machine, write

from adapt.commands.export import Source, export_model
from adapt.commands.loading import off_the_shelf
from adapt.config import load_config
from adapt.deploy.runtime import ExportedModel
from adapt.models.inference import inference_forward
from adapt.utils.extras import require

CPU = torch.device("cpu")


def model_config(depth: int, size: int):
    return load_config(
        None,
        [
            "model.backbone=vit_small_patch16_224",
            f"model.depth={depth}",
            "model.weights=none",
            f"data.image_size=[{size},{size}]",
            "data.crop_ratio=1.0",
            "head.name=salad",
        ],
    )


def torch_runner(model, precision: str):
    forward = inference_forward(model, CPU, precision)  # what adapt eval runs (bf16: a bf16 copy of the backbone)

    def run(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return forward(torch.from_numpy(x)).float().numpy()

    return run


def runners(model, cfg, folder: Path) -> dict:
    """name -> (run(batch) -> descriptors, precision it computes in)."""
    for module in ("openvino", "onnxruntime", "onnx", "onnxscript"):
        require(module, "benchmarks/runtimes.py", "deploy")
    source = Source("run", "bench", folder, cfg, model, None)
    out = {"PyTorch fp32 eager": (torch_runner(model, "fp32"), "f32"), "PyTorch, bf16 weights (adapt's extraction path)": (torch_runner(model, "bf16"), "bf16")}
    for fmt, label in (("openvino", "OpenVINO, default CPU precision"), ("onnx", "ONNX Runtime")):
        exported = ExportedModel(export_model(source, fmt, folder / fmt)[0])
        out[f"{label} ({exported.precision})"] = (exported.forward, exported.precision)
    return out


def interleaved(run_by_name: dict, x: np.ndarray, rounds: int) -> dict:
    """name -> seconds per call, one call per runtime per round after one warm-up call each;
    each round starts at the next runtime, so none always follows the same one."""
    for run, _ in run_by_name.values():
        run(x)
    names = list(run_by_name)
    times = {name: [] for name in names}
    for r in range(rounds):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            run = run_by_name[name][0]
            t0 = time.perf_counter()
            run(x)
            times[name].append(time.perf_counter() - t0)
    return {n: {"median": statistics.median(t), "min": min(t), "max": max(t), "runs": rounds} for n, t in times.items()}


def min_cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.min(np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))))


def versions() -> dict:
    import onnxruntime
    import openvino

    return {"openvino": openvino.__version__.split("-")[0], "onnxruntime": onnxruntime.__version__}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--depth", type=int, default=12, help="ViT blocks (12: ViT-S/16; 2 for a quick check)")
    p.add_argument("--size", type=int, default=224, help="square input size in pixels")
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--rounds", type=int, default=7, help="interleaved timing rounds (the medians are over these)")
    args = p.parse_args()
    command = shlex.join(["python", "benchmarks/runtimes.py", *sys.argv[1:]])
    cfg = model_config(args.depth, args.size)
    model = off_the_shelf(cfg)
    x = torch.randn(args.batch, 3, args.size, args.size, generator=torch.Generator().manual_seed(0)).numpy()
    with tempfile.TemporaryDirectory(prefix="bench-runtimes-") as tmp:
        run_by_name = runners(model, cfg, Path(tmp))
        reference = run_by_name["PyTorch fp32 eager"][0](x)
        cos = {name: min_cosine(run(x), reference) for name, (run, _) in run_by_name.items()}
        batch = interleaved(run_by_name, x, args.rounds)
        single = interleaved(run_by_name, x[:1], args.rounds)
    base = "PyTorch, bf16 weights (adapt's extraction path)"
    rows, data = [], []
    for name in run_by_name:
        ips, ref_ips = args.batch / batch[name]["median"], args.batch / batch[base]["median"]
        b, s = batch[name], single[name]
        rows.append(
            f"| {name} | {ips:.1f} ({args.batch / b['max']:.1f}-{args.batch / b['min']:.1f}) | {ips / ref_ips:.2f}x | "
            f"{s['median'] * 1e3:.1f} ({s['min'] * 1e3:.1f}-{s['max'] * 1e3:.1f}) | {single[base]['median'] / s['median']:.2f}x | {cos[name]:.6f} |"
        )
        data.append(
            {
                "runtime": name,
                "precision": run_by_name[name][1],
                "batch": b,
                "batch1": s,
                "images_per_s": ips,
                "vs_bf16_torch": ips / ref_ips,
                "min_cosine_to_fp32": cos[name],
            }
        )
    info = machine()
    v = versions()
    model_name = "ViT-S/16" if args.depth == 12 else f"ViT-S/16 cut to {args.depth} blocks"
    body = (
        f"Command: `{command}`. {model_name} + SALAD (64 x 128 + 256 = 8448-d), random weights, {args.size} px, "
        f"batch {args.batch} and batch 1, {args.rounds} interleaved rounds after a warm-up call each; "
        f"torch threads {info['torch_threads']}, OpenVINO and ONNX Runtime at their default thread counts; "
        f"OpenVINO {v['openvino']}, ONNX Runtime {v['onnxruntime']}. The precision each one computes in is in brackets.\n\n"
        f"| runtime | img/s at batch {args.batch}, median (min-max) | vs PyTorch on bf16 weights | batch 1 ms, median (min-max) | "
        "batch-1 speed vs PyTorch on bf16 weights | lowest cosine to PyTorch fp32 |\n"
        "| --- | --- | --- | --- | --- | --- |\n" + "\n".join(rows) + "\n"
    )
    write(
        "runtimes",
        "Runtimes: PyTorch, OpenVINO and ONNX Runtime on the CPU",
        body,
        {
            "machine": info,
            "versions": v,
            "command": command,
            "depth": args.depth,
            "size": args.size,
            "batch": args.batch,
            "rounds": args.rounds,
            "runtimes": data,
        },
    )


if __name__ == "__main__":
    main()
