"""Benchmark of the procedural route world: render speed on one core and how hard it is.

Writes reports/bench/synth.md (and prints it). Speed is ``render_frame`` at 224x224 on one
pinned core after a warm-up (the one-off baking of the texture atlas is reported apart);
difficulty is Recall@K of a trivial global descriptor (16x16 grayscale, mean removed,
L2-normalised, exact cosine nearest neighbour) on a freshly rendered default world, which
must find day_offset -> day easy and night -> day hard for the world to be a useful testbed.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import datetime  # noqa: E402
import io  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from importlib import metadata  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402
from tabulate import tabulate  # noqa: E402

from adapt.evaluation.recall import recall_at_k  # noqa: E402
from adapt.synth import build_world, render_frame, render_route  # noqa: E402
from adapt.utils.io import atomic_write_text  # noqa: E402

REPORT = Path(__file__).resolve().parents[1] / "reports" / "bench" / "synth.md"
SIZE, RUNS, PER_RUN, WINDOW, KS = (224, 224), 7, 50, 3, (1, 5, 10)


def _machine() -> str:
    model = platform.processor() or "unknown CPU"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        names = [ln.split(":", 1)[1].strip() for ln in cpuinfo.read_text().splitlines() if ln.startswith("model name")]
        model = names[0] if names else model
    try:
        torch = metadata.version("torch")
    except metadata.PackageNotFoundError:
        torch = "not installed"
    return (
        f"{model}, {os.cpu_count()} cores (timed on 1); Python {platform.python_version()}, numpy {np.__version__}, "
        f"torch {torch} (unused); {datetime.date.today().isoformat()}"
    )


def _speed(world, traversal: str) -> dict:
    t0 = time.perf_counter()
    render_frame(world, traversal, 0, SIZE)  # bakes this condition's atlas and the scene
    bake = time.perf_counter() - t0
    for i in range(10):
        render_frame(world, traversal, i, SIZE)
    fps, jpeg_fps = [], []
    for r in range(RUNS):
        idx = [(r * 37 + k) % world.frames for k in range(PER_RUN)]  # different places each run
        t0 = time.perf_counter()
        imgs = [render_frame(world, traversal, i, SIZE) for i in idx]
        fps.append(PER_RUN / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        for img in imgs:
            Image.fromarray(img).save(io.BytesIO(), format="JPEG", quality=90)
        jpeg_fps.append(PER_RUN / (time.perf_counter() - t0))
    return {"traversal": traversal, "bake_s": bake, "fps": fps, "jpeg_fps": jpeg_fps}


def _descriptors(folder: Path, frames: int) -> np.ndarray:
    out = np.empty((frames, 256), np.float32)
    for i in range(frames):
        with Image.open(folder / "frames" / f"{i:06d}.jpg") as im:
            g = np.asarray(im.convert("L").resize((16, 16), Image.BILINEAR), np.float32).ravel()
        g -= g.mean()
        out[i] = g / (np.linalg.norm(g) + 1e-8)
    return out


def _recall(root: Path, pairs, frames: int) -> list[list]:
    desc = {}
    rows = []
    for query, db in pairs:
        for name in (query, db):
            if name not in desc:
                desc[name] = _descriptors(root / name, frames)
        sim = desc[query] @ desc[db].T
        ranked = np.argsort(-sim, axis=1, kind="stable")[:, : max(KS)]
        positives = [np.arange(max(0, q - WINDOW), min(frames, q + WINDOW + 1)) for q in range(frames)]
        res = recall_at_k(ranked, positives, KS)
        rows.append([f"{query} -> {db}", *(f"{100 * res.recalls[k]:.1f}" for k in KS), res.n_evaluated])
    return rows


def main() -> str:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    frames = 300
    world = build_world(0, frames)
    speed = [_speed(world, t) for t in ("day", "night")]
    speed_rows = [
        [
            s["traversal"],
            f"{statistics.median(s['fps']):.0f}",
            f"{min(s['fps']):.0f}-{max(s['fps']):.0f}",
            f"{statistics.median(s['jpeg_fps']):.0f}",
            f"{s['bake_s']:.2f}",
        ]
        for s in speed
    ]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        render_route(tmp, seed=0, frames=frames, traversals=("day", "day_offset", "night"), image_size=SIZE, progress=False)
        route_s = time.perf_counter() - t0
        main_rows = _recall(Path(tmp), [("day_offset", "day"), ("night", "day")], frames)
        render_route(tmp, seed=0, frames=frames, traversals=("dusk", "fog", "winter"), image_size=SIZE, progress=False)
        extra_rows = _recall(Path(tmp), [("dusk", "day"), ("fog", "day"), ("winter", "day")], frames)
    heads = ["query -> database", *(f"R@{k} (%)" for k in KS), "queries"]
    text = "\n".join(
        [
            "# Synthetic route world",
            "",
            f"Generated by `python benchmarks/synth.py` on {_machine()}.",
            "",
            f"## Render speed ({SIZE[0]}x{SIZE[1]}, one core)",
            "",
            f"`render_frame` over {RUNS} runs of {PER_RUN} frames each (different places per run) after a warm-up; "
            "JPEG is encoding the same frames at quality 90 in memory; bake is the one-off atlas build for the "
            "condition (facades, ground tiles, sky, lamps, objects) on the first frame.",
            "",
            tabulate(speed_rows, headers=["traversal", "frames/s (median)", "frames/s (min-max)", "JPEG frames/s", "bake (s)"], tablefmt="github"),
            "",
            f"Writing the default world to disk (`render_route`, {frames} frames x 3 traversals, bakes and JPEG included): {route_s:.1f} s.",
            "",
            "## Recall@K of a trivial descriptor",
            "",
            f"Default world (seed 0, {frames} frames, 1 m apart). Descriptor: 16x16 grayscale, mean removed, L2-normalised; "
            f"exact cosine nearest neighbour; a retrieval is correct within +-{WINDOW} frames of the query index "
            "(`adapt.evaluation.recall.recall_at_k`).",
            "",
            tabulate(main_rows, headers=heads, tablefmt="github"),
            "",
            "Other presets of the same world, against day:",
            "",
            tabulate(extra_rows, headers=heads, tablefmt="github"),
            "",
        ]
    )
    atomic_write_text(REPORT, text)
    return text


if __name__ == "__main__":
    sys.stdout.write(main())
