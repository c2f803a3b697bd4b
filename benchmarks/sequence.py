"""Sequence matching against single frames, on real and procedural routes, off the shelf.

    python benchmarks/sequence.py [--size 224]

Data: Gardens Point day_right against day_left (../shared/data, +-3 frames), the procedural
world's day_offset and night against day (data/synth, within 3.5 m) and Corridor's query
against ref (+-2 frames), whole traversals. Features: ViT-S/16 + GeM with random init and from
the generic checkpoint made here, off the shelf, extracted as ``adapt eval`` extracts them.
Rows: single-frame, the windowed matcher at L in {1, 3, 5, 10, 20} and the filter, with
``eval.sequence``'s defaults otherwise; and the classic as an anchor, SeqSLAM on
patch-normalised 64 x 32 grayscale pixels (8 x 8 patches) with the windowed matcher.
Columns: R@1, R@5, AUC-PR and recall at 100 % precision of the top-1 answers over their score.
Then, per hard condition, ΔR@1 of the default method against single frames with the paired
interval of ``adapt.evaluation.stats`` (one run a side: the queries' variation only) beside R@1
at chance; and streams with another route's frames (another dataset's queries against this
map) inserted at three places: how many of them the default accepts at the threshold that
reaches 99 % precision on the route's own frames, how many route frames after each it takes to
be right again, and what a matcher reset at the return takes (the floor).

Last, the confidence signal, chosen on the validation world (data/study/val, never reported
as a result): AUC-PR and R@99%P of the top-1 answers ranked by their raw score, or by their
margin over the best competitor outside the positive window, single-frame and along the
route, with the filter's posterior alone (agreement 0) beside them.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import torch
from _common import ROOT, machine, write
from PIL import Image

from adapt.commands.build import build_model, build_route, extract_options, sequence_options
from adapt.config import load_config
from adapt.evaluation.evaluate import confidence
from adapt.evaluation.extract import extract_descriptors
from adapt.evaluation.precision_recall import margin_scores, pr_curve
from adapt.evaluation.recall import recall_at_k
from adapt.evaluation.sequence import SequenceSettings, build_matcher
from adapt.evaluation.stats import chance_band, chance_recall, paired_effect
from adapt.utils.paths import shared_data

LENGTHS = (1, 3, 5, 10, 20)
GENERIC = ["model.backbone=vit_small_patch16_224", f"model.weights={ROOT / 'experiments/pretrain/generic_vits16.safetensors'}"]
FEATURES = {"random init": ["model.backbone=vit_small_patch16_224", "model.weights=none"], "generic": GENERIC}


def datasets() -> dict[str, list[str]]:
    """name -> config overrides of every pair that is present on this machine."""
    out = {}
    gp, corridor = shared_data("gardens_point_walking"), shared_data("corridor")
    if gp is not None:
        out["Gardens Point day_right"] = [f"_base_={ROOT / 'configs/datasets/gardens_point.yaml'}", f"data.root={gp}", "data.queries=[day_right]"]
    if (ROOT / "data" / "synth" / "world.json").is_file():
        base = f"_base_={ROOT / 'configs/datasets/synth.yaml'}"
        out["procedural day_offset"] = [base, f"data.root={ROOT / 'data/synth'}", "data.queries=[day_offset]"]
        out["procedural night"] = [base, f"data.root={ROOT / 'data/synth'}", "data.queries=[night]"]
    if corridor is not None:
        out["Corridor"] = [f"_base_={ROOT / 'configs/datasets/corridor.yaml'}", f"data.root={corridor}"]
    return out


def config(data: list[str], features: list[str], size: int):
    base = [o.split("=", 1)[1] for o in data if o.startswith("_base_=")]
    rest = [o for o in data if not o.startswith("_base_=")]
    return load_config(
        base[0] if base else None,
        [*rest, *features, "head.name=gem", f"data.image_size=[{size},{size}]", "eval.split=all", "cache.descriptors_dir=", "runtime.device=cpu"],
    )


def pixels(frames) -> np.ndarray:
    """SeqSLAM's image: 64 x 32 grayscale, each 8 x 8 patch normalised to zero mean, unit std."""
    out = []
    for f in frames:
        a = np.asarray(Image.open(f).convert("L").resize((64, 32), Image.BILINEAR), np.float64)
        p = a.reshape(4, 8, 8, 8).transpose(0, 2, 1, 3).reshape(32, 64)
        p = (p - p.mean(1, keepdims=True)) / (p.std(1, keepdims=True) + 1e-6)
        out.append(p.reshape(-1))
    return np.stack(out)


