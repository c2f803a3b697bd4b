"""Which rows of a grid's results feed which cell of a paper table (``Layout``, made by
``layout``): the tables of ``paper_tables`` and the paired ΔR@1 columns of ``paired`` are both
read through it."""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from adapt.commands.grid import TableSpec

# joins the labels of a row or of a column group into the one string key of ``_row``/``_col``
SEP = "\x1f"


def unique(values) -> list:
    """``values`` once each, in the order they first come."""
    return list(dict.fromkeys(values))


@dataclass(frozen=True)
class Layout:
    """Which results rows feed which table cell: ``frame`` is the results with ``_row`` and
    ``_col`` keys; row i is ``rows[i]``, column group g is ``keys[g]`` = (column key, query or
    None)."""

    frame: pd.DataFrame
    row_names: tuple[str, ...]
    rows: list[str]
    keys: list[tuple[str, str | None]]
    groups: list[str]

    def select(self, df: pd.DataFrame, i: int, g: int) -> pd.DataFrame:
        col, q = self.keys[g]
        sel = df[(df["_row"] == self.rows[i]) & (df["_col"] == col)]
        return sel if q is None else sel[sel["query"] == q]


def layout(results: pd.DataFrame, spec: TableSpec) -> Layout:
    df = results.copy()
    row_names = spec.rows
    if not spec.columns and (df.groupby(list(spec.rows))["query"].nunique() > 1).any():
        row_names += ("query",)
    # grouping keys as joined strings: pandas compares a column with a tuple element-wise
    df["_row"] = df[list(row_names)].astype(str).agg(SEP.join, axis=1)
    df["_col"] = df[list(spec.columns)].astype(str).agg(SEP.join, axis=1) if spec.columns else ""
    keys, groups = [], []
    for col in unique(df["_col"]):
        queries = unique(df.loc[df["_col"] == col, "query"]) if spec.columns else [None]
        for q in queries:
            keys.append((col, q))
            groups.append(col.replace(SEP, " / ") + (f" ({q})" if len(queries) > 1 else ""))
    return Layout(df, row_names, unique(df["_row"]), keys, groups)
