"""Monitoring networks while they train, through the evaluation path every table uses
(``adapt.evaluation.evaluate``: extraction, FAISS search, the one Recall@K): the EMA teacher's
features with parameter-free heads on a held-out validation world (``adapt pretrain``), and
the network a training run evaluates on its own evaluation queries (``eval.monitor_every``)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from torch import nn

from adapt.data.traversal import Route, Traversal
from adapt.evaluation.evaluate import SearchOptions, evaluate
from adapt.evaluation.extract import ExtractOptions
from adapt.models.heads import HEADS
from adapt.models.vpr import VPRModel


def monitor_heads() -> tuple[str, ...]:
    """The heads the pretraining monitor may read features with: those with untrained settings
    (GeM with p fixed), so that a head registered with them is offered without an edit here."""
    return tuple(sorted(name for name, head in HEADS.items() if head.untrained_settings is not None))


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


class NetworkMonitor:
    """``monitor() -> {"R@K/<name>/<query>": recall, ...}`` of the network a training run
    evaluates, as it is now, for R@K-against-steps curves (``eval.monitor_every``).

    ``network()`` assembles that network from the live modules (the EMA teacher's backbone with
    the student's head, or the student). Evaluation switches modules to eval mode; every
    module's mode is put back afterwards, so the step after a monitor trains as before it.
    """

    def __init__(
        self,
        network: Callable[[], nn.Module],
        modules: nn.Module,
        name: str,
        route: Route,
        database: Traversal,
        queries: Sequence[Traversal],
        extract: ExtractOptions,
        ks: tuple[int, ...] = (1, 5),
    ):
        self.network, self.modules, self.name = network, modules, name
        self.route, self.database, self.queries = route, database, list(queries)
        self.extract = extract
        self.search = SearchOptions(ks=ks, save_top_k=max(ks))

    def __call__(self) -> dict[str, float]:
        modes = [(m, m.training) for m in self.modules.modules()]
        try:
            result = evaluate(self.network(), self.route, self.database, self.queries, self.extract, self.search)
        finally:
            for m, training in modes:
                m.training = training
        return {f"R@{k}/{self.name}/{q}": metrics[f"R@{k}"] for q, metrics in result.metrics.items() for k in self.search.ks}
