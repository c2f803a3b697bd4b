"""Localisation as a robot runs it: one image at a time through ``adapt.Localizer``, end to end
(decode a JPEG file, preprocess, forward, FAISS search), against a map of 10k frames.

    python benchmarks/localize.py [--depth 12] [--size 224] [--map-size 10000] [--images 200] [--rounds 3] [--loaded-images 50]

The route is built here as ``adapt route adapt`` and ``adapt route map`` write one: a
ViT-S/16 + the route model's default head (SALAD, 8448-d) with random weights (the timing
does not depend on them) saved as ``model/model.pt``, and two maps of ``--map-size`` random
unit descriptors published by ``adapt.routes.mapping.save_map``, one exact (``flat``) and
one IVF-PQ with ``eval``'s default list, probe and sub-quantiser counts. Queries are real
JPEG files: the Gardens Point walking frames (960x540) of ../shared/data when present, else
the synthetic world's day frames (data/synth, rendered by ``adapt synth``).

Per round and per (model, map): latency of ``localize(file)`` for each image (p50, p95),
then streaming throughput, ``localize(files)`` over all of them with the decoding in the
background thread, at batch 1 and batch 32; and, per model, batch extraction of the same
files at batch 32 (``extract_descriptors``, adapt's extraction path; ``ExportedModel.extract``
for the export). Rounds interleave the rows so that a load that comes and goes touches all
alike; figures are medians over rounds. A last pass times each stage of one image's
latency apart: decode + preprocess, forward, search. With the ``[deploy]`` extra the same
rows run on an OpenVINO export of the route (``adapt export``), what a robot would run. These
rows run on all of torch's threads (the Localizer's ``threads``), as extraction does.

Last, the CPU a robot has: one image at a time against the exact map on 1 thread and on every
core (``Localizer(threads=...)``; the export is compiled for each count), first on the idle
CPU, then with a busy-loop process on every core, p50 and p95 over ``--loaded-images`` images,
rounds interleaved as above. ``runtime.localize_threads`` defaults to 1 from issue 23's
measurement of this case (a loaded 2-core CPU: 1096 ms p50 on 2 threads, 26 ms on 1); these
rows check that choice.

And a stream: the per-frame cost of each sequence matcher's update on its own (``step`` of
a similarity row against the ``--map-size`` map; target at most 2 ms median), and the p50 of
``Localizer.step(file)`` (sequence matching on the route's default) beside ``localize(file)``
on the same Localizer settings (target within 10 %), rounds interleaved.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import os
import shlex
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from _common import ROOT, busy_cores, machine, write

import adapt
from adapt.commands.build import build_model, extract_options, model_spec, search_options, sequence_options
from adapt.config import load_config, to_yaml
from adapt.evaluation.extract import extract_descriptors
from adapt.evaluation.search import build_index, search
from adapt.evaluation.sequence import MATCHERS, build_matcher
from adapt.models.portable import save_model
from adapt.routes.adaptation import ROUTE_DEFAULTS
from adapt.routes.mapping import save_map
from adapt.routes.store import RouteStore
from adapt.utils.device import resolve_precision
from adapt.utils.io import sha1_file
from adapt.utils.paths import shared_data

TARGET_MS = 60  # issue 16: p50 per 224 px image on the 2-core build machine
SEQUENCE_STEP_MS = 2.0  # issue 23: median cost of one sequence update on a 10k-frame map
STREAM_OVER_SINGLE = 1.10  # issue 23: streaming p50 within 10 % of single-frame localisation
INDEXES = ("flat", "ivfpq")


def query_images(n: int) -> tuple[list[Path], str]:
    gp = shared_data("gardens_point_walking")
    if gp is not None:
        files = sorted(f for side in ("day_left", "day_right") for f in (gp / side).glob("*.jpg"))
        label = "Gardens Point walking day frames (960x540 JPEG)"
    else:
        files = sorted((ROOT / "data" / "synth" / "day" / "frames").glob("*.jpg"))
        label = "synthetic world day frames (data/synth JPEG)"
    if len(files) < n:
        raise SystemExit(f"localize.py: {n} query JPEGs needed, {len(files)} found (shared/data/gardens_point_walking, or `adapt synth` for data/synth)")
    return files[:n], label


def route_config(depth: int, size: int):
    return load_config(
        None,
        [
            *(f"{k}={v}" for k, v in ROUTE_DEFAULTS.items()),
            "model.backbone=vit_small_patch16_224",
            f"model.depth={depth}",
            "model.weights=none",
            f"data.image_size=[{size},{size}]",
            "runtime.device=cpu",
        ],
    )


def make_route(root: Path, cfg, map_size: int) -> RouteStore:
    """A route whose model.pt is written as ``adapt route adapt`` writes it, with one exact
    and one IVF-PQ map of ``map_size`` random unit descriptors tied to that model.pt."""
    store = RouteStore(root, "bench")
    store.traversals_dir.mkdir(parents=True)  # what makes a folder a route; no traversal is read
    store.model_dir.mkdir()
    torch.manual_seed(0)
    model, source = build_model(cfg)
    save_model(store.model_dir / "model.pt", model, model_spec(cfg, source))
    (store.model_dir / "config.yaml").write_text(to_yaml(cfg))
    sha = sha1_file(store.model_file())
    dim = model.head.out_dim()
    rng = np.random.default_rng(0)
    desc = rng.standard_normal((map_size, dim), dtype=np.float32)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    ids = np.arange(map_size)
    # a frame every 0.1 s and 0.5 m along a line: a mapped traversal with positions
    frames = pd.DataFrame({"id": ids, "frame": [f"{i:06d}.jpg" for i in ids], "t": ids * 0.1, "x": ids * 0.5, "y": np.zeros(map_size)})
    with store.writer():
        for kind in INDEXES:
            search_opts = search_options(dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, index=kind)))
            index = build_index(desc, kind, **search_opts.index_kwargs)
            save_map(
                store,
                kind,
                index,
                frames,
                {
                    "checkpoint_sha1": sha,
                    "dim": dim,
                    "index": kind,
                    "image_size": list(cfg.data.image_size),
                    "index_kwargs": search_opts.index_kwargs if kind != "flat" else {},
                },
            )
    return store


def models(store: RouteStore, threads: int) -> dict:
    """label -> descriptor backend: the route's model.pt through ``adapt.load`` and, with the
    [deploy] extra, its OpenVINO export at the runtime's default precision."""
    model = adapt.load(store.dir, device="cpu")
    # precision "auto": bf16 weights only where this CPU multiplies bf16 natively
    out = {f"PyTorch, {resolve_precision(model.precision, model.device)} (adapt.load)": model}
    if importlib.util.find_spec("openvino") is not None:
        from adapt.commands.export import export_model
        from adapt.deploy.runtime import ExportedModel
        from adapt.routes.adaptation import export_source

        folder, _ = export_model(export_source(store.name, store.root), "openvino")
        # torch's thread count, so both run on the same cores (OpenVINO would otherwise take all)
        exported = ExportedModel(folder, threads=threads)
        out[f"OpenVINO export ({exported.precision})"] = exported
    return out


