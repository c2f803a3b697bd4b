"""The worlds of `make pretrain` for gpu_pretrain.py, rendered where missing: the validation
world, and the corpus in parallel shards of its seeds (the same bytes as one ``adapt synth
corpus``, whose routes draw from their own seeds alone), merged into one folder."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from _common import ROOT

from adapt.utils.io import atomic_write_json


def render_worlds(corpus: Path, val: Path, dry: bool) -> None:
    """The corpus and validation world of `make pretrain` where missing: the corpus in
    parallel shards of seeds (the same bytes as one ``adapt synth corpus``), then merged."""
    synth = [sys.executable, "-m", "adapt", "synth"]
    run = dict(env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT)  # adapt importable without an install
    size = ["--size", "48"] if dry else ["--size", "224"]
    procs = []
    if not (val / "world.json").is_file():
        procs.append(subprocess.Popen([*synth, "--out", str(val), "--overwrite", "--seed", "500", "--frames", "12" if dry else "120", *size], **run))
    shards = []
    if corpus.is_dir() and any(corpus.iterdir()) and not (corpus / "corpus.json").is_file():
        raise SystemExit(f"gpu-pretrain: {corpus} has no corpus.json (a render cut short?): remove it and run again")
    if not (corpus / "corpus.json").is_file():
        seeds = list(range(1000, 1002 if dry else 1200))
        n = 2 if dry else max(1, min(len(seeds), (os.cpu_count() or 2) - 1))
        for k in range(n):
            part = seeds[k::n]
            shards.append(corpus.parent / f".{corpus.name}_shard{k}")
            cmd = [*synth, "corpus", "--out", str(shards[-1]), "--seeds", ",".join(map(str, part)), "--frames", "8" if dry else "120", *size]
            procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, **run))
    if any(p.wait() for p in procs):
        raise SystemExit("gpu-pretrain: rendering the worlds failed (see above)")
    if shards:
        merge_corpus(shards, corpus)


def merge_corpus(shards: list[Path], corpus: Path) -> None:
    parts = [json.loads((s / "corpus.json").read_text()) for s in shards]
    corpus.mkdir(parents=True, exist_ok=True)
    for s in shards:
        for d in s.iterdir():
            if d.is_dir():
                d.rename(corpus / d.name)
    order = {t: i for p in parts for i, t in enumerate(p["traversals"])}
    routes = sorted((r for p in parts for r in p["routes"]), key=lambda r: r["seed"])
    per: dict[str, int] = {}
    for p in parts:
        for c, n in p["totals"]["frames_per_condition"].items():
            per[c] = per.get(c, 0) + n
    merged = {
        **parts[0],
        "seeds": sorted(s for p in parts for s in p["seeds"]),
        # by seed, each route's traversals in their drawn order: as one render lists them
        "traversals": sorted((t for p in parts for t in p["traversals"]), key=lambda t: (int(t[1:6]), order[t])),
        "routes": routes,
    }
    merged["totals"] = {k: sum(p["totals"][k] for p in parts) for k in ("routes", "traversals", "frames")} | {"frames_per_condition": dict(sorted(per.items()))}
    atomic_write_json(corpus / "corpus.json", merged)
    for s in shards:
        shutil.rmtree(s)
