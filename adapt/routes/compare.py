"""``adapt route eval``: Recall@K of one traversal against another, before adaptation (the
off-the-shelf model of the same config) and after, through ``adapt.evaluation.evaluate`` and
so the one ``recall_at_k``.

Ground truth comes from the pair itself (``adapt.data.formats.route.PairRule``): GPS positions
in one UTM zone (within ``data.radius_m``) or equal lengths (index, +-``data.window``). Both
traversals are cut to the ``split`` block, by default the config's ``eval.split``: the blocks
adaptation trained on would flatter the adapted model.
"""

from __future__ import annotations

from tabulate import tabulate

from adapt.recipes.build import cut_blocks, extract_options, search_options
from adapt.errors import ConfigError, DataError
from adapt.evaluation.evaluate import evaluate
from adapt.data.formats import route as dataset
from adapt.recipes.loading import off_the_shelf
from adapt.routes.adaptation import load_adapted
from adapt.routes.store import RouteStore
from adapt.utils.confine import check_name


def evaluate_route(store: RouteStore, query: str, database: str, split: str | None = None) -> dict:
    check_name(query, "--query")
    check_name(database, "--database")
    if query == database:
        raise ConfigError("--query and --database name the same traversal; Recall@K needs two")
    store.require()
    for name in (query, database):
        store.traversal_dir(name)
    cfg, adapted, sha = load_adapted(store)
    route = dataset.load(store.dir, cfg.data.match, cfg.data.window, cfg.data.radius_m)
    rule = route.correspondence.rule(query, database)
    if rule is None:
        raise DataError(
            f"traversals '{query}' and '{database}' share no ground truth: Recall@K needs GPS positions in one UTM zone "
            f"or equal lengths (they have {len(route.traversal(query))} and {len(route.traversal(database))} frames)"
        )
    split = split or cfg.eval.split
    q, db = cut_blocks(route, cfg.data, (query, database), split)
    if not len(q) or not len(db):
        raise ConfigError(f"--split {split}: the block is empty (data.splits={list(cfg.data.splits)})")
    extract, search = extract_options(cfg), search_options(cfg)
    before = evaluate(off_the_shelf(cfg), route, db, [q], extract, search).metrics[query]
    after = evaluate(adapted, route, db, [q], extract, search).metrics[query]
    return {
        "route": store.name, "query": query, "database": database, "split": split, "rule": rule,
        "radius_m": cfg.data.radius_m if rule == "radius" else None, "window": cfg.data.window if rule == "index" else None,
        "checkpoint_sha1": sha, "queries": after["queries"], "database_size": after["database_size"],
        "recall": {k: {"before": before[f"R@{k}"], "after": after[f"R@{k}"]} for k in cfg.eval.recall_ks},
    }


def format_table(result: dict) -> str:
    rows = [[f"R@{k}", f"{v['before']:.3f}", f"{v['after']:.3f}", f"{v['after'] - v['before']:+.3f}"] for k, v in result["recall"].items()]
    rule = f"within {result['radius_m']:g} m" if result["rule"] == "radius" else f"+-{result['window']} frames"
    head = (
        f"{result['query']} -> {result['database']} ({result['split']} blocks, {result['queries']} queries, "
        f"{result['database_size']} map frames, positives {rule})"
    )
    return head + "\n" + tabulate(rows, headers=["", "off-the-shelf", "adapted", "change"], tablefmt="simple", disable_numparse=True)