def extraction(model, cfg, batch: int):
    """``files -> descriptors`` at ``batch``, as adapt's extraction path runs it for this backend."""
    if isinstance(model, torch.nn.Module):
        opts = dataclasses.replace(extract_options(cfg), batch_size=batch, cache_dir=None)
        return lambda fs: extract_descriptors(model, fs, opts, desc="bench extract")
    return lambda fs: model.extract(fs, batch_size=batch)


def latencies(loc: adapt.Localizer, files: list[Path], k: int) -> list[float]:
    out = []
    for f in files:
        t0 = time.perf_counter()
        loc.localize(f, top_k=k)
        out.append(time.perf_counter() - t0)
    return out


def throughput(fn, files: list[Path]) -> float:
    t0 = time.perf_counter()
    fn(files)
    return len(files) / (time.perf_counter() - t0)


def localizers(store: RouteStore, backends: dict, batch: int, threads: int) -> dict:
    """(model, map, batch 1 or ``batch``) -> Localizer on ``threads``; those of one model share
    it, each holds its own map."""
    return {
        (name, kind, b): adapt.Localizer(store.dir, map=kind, model=model, batch_size=b, threads=threads)
        for name, model in backends.items()
        for kind in INDEXES
        for b in (1, batch)
    }


def under_load(store: RouteStore, backends: dict, files: list[Path], k: int, rounds: int) -> tuple[list[int], dict, dict]:
    """(thread counts, idle figures, loaded figures): (model, threads) -> per round the latency
    of ``localize(file)`` of each of ``files`` on the exact map, on the idle CPU and then with a
    busy process on every core."""
    from adapt.deploy.runtime import ExportedModel

    cores = os.cpu_count() or 1
    counts = sorted({1, cores})
    # torch's count is set per call; an export's runtime is compiled for its count
    locs = {
        (name, t): adapt.Localizer(store.dir, map="flat", model=model.folder if isinstance(model, ExportedModel) else model, batch_size=1, threads=t)
        for name, model in backends.items()
        for t in counts
    }
    by_key = {key: (lambda fs, loc=loc: latencies(loc, fs, k), files[:3]) for key, loc in locs.items()}
    idle = interleaved(by_key, files, rounds)
    with busy_cores(cores):
        loaded = interleaved(by_key, files, rounds)
    return counts, idle, loaded


