"""``adapt pretrain CONFIG``: generic self-supervised pretraining of a ViT from scratch.

The loop and losses of in-context adaptation (``StageRunner``'s backbone stage with the
``train.distill`` recipe: DINO multi-crop, temporal DINO or DoRA) run on every frame of a
corpus of routes at ``data.root``, with no labels and no poses. Every
``pretrain.monitor_every`` steps the current EMA teacher is evaluated on the held-out
validation world ``pretrain.val_root`` (``monitor.jsonl``). At the end the teacher's backbone
is exported as fp16 safetensors that ``model.weights`` loads like a DINO release checkpoint,
with a model card beside it, and the monitor and loss curves go to ``pretrain.report_dir``.
A killed run continues exactly from its last checkpoint (``--resume RUN_DIR``, or the same
command again).
"""

from __future__ import annotations

import hashlib
import json
import logging
import shlex
from pathlib import Path

import torch

from adapt.commands import build
from adapt.commands.fit import locked_run_dir, resume_state, start_process
from adapt.commands.runs import holds_other_config, prepare_run_dir
from adapt.config import Config, to_yaml
from adapt.errors import ConfigError, DataError
from adapt.models.weights import save_backbone
from adapt.reports.pretrain_report import MONITOR_PNG, final_recalls, read_monitor, write_model_card, write_report
from adapt.training import distributed
from adapt.training.loop import StageRunner
from adapt.utils.io import atomic_write_json, read_json_object, require_writable

log = logging.getLogger(__name__)


def check_pretrain(cfg: Config) -> None:
    """One-line errors for settings pretraining cannot run with, before anything is built."""
    p = cfg.pretrain
    if cfg.train.regime != "backbone":
        raise ConfigError(f"train.regime: pretraining is self-distillation of the backbone alone; set train.regime=backbone, got '{cfg.train.regime}'")
    if not p.val_root:
        raise ConfigError("pretrain.val_root: required (a validation world in data.format, neither corpus nor target)")
    if p.monitor_every < 0:
        raise ConfigError(f"pretrain.monitor_every: must be >= 0, got {p.monitor_every}")
    if not p.export.endswith(".safetensors"):
        raise ConfigError(f"pretrain.export: must name a .safetensors file, got '{p.export}'")


def config_hash(cfg: Config) -> str:
    """sha1 of the resolved config YAML, as the grid hashes its cells."""
    return hashlib.sha1(to_yaml(cfg).encode()).hexdigest()


def _ranges(values: list[int]) -> str:
    """``[1000, 1001, 1002, 1005]`` -> ``1000-1002, 1005``."""
    out, values = [], sorted(set(values))
    for v in values:
        if out and v == out[-1][1] + 1:
            out[-1][1] = v
        else:
            out.append([v, v])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in out)


def describe_corpus(root: Path, traversals) -> dict:
    """Root, traversals, frames and world seeds of the corpus: seeds from ``corpus.json`` when
    the corpus has one, else from each traversal's ``meta.json`` (``adapt synth`` writes them)."""
    info = {"root": str(root), "traversals": len(traversals), "frames": sum(len(t) for t in traversals)}
    corpus_json = root / "corpus.json"
    seeds = read_json_object(corpus_json).get("seeds") if corpus_json.is_file() else None
    if isinstance(seeds, str) and seeds:  # already a range such as "1000-1199"
        info["seeds"] = seeds
        return info
    if not seeds:
        metas = [root / t.name / "meta.json" for t in traversals]
        seeds = [read_json_object(m).get("seed") for m in metas if m.is_file()]
    seeds = [s for s in seeds if isinstance(s, int)]
    info["seeds"] = _ranges(seeds) if seeds else "unknown"
    return info


def _record_session(run_dir: Path, argv: list[str] | None, corpus: dict, validation: dict, fresh: bool) -> dict:
    """``pretrain.json``: every command that ran this run dir (the first made it), and what
    its corpus and validation world held."""
    path = run_dir / "pretrain.json"
    record = read_json_object(path) if path.is_file() and not fresh else {"commands": []}
    record = {"commands": [*record["commands"], shlex.join(argv or ["adapt", "pretrain"])], "corpus": corpus, "validation": validation}
    atomic_write_json(path, record)
    return record


def pretrain(cfg: Config, argv: list[str] | None = None, overwrite: bool = False) -> Path:
    check_pretrain(cfg)
    # written after the last epoch: a folder this user may not write fails now, not then
    require_writable(Path(cfg.pretrain.export).parent, "pretrain.export")
    require_writable(cfg.pretrain.report_dir, "pretrain.report_dir")
    device, world = start_process(cfg)
    with locked_run_dir(cfg, world, overwrite, "pretrain") as run_dir:
        _pretrain(cfg, argv, device, world, run_dir, overwrite)
    return run_dir


