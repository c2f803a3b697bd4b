"""What benchmarks/incremental.py measured, judged and written out: per-query outcomes in,
intervals, verdicts on the issue's targets, the choice of the continuation defaults, and the
markdown of reports/bench/incremental.md. No training here (tests feed it a made-up result).

A result (the .json beside the report) holds, per step of the stream, per arm (incremental,
full), the version's optimiser steps and epochs, the gate's verdict per seed, and per
condition the per-query rank-1 outcomes, (seeds, queries) lists of 0/1 in route order.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from adapt.evaluation.stats import Effect, paired_effect

ARMS = ("incremental", "full")
CLOSE = 0.02  # the issue: incremental within 0.02 R@1 of a full re-adaptation
STEP_SHARE = 1 / 3  # ... at 1/3 of its optimiser steps or fewer
RULE = (
    "a candidate is eligible at 1/3 of the full re-adaptation's steps or fewer; the schema's values stay unless they are "
    "not eligible, or an eligible candidate beats them with its whole 95 % interval above 0 (on a few dozen queries a "
    "point difference is mostly noise); then the eligible candidate of the best R@1 (fewer steps, then closeness to the "
    "schema's values break ties)."
)


def chance_of(metrics: Path) -> dict[str, list[float]]:
    """Per query traversal of a version's metrics.json: R@1 at chance on its test blocks,
    [mean, upper end of the 95 % range] (``adapt.evaluation.stats.chance_band``)."""
    queries = json.loads(metrics.read_text())["queries"]
    return {c: [q["chance"]["R@1"], q["chance"]["R@1 band"]] for c, q in queries.items() if "chance" in q}


def chance_row(result: dict) -> dict[str, list[float]]:
    """R@1 at chance per condition over every step and arm of ``result`` (the test blocks and
    their ground truth do not change along the stream); {} where the result has none (runs
    before it was recorded)."""
    out = {}
    for step in result["steps"]:
        for arm in step["arms"].values():
            out.update(arm.get("chance") or {})
    return out


def first_hits(per_query: Path) -> dict[str, list[float]]:
    """Per query traversal, whether each query frame with a positive is right at rank 1, in
    route order: what the gate computes (adapt.routes.gate.first_hits), read from the
    version's per_query.jsonl (its model.pt's evaluation on the test blocks)."""
    rows = pd.read_json(per_query, lines=True)
    rows = rows[rows["positive_ids"].map(len) > 0].sort_values(["query_traversal", "query_id"])
    hits = rows["top_correct"].map(lambda c: float(bool(c) and c[0]))
    return {str(name): hits[rows["query_traversal"] == name].tolist() for name in dict.fromkeys(rows["query_traversal"])}


def _matrix(hits) -> np.ndarray:
    return np.atleast_2d(np.asarray(hits, np.float64))


class Point:
    """An effect on fewer than two queries: its value, no interval."""

    def __init__(self, a: np.ndarray, b: np.ndarray):
        self.r1_a, self.r1_b = float(a.mean()) if a.size else float("nan"), float(b.mean()) if b.size else float("nan")
        self.delta, self.queries, self.effective_queries = self.r1_a - self.r1_b, a.shape[1], float(a.shape[1])

    def ci(self, level: float = 0.95) -> tuple[float, float]:
        return float("nan"), float("nan")


def delta(a, b) -> Effect | Point:
    a, b = _matrix(a), _matrix(b)
    return paired_effect(a, b) if a.shape[1] >= 2 else Point(a, b)


def r1_effect(hits) -> Effect | Point:
    """R@1 with its 95 % interval over the queries (route-correlated): the paired effect of
    the outcomes against all-wrong ones, so the interval is paired_effect's, seeds and the
    correlation of neighbouring queries included."""
    a = _matrix(hits)
    return delta(a, np.zeros((1, a.shape[1])))


def at_least(e: Effect, bound: float) -> str:
    """met: the whole 95 % interval of Δ lies at or above ``bound``; not met: all of it below;
    inconclusive: it spans the bound."""
    lo, hi = e.ci()
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "inconclusive"
    if lo >= bound:
        return "met"
    return "not met" if hi < bound else "inconclusive"


def combine(verdicts) -> str:
    v = list(verdicts)
    if not v:
        return "inconclusive"
    if "not met" in v:
        return "not met"
    return "met" if all(x == "met" for x in v) else "inconclusive"


def conditions_at(step: dict) -> list[str]:
    """The cross-condition query traversals of a step (not a single drive's self-check)."""
    return [c for c in step["arms"]["incremental"]["hits"] if "." not in c]


def analyse(result: dict) -> dict:
    """Per step: each arm's R@1 per condition, ΔR@1 incremental - full, the step ratio, each
    earlier condition's change from the previous step; then the targets."""
    margin = result["settings"]["gate_margin"]
    steps, close_v, share_v, forget_v = [], [], [], []
    previous = None
    for step in result["steps"]:
        arms = step["arms"]
        inc, full = arms["incremental"], arms["full"]
        conds = conditions_at(step)
        row = {"drives": step["drives"], "new": step["new"], "shared": step.get("shared", False), "r1": {}, "delta": {}, "forgetting": {}}
        for arm in ARMS:
            row["r1"][arm] = {c: r1_effect(arms[arm]["hits"][c]) for c in arms[arm]["hits"]}
        row["steps"] = {arm: arms[arm]["steps"] for arm in ARMS}
        row["steps_total"] = {arm: arms[arm]["steps_total"] for arm in ARMS}
        row["share"] = inc["steps"] / full["steps"] if full["steps"] else None
        if not row["shared"]:
            for c in conds:
                e = delta(inc["hits"][c], full["hits"][c])
                row["delta"][c] = (e, at_least(e, -CLOSE))
                close_v.append(row["delta"][c][1])
            share_v.append("met" if row["share"] is not None and row["share"] <= STEP_SHARE + 1e-9 else "not met")
        if previous is not None:
            for arm in ARMS:
                before = previous["arms"][arm]["hits"]
                row["forgetting"][arm] = {}
                for c in conditions_at(previous):
                    e = delta(arms[arm]["hits"][c], before[c])
                    row["forgetting"][arm][c] = (e, at_least(e, -margin))
                    if arm == "incremental":
                        forget_v.append(row["forgetting"][arm][c][1])
        steps.append(row)
        previous = step
    close = combine(close_v)
    share = combine(share_v)
    targets = {
        "close": {"verdict": close, "what": f"incremental within {CLOSE:g} R@1 of the full re-adaptation on every condition"},
        "steps": {"verdict": share, "what": "incremental at 1/3 of the full re-adaptation's steps or fewer"},
        "forgetting": {"verdict": combine(forget_v), "what": f"no earlier condition loses more than the gate's margin ({margin:g} R@1)"},
    }
    targets["close_and_steps"] = {"verdict": combine([close, share]), "what": "the first target (both parts)"}
    return {"steps": steps, "targets": targets}


def _ci(e: Effect, signed: bool = False) -> str:
    """Δ [95 % interval]; an R@1 (unsigned) has its interval clipped to [0, 1]."""
    lo, hi = e.ci()
    f = "{:+.3f}" if signed else "{:.3f}"
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return f"{f.format(e.delta)} (n = {e.queries})"
    if not signed:
        lo, hi = max(0.0, lo), min(1.0, hi)
    return f"{f.format(e.delta)} [{f.format(lo)}, {f.format(hi)}]"


def _gate_text(arm: dict) -> str:
    out = []
    for v in arm.get("gates", []):
        if not v or not v.get("conditions"):
            out.append("no condition")
        elif v["passed"]:
            out.append("passed")
        else:
            worse = "; ".join(f"{c} {v['conditions'][c]['delta']:+.3f}" for c in v["worse"])
            out.append(f"held back ({worse})")
    return ", ".join(out) or "-"


def choose(candidates: list[dict], default: dict) -> dict:
    """The continuation defaults from the validation world's first increment. A candidate is
    ``{"replay_fraction", "continue_fraction", "steps", "full_steps", "hits"}`` (day_offset's
    per-query outcomes, as the full re-adaptation's ``default["full_hits"]``). Eligible: at most
    STEP_SHARE of the full re-adaptation's steps. The schema's values stay unless they are not
    eligible, or an eligible candidate beats them with its whole 95 % interval above 0 (on a few
    dozen queries a point difference is mostly noise); then the eligible candidate of the best
    R@1 (fewer steps, then closeness to the schema's values break ties)."""
    rows = []
    key = (default["replay_fraction"], default["continue_fraction"])
    base = next((c for c in candidates if (c["replay_fraction"], c["continue_fraction"]) == key), None)
    for c in candidates:
        r = {k: c[k] for k in ("replay_fraction", "continue_fraction", "epochs", "steps", "full_steps", "same_run_as", "replayed_frames", "error") if k in c}
        if c.get("error"):  # it could not run: never chosen
            rows.append({**r, "share": None, "eligible": False, "r1": None, "vs_full": None, "vs_default": None})
            continue
        r["share"] = c["steps"] / c["full_steps"]
        r["eligible"] = r["share"] <= STEP_SHARE + 1e-9
        r["r1"] = float(np.mean(c["hits"]))
        r["vs_full"] = delta(c["hits"], default["full_hits"])
        ok = base is not None and not base.get("error")
        r["vs_default"] = delta(c["hits"], base["hits"]) if ok and c is not base else None
        rows.append(r)
    eligible = [r for r in rows if r["eligible"]]

    def far(r):
        return abs(r["replay_fraction"] - key[0]) + abs(r["continue_fraction"] - key[1])

    best = min(eligible, key=lambda r: (-r["r1"], r["steps"], far(r))) if eligible else None
    current = next((r for r in rows if (r["replay_fraction"], r["continue_fraction"]) == key), None)
    ran = [r for r in rows if r["r1"] is not None]
    if not ran:
        raise ValueError("no candidate ran")
    if best is None:
        chosen = min(ran, key=lambda r: (r["share"], -r["r1"], far(r)))
        why = "no candidate reached 1/3 of the full re-adaptation's steps; the one with the smallest share"
    elif current is not None and current["eligible"]:
        beats = best is not current and best["vs_default"] is not None and best["vs_default"].ci()[0] > 0
        chosen = best if beats else current
        why = (
            "it beats the schema's values with its whole 95 % interval above 0"
            if beats
            else "the schema's values meet the step share and no eligible candidate beats them beyond their interval"
        )
    else:
        chosen = best
        why = (
            "the schema's values could not run"
            if current is not None and current.get("error")
            else "the schema's values exceed 1/3 of the full re-adaptation's steps; the eligible candidate of the best R@1"
        )
    return {"rows": rows, "chosen": {"replay_fraction": chosen["replay_fraction"], "continue_fraction": chosen["continue_fraction"]}, "why": why}


def _cond_cells(effects: dict, conds: list[str]) -> list[str]:
    return [_ci(effects[c]) if c in effects else "" for c in conds]


def render(result: dict, analysis: dict, choice: dict | None) -> str:
    """The body of reports/bench/incremental.md."""
    s = result["settings"]
    stream = result["stream"]
    conds = stream[1:]
    seeds = result["seeds"]
    one_seed = len(seeds) == 1
    lines = [
        f"Command: `{result['command']}`; wall time {result['wall_s'] / 60:.1f} min ({result['wall_s_report'] / 60:.1f} of them on the reported stream).",
        "",
        f"The procedural world of seed {result['world_seed']} (the demo's target world), {result['frames']} frames a traversal "
        f"rendered at {result['render_size']} px; the stream {' -> '.join(stream)}, each drive its traversal's frames folder "
        "ingested into the route (`adapt route ingest`), then `adapt route adapt --promote` in two route folders: "
        "**incremental** (the default: from the active version's state, the new drive plus a replay sample of the earlier ones, "
        "a shorter schedule) and **full** (`--from-start`: every drive so far from the start weights). The first step, day "
        "alone, is one adaptation shared by both (its route folder copied).",
        "",
        f"Schedule: `{s['config']}` ({s['epochs']} epochs, {s.get('image_size', 112)} px, ViT-S/16 from `{s['weights']}`) with "
        f"`train.steps_per_epoch={s['steps_per_epoch']}`"
        + (
            " (an epoch is one pass of the train blocks, as a route's default schedule, so a re-adaptation on more drives takes more steps)"
            if not s["steps_per_epoch"]
            else " (a cap of the steps an epoch)"
        )
        + "; the short train block keeps the 2-core budget, the long test block gives the intervals their queries"
        + f"; incremental: `train.replay_fraction={s['replay_fraction']:g}`, `train.continue_fraction={s['continue_fraction']:g}` "
        f"({s['continue_epochs']} of {s['epochs']} epochs; {s['defaults_note']}). "
        f"Training seed{'s' if not one_seed else ''} {', '.join(map(str, seeds))}.",
        "",
        "R@1: each other traversal against day, single frames, on the test blocks (what the gate judges), "
        f"with its 95 % interval over the queries, clipped to [0, 1] ({'one training seed: the spread between seeds is not in it' if one_seed else f'{len(seeds)} training seeds a side, their spread included'}; "
        "route-correlated, `adapt.evaluation.stats.paired_effect`). At step 1 there is no second drive: day's own "
        "odd frames against its even ones (a self-check). Steps: the optimiser steps of that version's own run "
        "(version.json `steps`), cumulative in brackets (`steps_total`).",
        "",
        "| step | drives | arm | " + " | ".join(conds) + " | steps (cumulative) | wall s | gate (incremental: against the previous step) |",
        "| --- | --- | --- | " + " | ".join("---" for _ in conds) + " | --- | --- | --- |",
    ]
    chance = chance_row(result)
    if chance:
        cells = [f"{chance[c][0]:.3f} (up to {chance[c][1]:.3f})" if c in chance else "" for c in conds]
        lines.append("| | | R@1 at chance (random retrieval: mean, upper end of its 95 % range) | " + " | ".join(cells) + " | | | |")
    for i, (step, row) in enumerate(zip(result["steps"], analysis["steps"]), 1):
        for arm in ARMS:
            if row["shared"] and arm == "full":
                continue
            a = step["arms"][arm]
            effects = row["r1"][arm]
            cells = _cond_cells(effects, conds)
            if row["shared"]:
                self_check = next(iter(effects.values()), None)
                cells[0] = f"self-check {_ci(self_check)}" if self_check is not None else ""
            label = "both (shared)" if row["shared"] else arm
            wall = f"{np.mean(a['wall_s']):.0f}"
            lines.append(
                f"| {i} | {', '.join(step['drives'])} | {label} | " + " | ".join(cells) + f" | {a['steps']} ({a['steps_total']}) | {wall} | {_gate_text(a)} |"
            )
    at_chance = [
        c
        for c in conds
        if c in chance and all(e.r1_a <= chance[c][1] for row in analysis["steps"] for arm in ARMS for d, e in row["r1"][arm].items() if d == c)
    ]
    if at_chance:
        lines += [
            "",
            f"On {', '.join(at_chance)}, every version's R@1 lies within the range of chance: no arm has learned anything "
            "measurable there, so the differences and the forgetting below say nothing of adaptation on "
            f"{'it' if len(at_chance) == 1 else 'them'}.",
        ]
    lines += [
        "",
        f"ΔR@1 incremental - full per condition, 95 % interval; target: at least -{CLOSE:g} (met: the whole interval at or "
        "above it; not met: all of it below; inconclusive: it spans it), at "
        f"1/3 of the full re-adaptation's steps or fewer:",
        "",
        "| step | new drive | " + " | ".join(conds) + " | steps incremental / full | share |",
        "| --- | --- | " + " | ".join("---" for _ in conds) + " | --- | --- |",
    ]
    for i, row in enumerate(analysis["steps"], 1):
        if row["shared"]:
            continue
        cells = [f"{_ci(row['delta'][c][0], True)} {row['delta'][c][1]}" if c in row["delta"] else "" for c in conds]
        share_ok = "met" if row["share"] <= STEP_SHARE + 1e-9 else "not met"
        lines.append(
            f"| {i} | {row['new']} | " + " | ".join(cells) + f" | {row['steps']['incremental']} / {row['steps']['full']} | {row['share']:.2f} {share_ok} |"
        )
    lines += [
        "",
        f"Forgetting: each earlier condition's ΔR@1 from the previous step to this one, 95 % interval; target for the "
        f"incremental arm: at least -{s['gate_margin']:g} (the gate's margin, `eval.gate_margin`), judged as above; the full "
        "arm beside it for scale (a new model each step, not a continuation):",
        "",
        "| step | new drive | condition | incremental before -> after | Δ incremental | full before -> after | Δ full |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for i, row in enumerate(analysis["steps"], 1):
        for c in row["forgetting"].get("incremental", {}):
            ei, vi = row["forgetting"]["incremental"][c]
            ef, _ = row["forgetting"]["full"][c]
            lines.append(
                f"| {i} | {row['new']} | {c} | {ei.r1_b:.3f} -> {ei.r1_a:.3f} | {_ci(ei, True)} {vi} | {ef.r1_b:.3f} -> {ef.r1_a:.3f} | {_ci(ef, True)} |"
            )
    lines += ["", "Targets:", ""]
    for t in ("close", "steps", "forgetting"):
        lines.append(f"- {analysis['targets'][t]['what']}: **{analysis['targets'][t]['verdict']}**")
    gates = [(i, _gate_text(step["arms"]["incremental"])) for i, step in enumerate(result["steps"], 1) if not step.get("shared")]
    lines.append("- the gate on the incremental versions (point estimates, as `route adapt` decides): " + "; ".join(f"step {i} {g}" for i, g in gates))
    for note in result.get("notes", []):
        lines += ["", note]
    lines += ["", "## Continuation defaults, chosen on the validation world", ""]
    if choice is None:
        lines.append("Not chosen in this run or an earlier one (`--choose` does it).")
    else:
        lines += _choice_lines(choice)
    return "\n".join(lines) + "\n"


def _choice_lines(choice: dict) -> list[str]:
    c = choice["chosen"]
    lines = [
        f"By `{choice['command']}` on {choice['date']}: the procedural world of seed {choice['world_seed']} (the study's validation "
        f"world; never the reported one), {choice['frames']} frames a traversal, day adapted from the start (v001), then day_offset "
        f"added (its first increment) under each candidate, against a full re-adaptation ({choice['full_steps']} steps). "
        f"Candidates: replay_fraction x continue_fraction; at {choice['epochs']} epochs, candidates that replay the same frames "
        "for the same epochs are one run (a short train block is replayed in runs of at least 12 frames). Rule: " + choice["rule"],
        "",
        "| replay_fraction | continue_fraction | day frames replayed | epochs | steps (share of full) | day_offset R@1 | Δ against full | Δ against the schema's values |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in choice["rows"]:
        if r.get("error"):
            lines.append(
                f"| {r['replay_fraction']:g} | {r['continue_fraction']:g} | {r.get('replayed_frames', '-')} | {r['epochs']} | could not run: {r['error']} | | | |"
            )
            continue
        same = f" (the run of {r['same_run_as']})" if r.get("same_run_as") else ""
        vs_d = _ci(r["vs_default"], True) if r.get("vs_default") is not None else "-"
        mark = " **chosen**" if (r["replay_fraction"], r["continue_fraction"]) == (c["replay_fraction"], c["continue_fraction"]) else ""
        lines.append(
            f"| {r['replay_fraction']:g}{mark} | {r['continue_fraction']:g}{same} | {r.get('replayed_frames', '-')} | {r['epochs']} | {r['steps']} ({r['share']:.2f}"
            f"{'' if r['eligible'] else ', over 1/3'}) | {r['r1']:.3f} | {_ci(r['vs_full'], True)} | {vs_d} |"
        )
    lines += [
        "",
        f"Full re-adaptation: day_offset R@1 {choice['full_r1']:.3f}. Chosen: `train.replay_fraction={c['replay_fraction']:g}`, "
        f"`train.continue_fraction={c['continue_fraction']:g}`: {choice['why']}"
        + (
            f" (the schema says {choice['schema']['replay_fraction']:g} / {choice['schema']['continue_fraction']:g})."
            if choice["differs"]
            else " (the schema's values)."
        ),
    ]
    return lines


def serialisable_choice(choice: dict) -> dict:
    """``choose``'s output with its Effects as numbers (for the .json and a later report)."""
    rows = []
    for r in choice["rows"]:
        out = {k: v for k, v in r.items() if k not in ("vs_full", "vs_default")}
        for k in ("vs_full", "vs_default"):
            e = r.get(k)
            out[k] = None if e is None else {"delta": e.delta, "ci": list(e.ci()), "effective_queries": e.effective_queries}
        rows.append(out)
    return {**choice, "rows": rows}


class _Stored:
    """A stored effect read back: what render needs of an Effect."""

    def __init__(self, d: dict):
        self.delta, self._ci = d["delta"], tuple(d["ci"])

    def ci(self):
        return self._ci


def stored_choice(choice: dict) -> dict:
    """A choice read back from the .json, for a report run without --choose."""
    rows = [{**r, **{k: None if r.get(k) is None else _Stored(r[k]) for k in ("vs_full", "vs_default")}} for r in choice["rows"]]
    return {**choice, "rows": rows}


def numbers(analysis: dict) -> dict:
    """The analysis as plain numbers for the .json."""

    def eff(e):
        ci = [float(x) if np.isfinite(x) else None for x in e.ci()]
        return {"delta": e.delta, "ci": ci, "r1_a": e.r1_a, "r1_b": e.r1_b, "queries": e.queries, "effective_queries": e.effective_queries}

    out = []
    for row in analysis["steps"]:
        out.append(
            {
                "drives": row["drives"],
                "new": row["new"],
                "steps": row["steps"],
                "steps_total": row["steps_total"],
                "share": row["share"],
                "r1": {arm: {c: eff(e) for c, e in row["r1"][arm].items()} for arm in ARMS},
                "delta": {c: {**eff(e), "verdict": v} for c, (e, v) in row["delta"].items()},
                "forgetting": {arm: {c: {**eff(e), "verdict": v} for c, (e, v) in d.items()} for arm, d in row["forgetting"].items()},
            }
        )
    return {"steps": out, "targets": analysis["targets"]}