def step_costs(map_size: int, steps: int = 300) -> dict:
    """method -> per-step seconds of its matcher's update on random similarity rows."""
    rng = np.random.default_rng(0)
    rows = rng.uniform(-1, 1, (steps, map_size))
    settings = dataclasses.asdict(sequence_options(load_config(None, [])).settings)
    out = {}
    for method in sorted(MATCHERS):
        matcher = build_matcher(method, map_size, **settings)
        for r in rows[:5]:
            matcher.step(r)
        times = []
        for r in rows:
            t0 = time.perf_counter()
            matcher.step(r)
            times.append(time.perf_counter() - t0)
        out[method] = times
    return out


def streaming(store: RouteStore, backends: dict, files: list[Path], k: int, rounds: int, threads: int) -> dict:
    """(model, "single" | "stream") -> per round the latency of ``localize(file)`` or of
    ``step(file)`` along the route, each image once in order."""
    by_key = {}
    for name, model in backends.items():
        single = adapt.Localizer(store.dir, map="flat", model=model, batch_size=1, threads=threads)
        stream = adapt.Localizer(store.dir, map="flat", model=model, batch_size=1, threads=threads)

        def steps(fs, loc=stream):
            loc.reset()
            out = []
            for f in fs:
                t0 = time.perf_counter()
                loc.step(f, top_k=k)
                out.append(time.perf_counter() - t0)
            return out

        by_key[(name, "single")] = (lambda fs, loc=single: latencies(loc, fs, k), files[:3])
        by_key[(name, "stream")] = (steps, files[:3])
    return interleaved(by_key, files, rounds)


def tasks(locs: dict, cfg, backends: dict, files: list[Path], k: int, batch: int) -> dict:
    """(kind, model, map, batch) -> (run(files) -> figure, warm-up files)."""
    out = {}
    for (name, kind, b), loc in locs.items():
        if b == 1:
            out[("latency", name, kind, 1)] = (lambda fs, loc=loc: latencies(loc, fs, k), files[:3])
        out[("stream", name, kind, b)] = (lambda fs, loc=loc: throughput(lambda q: loc.localize(q, top_k=k), fs), files[: b + len(files) % b])
    for name, model in backends.items():
        extract = extraction(model, cfg, batch)
        out[("extract", name, None, batch)] = (lambda fs, run=extract: throughput(run, fs), files[: batch + len(files) % batch])
    return out


def interleaved(by_key: dict, files: list[Path], rounds: int) -> dict:
    """key -> one figure per round, each task run once per round after one warm-up call; each
    round starts at the next task, so none always follows the same one."""
    for run, warm in by_key.values():
        run(warm)
    keys = list(by_key)
    figures = {key: [] for key in keys}
    for r in range(rounds):
        for key in keys[r % len(keys) :] + keys[: r % len(keys)]:
            figures[key].append(by_key[key][0](files))
        print(f"round {r + 1}/{rounds} done", flush=True)
    return figures


