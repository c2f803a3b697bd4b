"""Every row of a paper table against the table's baseline row, query by query.

For one column group (a dataset and query traversal), each row's runs (its seeds) and the
baseline's give one rank-1 outcome per query; ``adapt.evaluation.stats.paired_effect`` turns
the two (runs x queries) matrices into ΔR@1 and a 95 % interval whose null holds the seeds'
spread and the correlation of neighbouring queries. Pairing by query removes the variance
that two models share on easy and hard places, which the seeds' mean ± std does not.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from adapt.commands.eval import per_query_file
from adapt.commands.grid import Cell, TableSpec, cell_state
from adapt.evaluation.stats import Effect, paired_effect
from adapt.reports.layout import SEP, Layout
from adapt.utils.io import read_json_object


def per_query_r1(cells: list[Cell], network: str | None = None) -> pd.DataFrame:
    """(cell, query, query_id, correct, positives, database) of every finished cell's per-query
    results at rank 1: of the network each run's metrics name, or of ``network`` where the run
    evaluated it too (a cell without it is left out)."""
    rows = []
    for cell in cells:
        if cell_state(cell) != "done":
            continue
        path = per_query_file(cell.run_dir)
        if network is not None and read_json_object(cell.run_dir / "metrics.json").get("network") != network:
            path = per_query_file(cell.run_dir, network)
        if not path.is_file():
            continue
        for line in path.read_text().splitlines():
            if line:
                r = json.loads(line)
                rows.append(
                    (cell.id, r["query_traversal"], int(r["query_id"]), bool(r["top_correct"][:1] == [True]), len(r.get("positive_ids", [])), r.get("database"))
                )
    return pd.DataFrame(rows, columns=["cell", "query", "query_id", "correct", "positives", "database"])


def outcomes(per_query: pd.DataFrame, cells, query: str) -> pd.DataFrame:
    """(runs x query ids) 0/1 outcomes at rank 1 of ``cells`` (ids) on ``query``, queries in
    frame order, the route order along which neighbouring outcomes correlate."""
    sel = per_query[per_query["cell"].isin(list(cells)) & (per_query["query"] == query)]
    return sel.pivot_table(index="cell", columns="query_id", values="correct", aggfunc="first").sort_index(axis=1).astype(float)


def effect_of(per_query: pd.DataFrame, cells_a, cells_b, query: str) -> Effect | None:
    """ΔR@1 of the runs ``cells_a`` against ``cells_b`` on ``query``, on the queries that
    every run of both answered; None when they share fewer than two."""
    a, b = outcomes(per_query, cells_a, query), outcomes(per_query, cells_b, query)
    common = a.columns.intersection(b.columns)
    a, b = a[common].dropna(axis=1), b[common].dropna(axis=1)
    common = a.columns.intersection(b.columns)
    if len(a) == 0 or len(b) == 0 or len(common) < 2:
        return None
    return paired_effect(a[common].to_numpy(np.float64), b[common].to_numpy(np.float64))


def paired_columns(lay: Layout, spec: TableSpec, per_query: pd.DataFrame) -> list[list[str]]:
    """Per table row, one ``+0.053 [-0.012, +0.118]`` text (ΔR@1 and its 95 % interval) per
    column group; ``baseline`` on the baseline row and ``-`` where either side has no
    finished run."""
    names = list(lay.row_names)
    labels = [dict(zip(names, r.split(SEP))) for r in lay.rows]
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
            e = effect_of(per_query, mine["cell"], theirs["cell"], query) if len(mine) and len(theirs) else None
            if e is None:
                texts.append("-")
                continue
            lo, hi = e.ci()
            texts.append(f"{e.delta:+.3f} [{lo:+.3f}, {hi:+.3f}]")
        out.append(texts)
    return out
