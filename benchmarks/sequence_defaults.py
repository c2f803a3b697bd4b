"""How ``eval.sequence``'s defaults were chosen: matchers and settings on the validation world.

    python benchmarks/sequence_defaults.py

The validation world (data/study/val, seed 501: in neither the pretraining corpus nor the
target world) with the generic ViT-S/16 + GeM off the shelf, whole traversals, each hard
condition against day. Rows: single frames; the windowed matcher at L in {1, 5, 10, 20} under
three contrast normalisations (a 10-frame local window, a 50-frame one, the whole row) and
without contrast; the filter at temperatures 0.3, 1 and 3 under the same normalisations.
Column: R@1. The defaults are the best row here; benchmarks/sequence.py then reports them on
other data, where nothing is chosen.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from _common import ROOT, write
from sequence import GENERIC, config

from adapt.evaluation.extract import extract_descriptors
from adapt.evaluation.recall import recall_at_k
from adapt.evaluation.sequence import SequenceSettings, build_matcher
from adapt.recipes.build import build_model, build_route, extract_options

CONDITIONS = ("day_offset", "late_afternoon", "night")
WINDOWS = {"local 10": 10, "local 50": 50, "whole row": 0}


def r1(scores: np.ndarray, positives) -> float:
    ranked = np.argsort(-scores, axis=1, kind="stable")[:, :1]
    return recall_at_k(ranked, positives, (1,)).recalls[1]


def candidates() -> dict[str, tuple[str, SequenceSettings]]:
    out = {}
    for wname, window in WINDOWS.items():
        for length in (1, 5, 10, 20):
            out[f"windowed L {length}, contrast {wname}"] = ("windowed", SequenceSettings(length=length, contrast_window=window))
        for t in (0.3, 1.0, 3.0):
            out[f"filter T {t:g}, contrast {wname}"] = ("filter", SequenceSettings(contrast_window=window, temperature=t))
    for length in (5, 10, 20):
        out[f"windowed L {length}, no contrast"] = ("windowed", SequenceSettings(length=length, contrast=False))
    return out


def main() -> None:
    root = ROOT / "data" / "study" / "val"
    if not (root / "world.json").is_file():
        raise SystemExit(f"no validation world at {root}: render it with `make data/study/val/world.json`")
    cfg = config([f"_base_={ROOT / 'configs/datasets/synth.yaml'}", f"data.root={root}", "data.queries=[night]"], GENERIC, 224)
    route = build_route(cfg.data)
    model, _ = build_model(cfg)
    opts = extract_options(cfg)
    db = route.traversal(cfg.data.database)
    d_db, _ = extract_descriptors(model, db.frames, opts)
    sims = {}
    for cond in CONDITIONS:
        q = route.traversal(cond)
        d_q, _ = extract_descriptors(model, q.frames, opts)
        sims[cond] = ((d_q @ d_db.T).astype(np.float64), route.positives(q, db))
    rows = {"single frames": {c: r1(s, p) for c, (s, p) in sims.items()}}
    for name, (method, settings) in candidates().items():
        rows[name] = {c: r1(build_matcher(method, s.shape[1], **dataclasses.asdict(settings)).match(s), p) for c, (s, p) in sims.items()}
    lines = ["| matching | " + " | ".join(CONDITIONS) + " |", "| --- |" + " --- |" * len(CONDITIONS)]
    lines += [f"| {name} | " + " | ".join(f"{r[c]:.3f}" for c in CONDITIONS) + " |" for name, r in rows.items()]
    body = "Validation world (seed 501), generic ViT-S/16 + GeM off the shelf, whole traversals against day; R@1.\n\n" + "\n".join(lines) + "\n"
    write("sequence_defaults", "Choosing the sequence defaults on the validation world", body, {"rows": rows})


if __name__ == "__main__":
    main()