def _pretrain(cfg: Config, argv: list[str] | None, device, world, run_dir: Path, overwrite: bool) -> None:
    run = build.training_run(cfg, device, world, pretraining=True)
    ckpt_path = run_dir / "checkpoints" / "last.pt"
    state = resume_state(ckpt_path, cfg, "pretrain", overwrite and holds_other_config(run_dir, cfg))
    if world.main:
        prepare_run_dir(cfg, argv, overwrite, "pretrain")
        monitor = run.monitor
        validation = {
            "root": cfg.pretrain.val_root,
            "database": monitor.database.name,
            "queries": [q.name for q in monitor.queries],
            "frames": len(monitor.database) + sum(len(q) for q in monitor.queries),
        }
        _record_session(run_dir, argv, describe_corpus(Path(cfg.data.root), run.data.traversals), validation, fresh=state is None)
    distributed.barrier(world)

    StageRunner(run, run_dir, ckpt_path).run(state)
    if world.main:
        export(cfg, run_dir, run.teacher.backbone.vit, shlex.join(argv or ["adapt", "pretrain"]))
    distributed.barrier(world)
    distributed.shutdown(world)


def export(cfg: Config, run_dir: Path, vit: torch.nn.Module, command: str) -> Path:
    """The teacher's backbone as ``pretrain.export`` with its model card, then the report
    (whose header names ``command``)."""
    path = Path(cfg.pretrain.export)
    digest = config_hash(cfg)
    sha256 = save_backbone(vit, path, {"config_sha1": digest, "backbone": cfg.model.backbone})
    log.info("exported the EMA teacher's backbone to %s (sha256 %s)", path, sha256)
    facts = run_facts(cfg, run_dir)
    facts["checkpoint"] = f"`{path}`, {path.stat().st_size / 1e6:.1f} MB, fp16 safetensors (timm / DINO release layout)"
    facts["sha256"] = f"`{sha256}`"
    facts["load it with"] = f"`model.backbone={cfg.model.backbone} model.weights={path}`"
    curve = Path(cfg.pretrain.report_dir) / MONITOR_PNG
    write_report(run_dir, Path(cfg.pretrain.report_dir), command, {**facts, "model card": f"`{path.with_suffix('.md')}`"})
    write_model_card(
        path.with_suffix(".md"), f"{path.stem}: {cfg.model.backbone} self-supervised from scratch here", facts, final_recalls(read_monitor(run_dir)), curve
    )
    return path


def run_facts(cfg: Config, run_dir: Path) -> dict:
    """What a reader of the card and the README needs to know of the run, from its config and
    the files in its run dir."""
    t, p = cfg.train, cfg.pretrain
    record = read_json_object(run_dir / "pretrain.json")
    rows = [json.loads(r) for r in (run_dir / "train_log.jsonl").read_text().splitlines() if r.strip()] if (run_dir / "train_log.jsonl").is_file() else []
    last = rows[-1] if rows else {"global_step": 0, "elapsed_s": 0.0}
    corpus, val = record["corpus"], record["validation"]
    resumed = len(record["commands"]) - 1
    lr = cfg.optim.lr * cfg.optim.lr_batch / 256
    c = cfg.crops
    return {
        "command": f"`{record['commands'][0]}`" + (f" (resumed {resumed} time{'s' * (resumed > 1)})" if resumed else ""),
        "config": f"`{run_dir / 'config.yaml'}`, sha1 `{config_hash(cfg)}`",
        "code": f"git `{read_json_object(run_dir / 'meta.json').get('git_sha', 'unknown')}`",
        "backbone": f"{cfg.model.backbone}" + (f", depth {cfg.model.depth}" if cfg.model.depth else "") + f", model.weights={cfg.model.weights}",
        "recipe": (
            f"train.distill={t.distill}, {c.n_global} global crops of {c.global_size} px + {c.n_local} local of {c.local_size} px, "
            f"{t.batch_dist} per step, peak lr {lr:.3g}, DINO head {cfg.dino.out_dim or 65536} prototypes, "
            f"{build.train_precision(cfg)} precision"
        ),
        "corpus": f"`{corpus['root']}`: {corpus['traversals']} traversals, {corpus['frames']} frames (all train), world seeds {corpus['seeds']}",
        "validation world": f"`{val['root']}`: {', '.join(val['queries'])} against {val['database']}, {val['frames']} frames; monitor every {p.monitor_every} steps",
        "steps": f"{last['global_step']} optimiser steps ({t.epochs} epochs)",
        "wall time": f"{last['elapsed_s'] / 60:.1f} min of training and monitoring ({last['elapsed_s'] / max(1, last['global_step']):.2f} s per step)",
    }


def report_only(cfg: Config, run_dir: Path, argv: list[str] | None) -> list[Path]:
    """Redraw the figures and README of ``run_dir`` from its logs (no training, no export)."""
    if not (run_dir / "pretrain.json").is_file():
        raise DataError(f"--report-only: {run_dir} is not a pretraining run directory (no pretrain.json)")
    facts = run_facts(cfg, run_dir)
    export_path = Path(cfg.pretrain.export)
    if export_path.is_file():
        facts["checkpoint"] = f"`{export_path}` (model card `{export_path.with_suffix('.md')}`)"
    return write_report(run_dir, Path(cfg.pretrain.report_dir), shlex.join(argv or ["adapt", "pretrain", "--report-only"]), facts)
