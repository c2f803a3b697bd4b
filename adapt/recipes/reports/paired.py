"""Every row of a paper table against the table's baseline row, query by query.

For one column group (a dataset and query traversal), each query's R@1 outcome is averaged
over the row's runs (its seeds) and over the baseline's; the mean of the differences is the
row's ΔR@1, and a paired sign-flip test over the queries (``adapt.evaluation.stats``) gives its
p-value. Pairing by query removes the variance that two models share on easy and hard places,
which the seeds' mean ± std does not.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from adapt.evaluation.stats import sign_flip_test
from adapt.recipes.grid import Cell, TableSpec, cell_state

if TYPE_CHECKING:
    from adapt.recipes.reports.paper_tables import Layout


def per_query_r1(cells: list[Cell]) -> pd.DataFrame:
    """(cell, query, query_id, correct) of every finished cell's per-query results at rank 1."""
    rows = []
    for cell in cells:
        path = cell.run_dir / "per_query.jsonl"
        if cell_state(cell) != "done" or not path.is_file():
            continue
        for line in path.read_text().splitlines():
            if line:
                r = json.loads(line)
                rows.append((cell.id, r["query_traversal"], int(r["query_id"]), bool(r["top_correct"][:1] == [True])))
    return pd.DataFrame(rows, columns=["cell", "query", "query_id", "correct"])


def _outcomes(per_query: pd.DataFrame, cells: pd.DataFrame, query: str) -> pd.Series:
    """Per query id, the share of these cells' runs that got it right at rank 1."""
    sel = per_query[per_query["cell"].isin(cells["cell"]) & (per_query["query"] == query)]
    return sel.groupby("query_id")["correct"].mean()


def paired_columns(lay: Layout, spec: TableSpec, per_query: pd.DataFrame, rounds: int = 10_000) -> list[list[str]]:
    """Per table row, one ``+0.053 (p 0.021)`` text per column group; ``baseline`` on the
    baseline row and ``-`` where either side has no finished run."""
    names = list(lay.row_names)
    labels = [dict(zip(names, r.split("\x1f"))) for r in lay.rows]
    candidates = [j for j, lab in enumerate(labels) if all(lab.get(k) == v for k, v in spec.baseline)]
    # labels on which the baseline's rows differ (the dataset in Table II, the query where it is
    # a row label) pick the baseline row of each row's own dataset and query
    vary = [n for n in names if len({labels[j][n] for j in candidates}) > 1]

    def baseline_of(i: int) -> int | None:
        hits = [j for j in candidates if all(labels[j][n] == labels[i][n] for n in vary)]
        return hits[0] if len(hits) == 1 else None

    done = lay.frame[lay.frame["status"] == "done"]
    out = []
    for i in range(len(lay.rows)):
        base, texts = baseline_of(i), []
        for g in range(len(lay.keys)):
            if base == i:
                texts.append("baseline")
                continue
            mine = lay.select(done, i, g)
            theirs = lay.select(done, base, g) if base is not None else mine.iloc[:0]
            query = lay.keys[g][1] or (mine["query"].iloc[0] if len(mine) else None)
            a, b = (_outcomes(per_query, c, query) for c in (mine, theirs))
            common = a.index.intersection(b.index)
            if not len(common):
                texts.append("-")
                continue
            diff = (a[common] - b[common]).to_numpy(np.float64)
            texts.append(f"{diff.mean():+.3f} (p {sign_flip_test(diff, rounds):.3g})")
        out.append(texts)
    return out
