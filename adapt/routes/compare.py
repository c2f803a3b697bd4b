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

from adapt.commands.build import cut_blocks, extract_options, search_options, sequence_options
from adapt.commands.loading import off_the_shelf
from adapt.data.formats import route as dataset
from adapt.errors import ConfigError, DataError
from adapt.evaluation.evaluate import evaluate
from adapt.evaluation.stats import paired_effect
from adapt.routes import versions
from adapt.routes.adaptation import load_adapted
from adapt.routes.store import RouteStore
from adapt.utils.confine import check_name


def evaluate_route(store: RouteStore, query: str, database: str, split: str | None = None, version: str | None = None) -> dict:
    check_name(query, "--query")
    check_name(database, "--database")
    if query == database:
        raise ConfigError("--query and --database name the same traversal; Recall@K needs two")
    store.require()
    for name in (query, database):
        store.traversal_dir(name)
    cfg, adapted, sha = load_adapted(store, version=version)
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
    extract, search, sequence = extract_options(cfg), search_options(cfg), sequence_options(cfg)
    results = [evaluate(model, route, db, [q], extract, search, sequence) for model in (off_the_shelf(cfg), adapted)]
    before, after = (r.metrics[query] for r in results)
    # R@1 query by query (the same queries, in route order): ΔR@1 with the interval of the study
    first = [r.per_query.sort_values("query_id")["top_correct"].map(lambda c: float(bool(c) and c[0])).to_numpy() for r in results]
    effect = paired_effect(first[1][None], first[0][None]) if len(first[0]) >= 2 else None
    return {
        "route": store.name,
        "query": query,
        "database": database,
        "split": split,
        "rule": rule,
        "radius_m": cfg.data.radius_m if rule == "radius" else None,
        "window": cfg.data.window if rule == "index" else None,
        "version": versions.get(store, version).name,
        "checkpoint_sha1": sha,
        "queries": after["queries"],
        "database_size": after["database_size"],
        "recall": {k: {"before": before[f"R@{k}"], "after": after[f"R@{k}"], "chance": after["chance"][f"R@{k}"]} for k in cfg.eval.recall_ks},
        "delta_r1": None if effect is None else {"delta": effect.delta, "ci": list(effect.ci()), "effective_queries": effect.effective_queries},
    }


def format_table(result: dict) -> str:
    rows = [
        [f"R@{k}", f"{v['before']:.3f}", f"{v['after']:.3f}", f"{v['after'] - v['before']:+.3f}", f"{v['chance']:.3f}"] for k, v in result["recall"].items()
    ]
    rule = f"within {result['radius_m']:g} m" if result["rule"] == "radius" else f"+-{result['window']} frames"
    head = (
        f"{result['query']} -> {result['database']} ({result['split']} blocks, {result['queries']} queries, "
        f"{result['database_size']} map frames, positives {rule})"
    )
    table = tabulate(rows, headers=["", "off-the-shelf", "adapted", "change", "at random"], tablefmt="simple", disable_numparse=True)
    d = result.get("delta_r1")
    if d is None:
        return head + "\n" + table
    lo, hi = d["ci"]
    # one adapted model: the interval holds the queries' variation along the route, not that of
    # another training seed (the study's intervals hold both)
    note = (
        f"ΔR@1 {d['delta']:+.3f}, 95 % interval [{lo:+.3f}, {hi:+.3f}] over these queries "
        f"(about {d['effective_queries']:.0f} independent along the route; one adapted model, so no seed spread)"
    )
    return head + "\n" + table + "\n" + note