def breakdown(backends: dict, maps: dict, files: list[Path], k: int) -> dict:
    """model -> median ms per image of each stage of ``localize`` at batch 1, timed apart."""
    out = {}
    for name, model in backends.items():
        stages = {"decode + preprocess": [], "forward": [], **{f"search {kind}": [] for kind in maps}}
        for f in files:
            t0 = time.perf_counter()
            x = model.transform(f)
            t1 = time.perf_counter()
            d = model.describe((np.stack if isinstance(x, np.ndarray) else torch.stack)([x]))
            t2 = time.perf_counter()
            stages["decode + preprocess"].append(t1 - t0)
            stages["forward"].append(t2 - t1)
            for kind, index in maps.items():
                t3 = time.perf_counter()
                search(index, d, k)
                stages[f"search {kind}"].append(time.perf_counter() - t3)
        out[name] = {stage: statistics.median(t) * 1e3 for stage, t in stages.items()}
    return out


def spread(values: list[float], scale: float = 1.0) -> str:
    return f"{statistics.median(values) * scale:.1f} ({min(values) * scale:.1f}-{max(values) * scale:.1f})"


def percentiles(rounds: list[list[float]]) -> tuple[list[float], list[float]]:
    """Per round, the p50 and p95 of its latencies."""
    return [float(np.percentile(r, 50)) for r in rounds], [float(np.percentile(r, 95)) for r in rounds]


def loaded_table(names: list[str], load: tuple[list[int], dict, dict]) -> tuple[str, list[dict]]:
    counts, idle, loaded = load
    med = statistics.median
    rows, data = [], []
    for name in names:
        one = med(percentiles(loaded[(name, 1)])[0])
        for t in counts:
            (i50, i95), (l50, l95) = percentiles(idle[(name, t)]), percentiles(loaded[(name, t)])
            data.append(
                {
                    "model": name,
                    "threads": t,
                    "idle_p50_ms": med(i50) * 1e3,
                    "idle_p95_ms": med(i95) * 1e3,
                    "loaded_p50_ms": med(l50) * 1e3,
                    "loaded_p95_ms": med(l95) * 1e3,
                    "loaded_p50_vs_1_thread": med(l50) / one,
                    "rounds": {"idle_p50_s": i50, "idle_p95_s": i95, "loaded_p50_s": l50, "loaded_p95_s": l95},
                }
            )
            rows.append(
                f"| {name} | {t} | {spread(i50, 1e3)} | {spread(i95, 1e3)} | {spread(l50, 1e3)} | {spread(l95, 1e3)} | "
                f"**{data[-1]['loaded_p50_vs_1_thread']:.2f}** |"
            )
    header = (
        "| model | threads | p50 ms, idle | p95 ms, idle | p50 ms, loaded | p95 ms, loaded | loaded p50 / 1 thread's |\n"
        "| --- | --- | --- | --- | --- | --- | --- |\n"
    )
    return header + "\n".join(rows) + "\n", data