def scores_of(sims: np.ndarray, method: str, settings: SequenceSettings) -> np.ndarray:
    if method == "single":
        return sims
    return build_matcher(method, sims.shape[1], **dataclasses.asdict(settings)).match(sims)


def measure(scores: np.ndarray, positives) -> dict:
    ranked = np.argsort(-scores, axis=1, kind="stable")[:, :10]
    r = recall_at_k(ranked, positives, (1, 5, 10))
    top = np.take_along_axis(scores, ranked[:, :1], axis=1)[:, 0]
    return {"R@1": r.recalls[1], "R@5": r.recalls[5], **confidence(top, r, {}, "top-1"), "correct": r.correct[:, 0], "top": top, "has": r.has_positive}


def rows_for(sims, positives, default: SequenceSettings, default_method: str) -> dict[str, dict]:
    rows = {"single-frame": measure(sims, positives)}
    for length in LENGTHS:
        rows[f"windowed L={length}"] = measure(scores_of(sims, "windowed", dataclasses.replace(default, length=length)), positives)
    rows["filter"] = measure(scores_of(sims, "filter", default), positives)
    rows["default"] = rows[f"windowed L={default.length}"] if default_method == "windowed" else rows["filter"]
    return rows


# route frames in a row that must be right (wherever the uninterrupted stream is) to count as
# recovered: the L for the default's window
RECOVERED = 10


def recovered_after(correct: np.ndarray, reference: np.ndarray) -> int:
    """Route frames until ``correct`` (top-1 right, from the return on) is right wherever
    ``reference`` (the uninterrupted stream's) is, for RECOVERED frames in a row; the frames
    left when it never is. A frame that the uninterrupted stream gets wrong too is no cost
    of the insertion."""
    ok = correct | ~reference
    return next((k for k in range(len(ok)) if ok[k : k + RECOVERED].all()), len(ok))


def inserted_stream(sims: np.ndarray, foreign: np.ndarray, positives, method: str, settings: SequenceSettings, at: int) -> dict:
    """``foreign`` (F, N): another route's frames against this map, inserted at query ``at``.
    How many of them the default accepts at the 99 %-precision threshold of the route's own
    frames; how many route frames after them it takes to be right again (``recovered_after``),
    and to have the uninterrupted stream's very top-1; and, the floor of either, how many a
    matcher reset at the return takes (a robot that knew it had been away)."""
    n = len(foreign)
    stream = np.concatenate([sims[:at], foreign, sims[at:]])
    scores = scores_of(stream, method, settings)
    clean = scores_of(sims, method, settings)
    own = np.r_[0:at, at + n : len(stream)]
    m, ref = measure(scores[own], positives), measure(clean, positives)
    point = pr_curve(m["top"], m["correct"], m["has"]).threshold_for_precision(0.99)
    threshold = point.threshold if point is not None else np.inf
    accepted = int((scores[at : at + n].max(1) >= threshold).sum())
    same = scores[own].argmax(1)[at:] == clean.argmax(1)[at:]
    reset = measure(scores_of(sims[at:], method, settings), positives[at:])
    return {
        "accepted": accepted,
        "inserted": n,
        "right_after": recovered_after(m["correct"][at:], ref["correct"][at:]),
        "same_after": int(np.argmax(same)) if same.any() else len(same),
        "reset_right_after": recovered_after(reset["correct"], ref["correct"][at:]),
        "threshold": float(threshold),
    }


