"""``make study``'s verdicts: each of the paper's findings measured on this project's grids,
with its uncertainty, and whether it reproduces.

A finding is a list of comparisons "setting A against setting B" on one grid. For each query
traversal a comparison gives: ΔR@1 = mean over seeds of A's R@1 minus B's (seed k of A with
seed k of B), the sample std of that per-seed difference, and the two-sided p-value of a
paired sign-flip test over the queries, each query's correctness averaged over its seeds.
A comparison then reads, at ``ALPHA``:

- ``greater`` (the paper found A better): reproduced when Δ > 0 and p < ALPHA; not
  reproduced when Δ <= 0 and p < ALPHA; otherwise inconclusive;
- ``less``: the mirror image;
- ``no_gain`` (the paper found A no better than B): not reproduced when Δ > 0 and p < ALPHA,
  else reproduced.

A finding is reproduced when every one of its comparisons is, not reproduced when none is,
and inconclusive otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from adapt.evaluation.stats import sign_flip_test
from adapt.recipes.grid import Cell, Grid, cell_state
from adapt.recipes.reports.paired import per_query_r1
from adapt.recipes.reports.plots import _save, new_figure, read_train_log

ALPHA = 0.05
VERDICTS = ("reproduced", "not reproduced", "inconclusive")


@dataclass(frozen=True)
class Comparison:
    grid: str  # key of the grids dict the report is given
    a: tuple[str, ...]  # cell-id parts that pick A's cells (every seed of them)
    b: tuple[str, ...]
    expect: str  # greater | less | no_gain
    text: str  # what A and B are, for the table


@dataclass(frozen=True)
class Finding:
    text: str
    comparisons: tuple[Comparison, ...]


def cells_with(grid: Grid, parts: tuple[str, ...]) -> list[Cell]:
    """The finished cells of ``grid`` whose id has every one of ``parts`` as a ``__`` part."""
    return [c for c in grid.cells if set(parts) <= set(c.id.split("__")) and cell_state(c) == "done"]


def _seed(cell: Cell) -> int:
    return int(cell.cfg.seed)


def _r1(per_query: pd.DataFrame, cells: list[Cell], query: str) -> dict[int, pd.Series]:
    """Per seed, each query id's 0/1 outcome at rank 1."""
    out = {}
    for cell in cells:
        sel = per_query[(per_query["cell"] == cell.id) & (per_query["query"] == query)]
        out[_seed(cell)] = sel.set_index("query_id")["correct"].astype(float)
    return out


def measure(grid: Grid, a: tuple[str, ...], b: tuple[str, ...], query: str, rounds: int = 10_000) -> dict | None:
    """Δ, its std over seeds, p and the counts of ``a`` against ``b`` on ``query``; None
    when either side has no finished cell."""
    ca, cb = cells_with(grid, a), cells_with(grid, b)
    if not ca or not cb:
        return None
    pq = per_query_r1(ca + cb)
    ra, rb = _r1(pq, ca, query), _r1(pq, cb, query)
    if not all(len(s) for s in (*ra.values(), *rb.values())):
        return None
    # a side with one run (an off-the-shelf row whose seeds are identical) pairs with every seed
    pairs = [(ra[s], rb[s if s in rb else min(rb)]) for s in sorted(ra)]
    per_seed = np.array([x.mean() - y.mean() for x, y in pairs])
    mean_a = pd.concat(ra.values(), axis=1).mean(axis=1)
    mean_b = pd.concat(rb.values(), axis=1).mean(axis=1)
    both = mean_a.index.intersection(mean_b.index)
    diff = (mean_a[both] - mean_b[both]).to_numpy()
    return {
        "r1_a": float(np.mean([x.mean() for x, _ in pairs])), "r1_b": float(np.mean([y.mean() for _, y in pairs])),
        "delta": float(diff.mean()), "std": float(per_seed.std(ddof=1)) if len(per_seed) > 1 else float("nan"),
        "p": sign_flip_test(diff, rounds=rounds), "seeds": len(pairs), "queries": len(diff),
    }


def verdict(expect: str, delta: float, p: float, alpha: float = ALPHA) -> str:
    significant = p < alpha
    if expect == "no_gain":
        return "not reproduced" if significant and delta > 0 else "reproduced"
    sign = 1 if expect == "greater" else -1
    if not significant:
        return "inconclusive"
    return "reproduced" if sign * delta > 0 else "not reproduced"