def report(
    args,
    command: str,
    source: str,
    threads: int,
    names: list[str],
    figures: dict,
    stages: dict,
    maps: dict,
    load: tuple[list[int], dict, dict],
    seq: tuple[dict, dict],
) -> None:
    rows, data = [], []
    med = statistics.median
    for name in names:
        extract = figures[("extract", name, None, args.batch)]
        for kind in INDEXES:
            p50, p95 = percentiles(figures[("latency", name, kind, 1)])
            s1, sb = figures[("stream", name, kind, 1)], figures[("stream", name, kind, args.batch)]
            entry = {
                "model": name,
                "map": kind,
                "p50_ms": med(p50) * 1e3,
                "p95_ms": med(p95) * 1e3,
                "p50_vs_target": med(p50) * 1e3 / TARGET_MS,
                "stream_b1_images_per_s": med(s1),
                f"stream_b{args.batch}_images_per_s": med(sb),
                f"extract_b{args.batch}_images_per_s": med(extract),
                "stream_b1_vs_extract": med(s1) / med(extract),
                f"stream_b{args.batch}_vs_extract": med(sb) / med(extract),
                "rounds": {"p50_s": p50, "p95_s": p95, "stream_b1": s1, f"stream_b{args.batch}": sb, "extract": extract},
            }
            data.append(entry)
            rows.append(
                f"| {name} | {kind} | {spread(p50, 1e3)} | {spread(p95, 1e3)} | **{entry['p50_vs_target']:.2f}** | {spread(s1)} | {spread(sb)} | "
                f"{spread(extract)} | {entry['stream_b1_vs_extract']:.2f} | **{entry[f'stream_b{args.batch}_vs_extract']:.2f}** |"
            )
    split = [f"| {name} | " + " | ".join(f"{stages[name][s]:.2f}" for s in stages[name]) + " |" for name in names]
    loaded, loaded_data = loaded_table(names, load)
    stage_names = list(stages[names[0]])
    info = machine()
    versions = {}
    if importlib.util.find_spec("openvino") is not None:
        import openvino

        versions["openvino"] = openvino.__version__.split("-")[0]
    model_name = "ViT-S/16" if args.depth == 12 else f"ViT-S/16 cut to {args.depth} blocks"
    ivfpq = maps["ivfpq"].get("index_kwargs", {})
    b = args.batch
    body = (
        f"Command: `{command}`. {model_name} + SALAD ({maps['flat']['dim']}-d), **random weights** (timing only), {args.size} px, "
        f"saved as a route's model.pt and run through `adapt.Localizer`; a map of {args.map_size:,} random unit descriptors, "
        f"exact (`flat`) or IVF-PQ ({ivfpq}, eval's defaults); top {args.top_k}. Queries: {args.images} {source}, each a file "
        f"decoded by the Localizer. {args.rounds} interleaved rounds after a warm-up call each; medians (min-max) over rounds; "
        f"torch threads {threads}"
        + (f", OpenVINO {versions['openvino']} on as many threads" if versions else ", no OpenVINO (the [deploy] extra is not installed)")
        + f". Target: p50 at most {TARGET_MS} ms per 224 px image, and streaming within 20 % of batch extraction.\n\n"
        f"| model | map | p50 ms, batch 1 | p95 ms, batch 1 | p50 / {TARGET_MS} ms | stream img/s, batch 1 | stream img/s, batch {b} | "
        f"extraction img/s, batch {b} | stream batch 1 / extraction | stream batch {b} / extraction |\n"
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n" + "\n".join(rows) + "\n\n"
        "p50 and p95: `localize(file)` of one image at a time, end to end (decode, preprocess, forward, search, match rows). "
        "Stream: `localize(files)` over all of them, decoding in the background thread while the network runs. Extraction: "
        f"the same files through `extract_descriptors` (the export: `ExportedModel.extract`) at batch {b}, decoding included, no search.\n\n"
        "Where one image's time goes (median ms per image at batch 1, each stage timed on its own, one pass after the rounds):\n\n"
        "| model | " + " | ".join(stage_names) + " |\n| --- | " + " | ".join("---" for _ in stage_names) + " |\n" + "\n".join(split) + "\n\n"
        f"A loaded CPU, as a robot's is: `localize(file)` of {args.loaded_images} of the images one at a time against the exact map, "
        f"on 1 thread and on all {os.cpu_count()} cores (`Localizer(threads=...)`, the export compiled for each), on the idle CPU and "
        f"then with a busy-loop process on every core; {args.rounds} interleaved rounds each, medians (min-max) over rounds. "
        "`runtime.localize_threads` (`--threads`, `Localizer(threads=)`) defaults to 1, the count these rows are to confirm.\n\n"
        + loaded
        + "\n"
        + sequence_text(args, names, seq, threads)
    )
    write(
        "localize",
        "Localisation latency: one image at a time through adapt.Localizer",
        body,
        {
            "machine": info,
            "versions": versions,
            "command": command,
            "depth": args.depth,
            "size": args.size,
            "map_size": args.map_size,
            "images": args.images,
            "query_source": source,
            "rounds": args.rounds,
            "batch": b,
            "top_k": args.top_k,
            "target_ms": TARGET_MS,
            "torch_threads": threads,
            "maps": maps,
            "rows": data,
            "stages_ms": stages,
            "loaded_images": args.loaded_images,
            "loaded": loaded_data,
            "sequence_step_s": seq[0],
            "streaming": {f"{n} / {m}": v for (n, m), v in seq[1].items()},
        },
    )


