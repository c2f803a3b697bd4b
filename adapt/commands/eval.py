"""``adapt eval``: evaluate the configured model on the configured route and save the run."""

from __future__ import annotations

import logging
from pathlib import Path

from adapt.commands.build import build_model, build_route, extract_options, search_options, select_traversals, sequence_options
from adapt.commands.runs import claim_run_dir, config_sha1, prepare_run_dir, require_output_dirs, run_dir_of, seed_everything, supersede
from adapt.config import Config, to_yaml
from adapt.errors import ConfigError
from adapt.evaluation.evaluate import EvalResult, evaluate
from adapt.evaluation.target import EvalTarget
from adapt.reports.plots import plot_pr_curves
from adapt.utils.console import notice
from adapt.utils.extras import MissingExtra
from adapt.utils.io import atomic_path, atomic_write_json
from adapt.utils.lock import exclusive

log = logging.getLogger(__name__)


def per_query_file(run_dir: Path, network: str | None = None) -> Path:
    """Where a run's per-query rows are: ``per_query.jsonl`` for the network its metrics
    name, ``per_query.<network>.jsonl`` for another network it also evaluated."""
    return Path(run_dir) / ("per_query.jsonl" if network is None else f"per_query.{network}.jsonl")


def save_result(run_dir: Path, result: EvalResult, extra: dict, others: dict[str, EvalResult] | None = None) -> None:
    """per_query files first, metrics.json last: a complete metrics.json means a finished run.
    ``others`` are the results of the other networks the run evaluated, by network name."""
    for network, other in (others or {}).items():
        with atomic_path(per_query_file(run_dir, network)) as tmp:
            other.per_query.to_json(tmp, orient="records", lines=True)
    with atomic_path(per_query_file(run_dir)) as tmp:
        result.per_query.to_json(tmp, orient="records", lines=True)
    networks = {"networks": {extra["network"]: result.metrics, **{n: r.metrics for n, r in others.items()}}} if others else {}
    atomic_write_json(
        run_dir / "metrics.json",
        {**extra, "queries": result.metrics, **networks, "skipped_images": result.skipped, "seconds": result.seconds},
    )


def evaluate_and_save(
    cfg: Config,
    target: EvalTarget,
    model,
    run_dir: Path,
    weights: str,
    network: str = "student",
    distill_steps: int = 0,
    retrieval_steps: int = 0,
    others: dict | None = None,
    **extra,
) -> EvalResult:
    """Evaluate ``model`` on ``target`` as ``cfg.eval`` says, save metrics and per-query rows,
    print recalls; ``weights`` names where the backbone's weights came from.

    ``network`` says which network ``model`` is (student or EMA teacher) and the step counts
    how many optimiser steps trained each branch: every results table shows them. ``others``
    (network name -> model) are evaluated too, into metrics.json's ``networks`` and their own
    per-query files, so that regimes can be compared network for network."""
    extract, search, sequence = extract_options(cfg), search_options(cfg), sequence_options(cfg)
    route, database, queries = target.route, target.database, target.queries
    for line in split_lines(target, cfg.eval.split):
        notice(line)
    other_results = {}
    for name, other in (others or {}).items():
        other_results[name] = evaluate(other, route, database, queries, extract, search, sequence)
        print_recalls(other_results[name], database.name, cfg.eval.recall_ks, f"{name}: ")
    result = evaluate(model, route, database, queries, extract, search, sequence)
    summary = {
        "name": cfg.name,
        "dataset": route.name,
        "backbone": cfg.model.backbone,
        "weights": weights,
        "head": cfg.head.name,
        "database": database.name,
        "split": cfg.eval.split,
        "network": network,
        "distill_steps": distill_steps,
        "retrieval_steps": retrieval_steps,
        **extra,
        "config_sha1": config_sha1(to_yaml(cfg)),
    }
    # metrics.json last: it marks a finished run
    save_pr_plot(run_dir, result, f"{cfg.name}: top-1 precision-recall against {database.name}")
    save_result(run_dir, result, summary, other_results)
    print_recalls(result, database.name, cfg.eval.recall_ks, f"{network}: " if other_results else "")
    return result


def save_pr_plot(run_dir: Path, result: EvalResult, title: str) -> None:
    """``pr_curves.png`` in the run dir; without matplotlib (the plots extra) the run is still
    complete and says what it left out."""
    try:
        plot_pr_curves(result.curves, run_dir / "pr_curves.png", title)
    except MissingExtra as e:
        notice(f"no pr_curves.png: {e}")


def split_lines(target: EvalTarget, split: str) -> list[str]:
    """What is evaluated, one line per query traversal: the block's frames of the whole."""
    database, queries = target.database, target.queries

    def full(t) -> int:
        return len(target.route.traversal(t.name))

    if split == "all":
        return [f"{q.name} -> {database.name}: all frames, {len(q)} queries, database {len(database)}" for q in queries]
    return [
        f"{q.name} -> {database.name}: {split} blocks, {len(q)} of {full(q)} queries, database {len(database)} of {full(database)}"
        " (eval.split=all evaluates every frame)"
        for q in queries
    ]


def run_eval(cfg: Config, argv: list[str] | None = None, overwrite: bool = False) -> tuple[Path, EvalResult]:
    """Evaluate ``cfg`` into ``<out_dir>/<name>/``; a run dir of another config, or of a
    training run, is refused unless ``overwrite`` moves that run to ``superseded/``."""
    run_dir = run_dir_of(cfg)
    require_output_dirs(cfg)  # before the lock creates the run dir inside out_dir
    with exclusive(run_dir):
        training_run = (run_dir / "checkpoints").exists()
        if training_run and not overwrite:
            raise ConfigError(
                f"name={cfg.name}: {run_dir} holds a training run (checkpoints/) that eval would overwrite; "
                "choose another name=, or add --overwrite to move it to superseded/"
            )
        claim_run_dir(run_dir, cfg, overwrite, "eval")
        notice(f"run dir: {run_dir}")
        seed_everything(cfg.seed)
        route = build_route(cfg.data)
        target = EvalTarget(route, *select_traversals(route, cfg.data, cfg.eval.split))
        extract_options(cfg), search_options(cfg)  # bad eval settings fail before the model is built
        model, weights = build_model(cfg)
        if training_run:
            supersede(run_dir)
        prepare_run_dir(cfg, argv, overwrite, "eval")
        return run_dir, evaluate_and_save(cfg, target, model, run_dir, weights)


def print_recalls(result: EvalResult, database: str, ks, prefix: str = "") -> None:
    for qname, m in result.metrics.items():
        recalls = "  ".join(f"R@{k} {m[f'R@{k}']:.3f}" for k in ks)
        chance = "  ".join(f"R@{k} {m['chance'][f'R@{k}']:.3f}" for k in ks)
        print(f"{prefix}{qname} -> {database}: {recalls}  ({m['queries']} queries; at random {chance})")
        if "sequence" in m:
            q = m["sequence"]
            seq = "  ".join(f"R@{k} {m[f'seq R@{k}']:.3f}" for k in ks)
            print(
                f"{prefix}{qname} -> {database}, sequence ({q['method']}, L {q['length']}): {seq}  "
                f"AUC-PR {m['seq AUC-PR']:.3f} (single-frame {m['AUC-PR']:.3f})"
            )
