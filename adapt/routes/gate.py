"""The gate of ``adapt route adapt``: a new version replaces the active one only if no
condition of the route loses more than ``eval.gate_margin`` R@1.

The conditions are the adaptation's own evaluation (``data.queries`` against
``data.database``, on their ``eval.split`` blocks: frames it never trained on), those with
ground truth only. Both models see the same queries in route order, so each condition's
ΔR@1 comes with the paired interval of ``adapt.evaluation.stats.paired_effect``. The rule
is on the point estimate: an interval that spans the margin on a few dozen queries would
otherwise hold back every version, or none.
"""

from __future__ import annotations

import numpy as np

from adapt.commands import build
from adapt.config import Config
from adapt.data.traversal import Route
from adapt.evaluation.evaluate import evaluate
from adapt.evaluation.stats import paired_effect


def conditions(cfg: Config, route: Route):
    """(database, query traversals with ground truth against it), cut to ``eval.split``."""
    database, queries = build.select_traversals(route, cfg.data, cfg.eval.split)
    return database, [q for q in queries if len(q) and route.correspondence.rule(q.name, database.name) is not None]


def first_hits(model, cfg: Config, route: Route, database, queries) -> dict[str, np.ndarray]:
    """Per condition, whether each query frame with a positive is right at rank 1, in route order."""
    result = evaluate(model, route, database, queries, build.extract_options(cfg), build.search_options(cfg), build.sequence_options(cfg))
    rows = result.per_query
    rows = rows[rows["positive_ids"].map(len) > 0].sort_values(["query_traversal", "query_id"])
    hits = rows["top_correct"].map(lambda c: float(bool(c) and c[0]))
    return {name: hits[rows["query_traversal"] == name].to_numpy() for name in (q.name for q in queries)}


def judge(new: dict[str, np.ndarray], old: dict[str, np.ndarray], margin: float) -> dict:
    """The verdict: per condition R@1 before and after, ΔR@1 with its 95 % interval, and the
    conditions that lost more than ``margin``."""
    out, worse = {}, []
    for name, a in new.items():
        b = old[name]
        row = {"queries": len(a), "parent": float(b.mean()) if len(b) else None, "new": float(a.mean()) if len(a) else None}
        if len(a) >= 2:
            e = paired_effect(a[None], b[None])
            row.update(delta=e.delta, ci=list(e.ci()))
        elif len(a):
            row.update(delta=float(a.mean() - b.mean()), ci=None)
        else:
            row.update(delta=None, ci=None)
        if row["delta"] is not None and row["delta"] < -margin:
            worse.append(name)
        out[name] = row
    return {"margin": margin, "conditions": out, "worse": worse, "passed": not worse}


def run_gate(cfg: Config, route: Route, new_model, old_model) -> dict:
    database, queries = conditions(cfg, route)
    if not queries:
        return {"margin": cfg.eval.gate_margin, "conditions": {}, "worse": [], "passed": True, "why": "no condition with ground truth"}
    old = first_hits(old_model, cfg, route, database, queries)
    new = first_hits(new_model, cfg, route, database, queries)
    return {"database": database.name, **judge(new, old, cfg.eval.gate_margin)}


def describe(verdict: dict, new: str, parent: str) -> str:
    """One line: what the gate found."""
    if not verdict["conditions"]:
        return f"gate: {new} has no condition with ground truth to be judged on; it counts as no worse than {parent}"
    if verdict["passed"]:
        shown = ", ".join(f"{n} {r['delta']:+.3f}" for n, r in verdict["conditions"].items() if r["delta"] is not None)
        return f"gate: {new} loses no more than {verdict['margin']:g} R@1 on any condition against {parent} ({shown})"
    parts = []
    for name in verdict["worse"]:
        r = verdict["conditions"][name]
        ci = f" [{r['ci'][0]:+.3f}, {r['ci'][1]:+.3f}]" if r["ci"] else ""
        parts.append(f"{name} R@1 {r['parent']:.3f} -> {r['new']:.3f} ({r['delta']:+.3f}{ci})")
    return f"gate: {new} is worse than {parent} by more than {verdict['margin']:g} R@1 on {'; '.join(parts)}"