def sequence_text(args, names: list[str], seq: tuple[dict, dict], threads: int) -> str:
    costs, stream = seq
    med = statistics.median
    lines = [
        f"Sequence matching: one update of each matcher against the {args.map_size:,}-frame map (median ms over {len(next(iter(costs.values())))} "
        f"steps on random similarity rows; target at most {SEQUENCE_STEP_MS:g} ms), and `Localizer.step(file)` along the route against "
        f"`localize(file)`, {args.loaded_images} images in order on {threads} threads, {args.rounds} interleaved rounds "
        f"(target: stream p50 within {STREAM_OVER_SINGLE - 1:.0%}):",
        "",
        "| matcher | median ms per update | p95 ms | median / target |",
        "| --- | --- | --- | --- |",
    ]
    for method, times in costs.items():
        lines.append(f"| {method} | {med(times) * 1e3:.3f} | {np.percentile(times, 95) * 1e3:.3f} | **{med(times) * 1e3 / SEQUENCE_STEP_MS:.2f}** |")
    lines += ["", "| model | p50 ms, single frame | p50 ms, along the route | stream / single |", "| --- | --- | --- | --- |"]
    for name in names:
        one, along = percentiles(stream[(name, "single")])[0], percentiles(stream[(name, "stream")])[0]
        lines.append(f"| {name} | {spread(one, 1e3)} | {spread(along, 1e3)} | **{med(along) / med(one):.3f}** |")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--depth", type=int, default=12, help="ViT blocks (12: ViT-S/16; 2 for a quick check)")
    p.add_argument("--size", type=int, default=224, help="square input size in pixels")
    p.add_argument("--map-size", type=int, default=10000, help="map frames (random unit descriptors)")
    p.add_argument("--images", type=int, default=200, help="query JPEG files, each localised on its own")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds (the medians are over these)")
    p.add_argument("--batch", type=int, default=32, help="batch of the extraction the stream is compared with")
    p.add_argument("--top-k", type=int, default=5)
    p.add_argument("--loaded-images", type=int, default=50, help="images of the loaded-CPU rows (on every core, one can take a second)")
    args = p.parse_args()
    if not 1 <= args.loaded_images <= args.images:
        p.error(f"--loaded-images must be 1..--images ({args.images}), got {args.loaded_images}")
    command = shlex.join(["python", "benchmarks/localize.py", *sys.argv[1:]])
    files, source = query_images(args.images)
    cfg = route_config(args.depth, args.size)
    threads = torch.get_num_threads()
    with tempfile.TemporaryDirectory(prefix="bench-localize-") as tmp:
        store = make_route(Path(tmp), cfg, args.map_size)
        backends = models(store, threads)
        locs = localizers(store, backends, args.batch, threads)
        figures = interleaved(tasks(locs, cfg, backends, files, args.top_k, args.batch), files, args.rounds)
        maps = {kind: locs[(next(iter(backends)), kind, 1)].map for kind in INDEXES}
        stages = breakdown(backends, {kind: m.index for kind, m in maps.items()}, files, args.top_k)
        load = under_load(store, backends, files[: args.loaded_images], args.top_k, args.rounds)
        seq = (step_costs(args.map_size), streaming(store, backends, files[: args.loaded_images], args.top_k, args.rounds, threads))
    report(args, command, source, threads, list(backends), figures, stages, {kind: m.info for kind, m in maps.items()}, load, seq)


if __name__ == "__main__":
    main()