def overall(verdicts: list[str]) -> str:
    if not verdicts:
        return "inconclusive"
    if all(v == "reproduced" for v in verdicts):
        return "reproduced"
    if all(v == "not reproduced" for v in verdicts):
        return "not reproduced"
    return "inconclusive"


def finding_rows(findings: list[Finding], grids: dict[str, Grid]) -> tuple[list[dict], list[str]]:
    """One row per (comparison, query traversal) and one overall verdict per finding."""
    rows, overalls = [], []
    for n, f in enumerate(findings, 1):
        verdicts = []
        for c in f.comparisons:
            grid = grids.get(c.grid)
            queries = list(dict.fromkeys(q for cell in grid.cells for q in cell.cfg.data.queries)) if grid else []
            for q in queries:
                m = measure(grid, c.a, c.b, q)
                if m is None:
                    continue
                v = verdict(c.expect, m["delta"], m["p"])
                verdicts.append(v)
                rows.append({"finding": n, "grid": c.grid, "comparison": c.text, "query": q, "expect": c.expect, **m, "verdict": v})
        overalls.append(overall(verdicts))
    return rows, overalls


def fmt_row(r: dict) -> str:
    std = "" if np.isnan(r["std"]) else f" ± {r['std']:.3f}"
    return (f"| {r['finding']} | {r['grid']} | {r['comparison']} | {r['query']} | {r['r1_a']:.3f} | {r['r1_b']:.3f} | "
            f"{r['delta']:+.3f}{std} | {r['p']:.3g} | {r['seeds']} x {r['queries']} | {r['verdict']} |")


def monitor_curves(grid: Grid, settings: dict[str, tuple[str, ...]], metric: str = "R@1") -> pd.DataFrame:
    """(setting, query, global_step, mean, std) of ``metric`` over the seeds' monitor.jsonl."""
    rows = []
    for label, parts in settings.items():
        for cell in cells_with(grid, parts):
            path = cell.run_dir / "monitor.jsonl"
            if not path.is_file():
                continue
            log = read_train_log(path, key="global_step")
            for col in (c for c in log.columns if c.startswith(f"{metric}/")):
                for step, value in zip(log["global_step"], log[col]):
                    rows.append((label, col.split("/")[-1], int(step), float(value), _seed(cell)))
    df = pd.DataFrame(rows, columns=["setting", "query", "global_step", "value", "seed"])
    if df.empty:
        return df
    return df.groupby(["setting", "query", "global_step"])["value"].agg(["mean", "std"]).reset_index()


def plot_curves(curves: pd.DataFrame, out_path, title: str, ylabel: str = "R@1 (mean over seeds)"):
    """One panel per query traversal, one line (with a ±std band) per setting."""
    if curves.empty:
        return None
    queries = list(dict.fromkeys(curves["query"]))
    fig = new_figure(figsize=(5 * len(queries), 3.8))
    for i, q in enumerate(queries):
        ax = fig.add_subplot(1, len(queries), i + 1)
        for j, (setting, g) in enumerate(curves[curves["query"] == q].groupby("setting", sort=False)):
            ax.plot(g["global_step"], g["mean"], marker="o", markersize=3, color=f"C{j}", label=setting)
            if g["std"].notna().any():
                ax.fill_between(g["global_step"], g["mean"] - g["std"].fillna(0), g["mean"] + g["std"].fillna(0), color=f"C{j}", alpha=0.15)
        ax.set(xlabel="optimiser step", ylabel=ylabel, title=f"{title}: {q}", ylim=(0, 1.02))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, out_path)


def plot_losses(grid: Grid, settings: dict[str, tuple[str, ...]], out_path, title: str, window: int = 16):
    """Every setting's total loss against the step (seed 0, running mean over ``window`` steps)."""
    fig = new_figure(figsize=(6, 3.8))
    ax = fig.add_subplot()
    drawn = False
    for j, (label, parts) in enumerate(settings.items()):
        cells = [c for c in cells_with(grid, parts) if (c.run_dir / "train_log.jsonl").is_file()]
        if not cells:
            continue
        log = read_train_log(cells[0].run_dir / "train_log.jsonl")
        loss = log["loss"].astype(float)
        ax.plot(log["global_step"], loss / loss.iloc[:window].mean(), color=f"C{j}", alpha=0.25, linewidth=0.8)
        smooth = loss.rolling(window, min_periods=1).mean()
        ax.plot(log["global_step"], smooth / loss.iloc[:window].mean(), color=f"C{j}", label=label)
        drawn = True
    if not drawn:
        return None
    ax.set(xlabel="optimiser step", ylabel="loss / mean of its first steps", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, out_path)
