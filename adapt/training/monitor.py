"""Monitoring self-supervised features while they train: Recall@K of a backbone (the EMA
teacher) with parameter-free heads on a held-out validation world, through the evaluation
path every table uses (``adapt.evaluation.evaluate``: extraction, FAISS search, the one
Recall@K)."""

from __future__ import annotations

from collections.abc import Sequence

from torch import nn

from adapt.data.traversal import Route, Traversal
from adapt.evaluation.evaluate import SearchOptions, evaluate
from adapt.evaluation.extract import ExtractOptions
from adapt.models.vpr import VPRModel


class RecallMonitor:
    """``monitor() -> {"R@K/<head>/<query>": recall, ...}`` of ``backbone`` as it is now.

    ``heads`` maps a name to a head without trained parameters, so the numbers measure the
    backbone's features alone; the backbone is read, never changed.
    """

    def __init__(
        self,
        backbone: nn.Module,
        heads: dict[str, nn.Module],
        route: Route,
        database: Traversal,
        queries: Sequence[Traversal],
        extract: ExtractOptions,
        ks: tuple[int, ...] = (1, 5),
    ):
        self.backbone, self.heads = backbone, heads
        self.route, self.database, self.queries = route, database, list(queries)
        self.extract = extract
        self.search = SearchOptions(ks=ks, save_top_k=max(ks))

    def __call__(self) -> dict[str, float]:
        out = {}
        for name, head in self.heads.items():
            result = evaluate(VPRModel(self.backbone, head), self.route, self.database, self.queries, self.extract, self.search)
            for query, metrics in result.metrics.items():
                out.update({f"R@{k}/{name}/{query}": metrics[f"R@{k}"] for k in self.search.ks})
        return out