def insertions(sims: np.ndarray, other: np.ndarray, d_db: np.ndarray, positives, method: str, settings: SequenceSettings) -> list[dict]:
    """``inserted_stream`` at a quarter, half and three quarters of the stream, each with ten
    frames from another stretch of the other route (its start, a third and two thirds in)."""
    out = []
    for k, at in enumerate((len(sims) // 4, len(sims) // 2, 3 * len(sims) // 4)):
        start = min(k * len(other) // 3, max(len(other) - 10, 0))
        foreign = (other[start : start + 10] @ d_db.T).astype(np.float64)
        out.append(inserted_stream(sims, foreign, positives, method, settings, at))
    return out


def signals(sims: np.ndarray, db_ids: np.ndarray, positives, window: int, default_opts) -> dict[str, dict]:
    """AUC-PR and R@99%P of each confidence signal on one query traversal."""
    out = {}
    seq = scores_of(sims, default_opts.method, default_opts.settings)
    posterior = scores_of(sims, "filter", dataclasses.replace(default_opts.settings, agreement=0.0))
    for name, scores in (("single-frame", sims), (f"sequence ({default_opts.method})", seq), ("filter posterior alone (agreement 0)", posterior)):
        ranked = np.argsort(-scores, axis=1, kind="stable")[:, :10]
        r = recall_at_k(ranked, positives, (1,))
        top = np.take_along_axis(scores, ranked, axis=1)
        out[f"{name}, raw score"] = confidence(top[:, 0], r, {}, "raw")
        out[f"{name}, margin"] = confidence(margin_scores(top, db_ids[ranked], window), r, {}, "margin")
    return out


def validation_signals(size: int, default_opts) -> dict[str, dict]:
    """The confidence signals of ``signals`` on every hard condition of the validation world."""
    root = ROOT / "data" / "study" / "val"
    if not (root / "world.json").is_file():
        return {}
    out = {}
    cfg = config([f"_base_={ROOT / 'configs/datasets/synth.yaml'}", f"data.root={root}", "data.queries=[night]"], GENERIC, size)
    route = build_route(cfg.data)
    model, _ = build_model(cfg)
    opts = extract_options(cfg)
    db = route.traversal(cfg.data.database)
    d_db, _ = extract_descriptors(model, db.frames, opts)
    for cond in ("day_offset", "night", "late_afternoon"):
        if cond not in route.traversals:
            continue
        q = route.traversal(cond)
        d_q, _ = extract_descriptors(model, q.frames, opts)
        out[cond] = signals((d_q @ d_db.T).astype(np.float64), db.ids, route.positives(q, db), cfg.infonce.pos_window, default_opts)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--size", type=int, default=224)
    args = p.parse_args()
    torch.manual_seed(0)
    defaults = load_config().eval.sequence
    default_opts = sequence_options(load_config())
    table, deltas, streams, data = [], [], [], {}
    for dname, dover in datasets().items():
        for fname, fover in FEATURES.items():
            cfg = config(dover, fover, args.size)
            route = build_route(cfg.data)
            db, q = route.traversal(cfg.data.database), route.traversal(cfg.data.queries[0])
            positives = route.positives(q, db)
            model, _ = build_model(cfg)
            opts = extract_options(cfg)
            d_db, _ = extract_descriptors(model, db.frames, opts)
            d_q, _ = extract_descriptors(model, q.frames, opts)
            sims = (d_q @ d_db.T).astype(np.float64)
            rows = rows_for(sims, positives, default_opts.settings, defaults.method)
            for name, r in rows.items():
                if name != "default":
                    table.append((dname, fname, name, r))
            e = paired_effect(
                rows["default"]["correct"][rows["default"]["has"]][None].astype(float),
                rows["single-frame"]["correct"][rows["single-frame"]["has"]][None].astype(float),
            )
            chance = chance_band(chance_recall([len(p) for p in positives if len(p)], len(db), 1))
            deltas.append((dname, fname, e, rows["default"]["R@1"], rows["single-frame"]["R@1"], chance))
            data[f"{dname} / {fname}"] = {k: {m: v for m, v in r.items() if m not in ("correct", "top", "has")} for k, r in rows.items()}
            # another route's frames inside the stream: another dataset's queries against this map
            streams.append((dname, fname, sims, positives, d_db, d_q))
        pdb, pq = pixels(db.frames), pixels(q.frames)
        # SeqSLAM compares patch-normalised images by the sum of absolute differences
        anchor = np.stack([-np.abs(row[None] - pdb).mean(-1) for row in pq])
        settings = SequenceSettings(v_min=0.8, v_max=1.25)
        for name, r in rows_for(anchor, positives, settings, "windowed").items():
            if name != "default" and name != "filter":
                table.append((dname, "SeqSLAM pixels (anchor)", name, r))
    others = {}
    for dname, fname, sims, positives, d_db, _ in streams:
        other = next((d_q for d, f, *_, d_q in streams if d != dname and f == fname), None)
        if other is not None:
            others[(dname, fname)] = insertions(sims, other, d_db, positives, defaults.method, default_opts.settings)
    signal_rows = validation_signals(args.size, default_opts)
    lines = ["| data | features | matching | R@1 | R@5 | AUC-PR | R@100%P |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for dname, fname, name, r in table:
        lines.append(f"| {dname} | {fname} | {name} | {r['R@1']:.3f} | {r['R@5']:.3f} | {r['AUC-PR']:.3f} | {r['R@100%P']:.3f} |")
    method = f"{defaults.method}" + (f" L={defaults.length}" if defaults.method == "windowed" else "")
    lines += [
        "",
        f"The default (`eval.sequence`: {method}, v {defaults.v_min:g}-{defaults.v_max:g}) against single frames, "
        "ΔR@1 with the 95 % interval over the queries (one run a side: features off the shelf have no training "
        "seed, so the queries are the only source of variance), beside R@1 at chance (random retrieval: its mean "
        "and the upper end of its 95 % range):",
        "",
        "| data | features | default R@1 | single-frame R@1 | chance R@1 (upper) | ΔR@1 [95% CI] | effective queries |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for dname, fname, e, seq_r1, single_r1, (chance, upper) in deltas:
        lo, hi = e.ci()
        lines.append(
            f"| {dname} | {fname} | {seq_r1:.3f} | {single_r1:.3f} | {chance:.3f} ({upper:.3f}) | {e.delta:+.3f} [{lo:+.3f}, {hi:+.3f}] "
            f"| {e.effective_queries:.0f} of {e.queries} |"
        )
    window = f"L = {defaults.length}" if defaults.method == "windowed" else "The filter keeps a belief, no window of L frames"
    lines += [
        "",
        "Another route's frames inside the stream (another dataset's queries against this map), ten at a time at a "
        "quarter, half and three quarters of the stream, each from another stretch of that route. *Accepted*: of "
        "the 30, those the default scored at or above the threshold of 99 % precision on the route's own frames. "
        f"Per insertion, route frames after the return until the matches are *right again* (right wherever the "
        f"uninterrupted stream is right, {RECOVERED} frames in a row), until the top-1 is *the same* as the "
        "uninterrupted stream's, and until a matcher *reset at the return* is right again (a robot that knew it had "
        f"been away; the floor of the first). {window}; the issue's target: right again within L = {RECOVERED} frames.",
        "",
        "| data | features | accepted of 30 | right again | same top-1 | reset at the return |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for (dname, fname), runs in others.items():
        cells = [", ".join(str(r[key]) for r in runs) for key in ("right_after", "same_after", "reset_right_after")]
        lines.append(f"| {dname} | {fname} | {sum(r['accepted'] for r in runs)} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Confidence signals on the validation world (data/study/val, generic features; chosen here, never on "
        "the data reported above), per query condition against day:",
        "",
        "| condition | signal | AUC-PR | R@99%P |",
        "| --- | --- | --- | --- |",
    ]
    for cond, rows in signal_rows.items():
        for name, c in rows.items():
            lines.append(f"| {cond} | {name} | {c['AUC-PR']:.3f} | {c['R@99%P']:.3f} |")
    write(
        "sequence",
        "Sequence matching against single frames (off the shelf)",
        "\n".join(lines) + "\n",
        {"machine": machine(), "rows": data, "inserted": {f"{d} / {f}": s for (d, f), s in others.items()}, "signals": signal_rows},
    )


if __name__ == "__main__":
    main()
