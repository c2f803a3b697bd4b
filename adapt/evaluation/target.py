"""What an evaluation reads (``EvalTarget``): a route, its map traversal and the query
traversals searched against it, each already cut to the evaluated block."""

from __future__ import annotations

from dataclasses import dataclass

from adapt.data.traversal import Route, Traversal


@dataclass(frozen=True)
class EvalTarget:
    route: Route  # the whole route: ground truth and block sizes are read against it
    database: Traversal  # the map
    queries: list[Traversal]
