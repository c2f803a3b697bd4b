"""How ``eval.sequence``'s defaults were chosen: matchers and settings on the validation world.

    python benchmarks/sequence_defaults.py

The validation world (data/study/val, seed 501: in neither the pretraining corpus nor the
target world) with the generic ViT-S/16 + GeM off the shelf, whole traversals, each hard
condition against day. Rows: single frames; the windowed matcher at L in {1, 5, 10, 20} under
three contrast normalisations (a 10-frame local window, a 50-frame one, the whole row) and
without contrast; the filter at temperatures 0.3 to 8 under the same normalisations, and at
more relocalisation under the whole row. Columns: R@1, and on day_offset ten frames of another
street (the target world's, data/study/target) inserted mid-stream: how many the matcher
accepts at the 99 %-precision threshold of the route's own frames and how many route frames
it then takes to be right again wherever the uninterrupted stream is (as benchmarks/sequence.py
counts them). The default is the row of the best mean R@1 over day_offset and late_afternoon (night
is at chance for every row) among the rows under whole-row contrast: the one normalisation
that keeps the ranking of a single row, so that windowed L = 1 stays single-frame matching
exactly, as the issue asks. benchmarks/sequence.py then reports it on other data, where
nothing is chosen.

Then the filter's agreement (``eval.sequence.agreement``), which scales each step's scores by
how well the frame just taken shows the belief's top map frame and never changes a ranking:
at each candidate temperature (0: the plain posterior), AUC-PR and recall at 99 % precision
of the top-1 answers on day_offset and late_afternoon, and the inserted frames counted as
above over six insertions (ten frames from each of three stretches of the other street, at a
quarter, half and three quarters of each of the two streams: 60 frames, since one insertion
of ten is too few to choose by). Chosen: the fewest of the 60 accepted among the agreements
whose mean AUC-PR over day_offset and late_afternoon is within AUC_MARGIN of the plain
posterior's; ties go to the largest agreement (the gentlest factor).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from _common import ROOT, write
from sequence import GENERIC, config, inserted_stream, measure, scores_of

from adapt.commands.build import build_model, build_route, extract_options
from adapt.evaluation.extract import extract_descriptors
from adapt.evaluation.recall import recall_at_k
from adapt.evaluation.sequence import SequenceSettings

CONDITIONS = ("day_offset", "late_afternoon", "night")
CHOSEN_ON = ("day_offset", "late_afternoon")
WINDOWS = {"local 10": 10, "local 50": 50, "whole row": 0}
TEMPERATURES = (0.3, 1.0, 3.0, 5.0, 8.0)
AGREEMENTS = (0.0, 3.0, 1.0, 0.3, 0.1)
AUC_MARGIN = 0.02  # AUC-PR an agreement may cost the plain posterior's ranking of right answers


def r1(scores: np.ndarray, positives) -> float:
    ranked = np.argsort(-scores, axis=1, kind="stable")[:, :1]
    return recall_at_k(ranked, positives, (1,)).recalls[1]


def agreement_rows(sims: dict, foreign: np.ndarray, d_db: np.ndarray, settings: SequenceSettings) -> tuple[dict, str]:
    """Per agreement: AUC-PR and R@99%P on CHOSEN_ON, the frames accepted and the frames to
    recover over the six insertions of ``foreign``'s stretches; and the chosen agreement."""
    stretches = [(foreign[k : k + 10] @ d_db.T).astype(np.float64) for k in np.linspace(0, len(foreign) - 10, 3).astype(int)]
    rows = {}
    for a in AGREEMENTS:
        candidate = dataclasses.replace(settings, agreement=a)
        # measure's per-query arrays stay out of the JSON
        row = {
            c: {k: v for k, v in measure(scores_of(sims[c][0], "filter", candidate), sims[c][1]).items() if k not in ("correct", "top", "has")}
            for c in CHOSEN_ON
        }
        runs = []
        for c in CHOSEN_ON:
            s, p = sims[c]
            for stretch, at in zip(stretches, (len(s) // 4, len(s) // 2, 3 * len(s) // 4)):
                runs.append(inserted_stream(s, stretch, p, "filter", candidate, at))
        row["inserted"] = {
            "accepted": sum(r["accepted"] for r in runs),
            "inserted": sum(r["inserted"] for r in runs),
            "right_after": [r["right_after"] for r in runs],
            "same_after": [r["same_after"] for r in runs],
        }
        rows[f"{a:g}"] = row
    plain = np.mean([rows["0"][c]["AUC-PR"] for c in CHOSEN_ON])
    within = [n for n, r in rows.items() if np.mean([r[c]["AUC-PR"] for c in CHOSEN_ON]) >= plain - AUC_MARGIN]
    chosen = min(within, key=lambda n: (rows[n]["inserted"]["accepted"], -float(n) if float(n) > 0 else -np.inf))
    return rows, chosen


def candidates() -> dict[str, tuple[str, SequenceSettings]]:
    out = {"single frames": ("single", SequenceSettings())}
    for wname, window in WINDOWS.items():
        for length in (1, 5, 10, 20):
            out[f"windowed L {length}, contrast {wname}"] = ("windowed", SequenceSettings(length=length, contrast_window=window))
        for t in TEMPERATURES:
            out[f"filter T {t:g}, contrast {wname}"] = ("filter", SequenceSettings(contrast_window=window, temperature=t))
    for t in (3.0, 5.0):
        for relocalise in (0.05, 0.1, 0.2):
            out[f"filter T {t:g}, relocalise {relocalise:g}, contrast whole row"] = ("filter", SequenceSettings(temperature=t, relocalise=relocalise))
    for length in (5, 10, 20):
        out[f"windowed L {length}, no contrast"] = ("windowed", SequenceSettings(length=length, contrast=False))
    return out


def descriptors(root, queries):
    cfg = config([f"_base_={ROOT / 'configs/datasets/synth.yaml'}", f"data.root={root}", f"data.queries=[{','.join(queries)}]"], GENERIC, 224)
    route = build_route(cfg.data)
    model, _ = build_model(cfg)
    opts = extract_options(cfg)
    db = route.traversal(cfg.data.database)
    d_db, _ = extract_descriptors(model, db.frames, opts)
    out = {}
    for cond in queries:
        q = route.traversal(cond)
        out[cond] = (extract_descriptors(model, q.frames, opts)[0], route.positives(q, db))
    return d_db, out


def main() -> None:
    root, other = ROOT / "data" / "study" / "val", ROOT / "data" / "study" / "target"
    for r in (root, other):
        if not (r / "world.json").is_file():
            raise SystemExit(f"no world at {r}: render it with `make {r.relative_to(ROOT)}/world.json`")
    d_db, queries = descriptors(root, CONDITIONS)
    sims = {c: ((d_q @ d_db.T).astype(np.float64), p) for c, (d_q, p) in queries.items()}
    _, foreign = descriptors(other, ("day_offset",))
    mid = len(foreign["day_offset"][0]) // 2
    inserted = (foreign["day_offset"][0][mid : mid + 10] @ d_db.T).astype(np.float64)
    rows = {}
    for name, (method, settings) in candidates().items():
        row = {c: r1(scores_of(s, method, settings), p) for c, (s, p) in sims.items()}
        s, p = sims["day_offset"]
        row["inserted"] = inserted_stream(s, inserted, p, method, settings, len(s) // 2)
        row["settings"] = {"method": method, **dataclasses.asdict(settings)}
        rows[name] = row
    monotone = [n for n, r in rows.items() if r["settings"]["method"] != "single" and r["settings"]["contrast"] and r["settings"]["contrast_window"] == 0]
    chosen = max(monotone, key=lambda n: np.mean([rows[n][c] for c in CHOSEN_ON]))
    lines = ["| matching | " + " | ".join(CONDITIONS) + " | inserted on day_offset: accepted of 10 | frames to be right again |"]
    lines.append("| --- |" + " --- |" * (len(CONDITIONS) + 2))
    for name, r in rows.items():
        mark = " **(chosen)**" if name == chosen else ""
        cells = " | ".join(f"{r[c]:.3f}" for c in CONDITIONS)
        lines.append(f"| {name}{mark} | {cells} | {r['inserted']['accepted']} | {r['inserted']['right_after']} |")
    chosen_settings = SequenceSettings(**{k: v for k, v in rows[chosen]["settings"].items() if k != "method"})
    agreements, agreement = agreement_rows(sims, foreign["day_offset"][0], d_db, chosen_settings)
    a_lines = [
        "| agreement | " + " | ".join(f"{c} AUC-PR | {c} R@99%P" for c in CHOSEN_ON) + " | six insertions: accepted of 60 | frames to be right again, each |"
    ]
    a_lines.append("| --- |" + " --- |" * (2 * len(CHOSEN_ON) + 2))
    for name, r in agreements.items():
        mark = " **(chosen)**" if name == agreement else ""
        label = "0 (plain posterior)" if name == "0" else name
        cells = " | ".join(f"{r[c]['AUC-PR']:.3f} | {r[c]['R@99%P']:.3f}" for c in CHOSEN_ON)
        a_lines.append(f"| {label}{mark} | {cells} | {r['inserted']['accepted']} | {', '.join(map(str, r['inserted']['right_after']))} |")
    body = (
        "Validation world (seed 501), generic ViT-S/16 + GeM off the shelf, whole traversals against day; R@1. "
        f"Chosen: the best mean R@1 over {' and '.join(CHOSEN_ON)} among the rows under whole-row contrast.\n\n" + "\n".join(lines) + "\n\n"
        f"The chosen filter's agreement (`eval.sequence.agreement`; one factor per step, so R@1 is the row above at every value): "
        f"chosen, the fewest of the 60 inserted frames accepted at the 99 % threshold among the values whose mean AUC-PR over {' and '.join(CHOSEN_ON)} "
        f"is within {AUC_MARGIN} of the plain posterior's.\n\n" + "\n".join(a_lines) + "\n"
    )
    write(
        "sequence_defaults",
        "Choosing the sequence defaults on the validation world",
        body,
        {"rows": rows, "chosen": chosen, "agreements": agreements, "agreement": agreement},
    )


if __name__ == "__main__":
    main()
