"""``make study``'s verdicts: each of the paper's findings measured on this project's grids,
with its uncertainty, and whether it reproduces.

A finding is a list of comparisons "setting A against setting B" on one grid. For each query
traversal a comparison gives ΔR@1 = R@1(A) - R@1(B) (means over seeds and queries), its 95 %
interval and one-sided p-values from ``adapt.evaluation.stats.paired_effect``, whose null
holds the training seeds' spread and the correlation of neighbouring queries.

The rules, fixed before any run (``ALPHA``, ``MARGIN``):

- a comparison whose two sides both score within the chance band of their queries (the upper
  end of random retrieval's 95 % range) is ``at chance`` and counts for no finding;
- every other comparison has a claim test and a counter test, one-sided at ALPHA / 2 (a bound
  outside the 95 % interval), each family Holm-adjusted over every counted comparison of the
  report:

  | the paper found | claim (reproduced when rejected)   | counter (not reproduced when rejected) |
  | --------------- | ---------------------------------- | -------------------------------------- |
  | greater         | H0: Δ <= 0                          | H0: Δ >= +MARGIN (the gain is smaller than a gain) |
  | less            | H0: Δ >= 0                          | H0: Δ <= -MARGIN                      |
  | no_gain         | H0: Δ >= +MARGIN (non-superiority)  | H0: Δ <= +MARGIN (a gain of more than the margin) |

  and a comparison where neither is rejected is inconclusive;
- a finding is reproduced when every counted comparison is, not reproduced when none is and at
  least one is not reproduced, at chance when none is counted, and inconclusive otherwise.

Comparisons marked ``counted=False`` (extra rows, such as the off-the-shelf baseline the
paper's Table II does not use) are measured and shown with their interval but take no part in
the Holm families or the verdicts.
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from adapt.commands.grid import Cell, Grid, cell_state
from adapt.evaluation.stats import chance_band, chance_recall, holm
from adapt.reports.paired import effect_of, per_query_r1
from adapt.utils.io import read_json_object_or_empty

# two-sided level: each one-sided test is at ALPHA / 2, where a 95 % interval ends
ALPHA = 0.05
# δ, the smallest R@1 difference the paper itself calls a gain: joint DoRA + SALAD is "best on
# all three adapted datasets" in its Table I, St Lucia included, where it leads in-context GeM
# by 0.301 - 0.287 = +0.014 R@1
MARGIN = 0.014
VERDICTS = ("reproduced", "not reproduced", "inconclusive", "at chance")


@dataclass(frozen=True)
class Comparison:
    grid: str  # key of the grids dict the report is given
    a: tuple[str, ...]  # cell-id parts that pick A's cells (every seed of them)
    b: tuple[str, ...]
    expect: str  # greater | less | no_gain
    text: str  # what A and B are, for the table
    # which network of each run: None is the one its metrics name (eval.network), else
    # student or teacher where the run evaluated both
    network: str | None = None
    counted: bool = True  # False: an extra row, outside the verdicts and the Holm families


@dataclass(frozen=True)
class Finding:
    text: str
    comparisons: tuple[Comparison, ...]


def cells_with(grid: Grid, parts: tuple[str, ...]) -> list[Cell]:
    """The finished cells of ``grid`` whose id has every one of ``parts`` as a ``__`` part."""
    return [c for c in grid.cells if set(parts) <= set(c.id.split("__")) and cell_state(c) == "done"]


def _chance(cells: list[Cell], per_query: pd.DataFrame, query: str) -> tuple[float, float]:
    """(chance R@1, upper end of its band) of ``query``: as the runs' metrics recorded it, else
    from their per-query positives and the database size."""
    metrics = read_json_object_or_empty(cells[0].run_dir / "metrics.json").get("queries", {}).get(query, {})
    if "R@1 band" in metrics.get("chance", {}):
        return metrics["chance"]["R@1"], metrics["chance"]["R@1 band"]
    rows = per_query[(per_query["cell"] == cells[0].id) & (per_query["query"] == query) & (per_query["positives"] > 0)]
    return chance_band(chance_recall(rows["positives"].tolist(), int(metrics.get("database_size", 0)) or 1, 1))


def _budget(cells: list[Cell]) -> dict:
    m = read_json_object_or_empty(cells[0].run_dir / "metrics.json")
    return {"retrieval": m.get("retrieval_steps", 0), "distill": m.get("distill_steps", 0), "network": m.get("network", "")}


def measure(grid: Grid, a: tuple[str, ...], b: tuple[str, ...], query: str, network: str | None = None) -> dict | None:
    """The paired effect of ``a`` against ``b`` on ``query`` with the chance band of its
    queries and both sides' step budgets; None when either side has no finished cell (or
    none that evaluated ``network``)."""
    ca, cb = cells_with(grid, a), cells_with(grid, b)
    if not ca or not cb:
        return None
    per_query = per_query_r1(ca + cb, network)
    ids_a = [c.id for c in ca if c.id in set(per_query["cell"])]
    ids_b = [c.id for c in cb if c.id in set(per_query["cell"])]
    e = effect_of(per_query, ids_a, ids_b, query) if ids_a and ids_b else None
    if e is None:
        return None
    chance, band = _chance(ca, per_query, query)
    budget_a, budget_b = _budget(ca), _budget(cb)
    return {
        "effect": e,
        "r1_a": e.r1_a,
        "r1_b": e.r1_b,
        "delta": e.delta,
        "ci": e.ci(),
        "mde": e.mde(ALPHA / 2),
        "chance": chance,
        "band": band,
        "at_chance": e.r1_a <= band and e.r1_b <= band,
        "seeds": (e.seeds_a, e.seeds_b),
        "queries": e.queries,
        "effective": e.effective_queries,
        "block": e.block,
        "steps": (budget_a["retrieval"], budget_b["retrieval"]),
        "distill_steps": (budget_a["distill"], budget_b["distill"]),
        "networks": (network or budget_a["network"], network or budget_b["network"]),
    }


def claim_and_counter(expect: str, e, margin: float = MARGIN) -> tuple[float, float]:
    """(claim p, counter p) of a comparison (the module docstring's table)."""
    if expect == "greater":
        return e.p_above(0.0), e.p_below(margin)
    if expect == "less":
        return e.p_below(0.0), e.p_above(-margin)
    if expect == "no_gain":
        return e.p_below(margin), e.p_above(margin)
    raise ValueError(f"unknown expectation {expect!r}; valid: greater, less, no_gain")


def verdict(claim_adjusted: float, counter_adjusted: float, alpha: float = ALPHA) -> str:
    if claim_adjusted < alpha / 2:
        return "reproduced"
    if counter_adjusted < alpha / 2:
        return "not reproduced"
    return "inconclusive"


def overall(verdicts: list[str]) -> str:
    """A finding's verdict from its counted comparisons' (``at chance`` ones left out)."""
    counted = [v for v in verdicts if v != "at chance"]
    if not counted:
        return "at chance" if verdicts else "inconclusive"
    if all(v == "reproduced" for v in counted):
        return "reproduced"
    if "not reproduced" in counted and "reproduced" not in counted:
        return "not reproduced"
    return "inconclusive"


def finding_rows(findings: list[Finding], grids: dict[str, Grid]) -> tuple[list[dict], list[str]]:
    """One row per (comparison, query traversal), verdicts under the Holm-adjusted families,
    and one overall verdict per finding."""
    rows = []
    for n, f in enumerate(findings, 1):
        for c in f.comparisons:
            grid = grids.get(c.grid)
            queries = list(dict.fromkeys(q for cell in grid.cells for q in cell.cfg.data.queries)) if grid else []
            for q in queries:
                m = measure(grid, c.a, c.b, q, c.network)
                if m is None:
                    continue
                claim, counter = claim_and_counter(c.expect, m["effect"])
                rows.append(
                    {
                        "finding": n,
                        "grid": c.grid,
                        "comparison": c.text,
                        "query": q,
                        "expect": c.expect,
                        "counted": c.counted and not m["at_chance"],
                        "extra": not c.counted,
                        **m,
                        "p": claim,
                        "p_counter": counter,
                    }
                )
    counted = [r for r in rows if r["counted"]]
    for r, claim, counter in zip(counted, holm([r["p"] for r in counted]), holm([r["p_counter"] for r in counted])):
        r["p_holm"], r["p_counter_holm"] = claim, counter
        r["verdict"] = verdict(claim, counter)
    for r in rows:
        if not r["counted"]:
            r["p_holm"] = r["p_counter_holm"] = float("nan")
            r["verdict"] = "at chance" if r["at_chance"] else "extra row"
    overalls = [overall([r["verdict"] for r in rows if r["finding"] == n and not r["extra"]]) for n in range(1, len(findings) + 1)]
    return rows, overalls


def fmt_p(p: float) -> str:
    return "-" if p != p else f"{p:.2g}" if p >= 0.001 else "<0.001"


def fmt_row(r: dict) -> str:
    lo, hi = r["ci"]
    steps = "/".join(str(s) for s in r["steps"])
    nets = r["networks"][0] if r["networks"][0] == r["networks"][1] else "/".join(r["networks"])
    return (
        f"| {r['finding']} | {r['grid']} | {r['comparison']} | {nets} | {r['query']} | {r['r1_a']:.3f} | {r['r1_b']:.3f} | "
        f"{r['chance']:.3f} ({r['band']:.3f}) | {r['delta']:+.3f} [{lo:+.3f}, {hi:+.3f}] | {fmt_p(r['p'])} | {fmt_p(r['p_holm'])} | "
        f"{r['mde']:.3f} | {r['expect']} | {steps} | {r['seeds'][0]}+{r['seeds'][1]} x {r['queries']} ({r['effective']:.0f}) | {r['verdict']} |"
    )
