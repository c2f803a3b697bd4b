"""What ``adapt inspect`` needs besides rerun: a finished run's saved results, the queries to
show, and the few model outputs (descriptors, patch maps) recomputed for them.

The per-query rows that evaluation saved decide what is right and wrong; the model is rebuilt
only for what those rows cannot hold: the full query x database similarity and the per-patch
maps of the shown images.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from PIL import Image

from adapt.commands.build import build_route, extract_options, select_traversals
from adapt.commands.loading import run_network
from adapt.commands.runs import check_results_config
from adapt.config import Config, load_config
from adapt.data.images import cover_size, load_rgb, to_tensor
from adapt.data.traversal import Traversal, frame_text
from adapt.errors import DataError
from adapt.evaluation.extract import extract_descriptors
from adapt.evaluation.recall import recall_k
from adapt.utils.console import progress_bar
from adapt.utils.device import autocast
from adapt.utils.io import read_json_object
from adapt.visualization.attention import cls_attention

RESULT_FILES = ("config.yaml", "metrics.json", "per_query.jsonl")


@dataclass
class Run:
    path: Path
    cfg: Config
    metrics: dict
    traversal: str  # the query traversal shown
    rows: pd.DataFrame  # its saved per-query results, sorted by query_id

    @property
    def recalls(self) -> dict[int, float]:
        m = self.metrics["queries"][self.traversal]
        return {recall_k(k): v for k, v in m.items() if recall_k(k) is not None}

    @property
    def correct1(self) -> np.ndarray:
        return np.array([bool(c[0]) if c else False for c in self.rows.top_correct])

    @property
    def sequence(self) -> dict | None:
        """How the run matched along the route (eval.sequence's method and settings), where its
        rows hold those matches (seq_top_ids, seq_top_scores, seq_top_correct)."""
        seq = self.metrics["queries"][self.traversal].get("sequence")
        return seq if seq and "seq_top_ids" in self.rows else None

    def first(self, column: str) -> np.ndarray:
        """Each row's rank-1 entry of a per-query list column (top_scores, seq_top_correct, ...)."""
        return np.array([v[0] for v in self.rows[column]])


def load_run(path: str | Path, traversal: str | None = None) -> Run:
    path = Path(path)
    missing = [f for f in RESULT_FILES if not (path / f).is_file()]
    if missing:
        raise DataError(f"{path} has no {', '.join(missing)}: not a finished run (run `adapt eval` or `adapt train` first)")
    rows = pd.read_json(path / "per_query.jsonl", lines=True)
    names = list(dict.fromkeys(rows.query_traversal)) if len(rows) else []
    if not names:
        raise DataError(f"{path}/per_query.jsonl holds no query rows")
    traversal = traversal or names[0]
    if traversal not in names:
        raise DataError(f"--traversal: {path} has no query traversal '{traversal}'; it has {', '.join(names)}")
    rows = rows[rows.query_traversal == traversal].sort_values("query_id").reset_index(drop=True)
    metrics = read_json_object(path / "metrics.json")
    check_results_config(path, metrics)
    return Run(path, load_config(path / "config.yaml"), metrics, traversal, rows)


def parse_ids(spec: str, valid: np.ndarray) -> list[int]:
    """'3,17,40-60' -> sorted query frame ids; every one must be a query of the run."""
    ids: set[int] = set()
    for part in filter(None, (p.strip() for p in spec.split(","))):
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise DataError(f"--queries: '{part}' is not an id or a range like 40-60")
        lo, hi = int(m[1]), int(m[2] or m[1])
        ids.update(range(lo, hi + 1))
    bad = sorted(ids - set(valid.tolist()))
    if bad:
        raise DataError(f"--queries: {bad[0]} is not a query frame id of this run (ids {valid.min()}-{valid.max()})")
    return sorted(ids)


def select(run: Run, spec: str | None, failures_only: bool) -> pd.DataFrame:
    keep = np.ones(len(run.rows), dtype=bool)
    if spec:
        keep &= run.rows.query_id.isin(parse_ids(spec, run.rows.query_id.to_numpy())).to_numpy()
    if failures_only:
        keep &= ~run.correct1
    return run.rows[keep]


@dataclass
class Frames:
    """The run's database and query traversal (as evaluated), rebuilt from its config."""

    database: Traversal
    query: Traversal

    def db_pos(self, ids) -> np.ndarray:
        return _positions_of(self.database.ids, ids)

    def q_pos(self, ids) -> np.ndarray:
        return _positions_of(self.query.ids, ids)

    def query_file(self, query_id: int):
        """The query frame's file: per_query's query_frame is its name as text, which for a
        name that is not UTF-8 is no longer the file's name."""
        return self.query.frames[int(self.q_pos([query_id])[0])]


def _positions_of(all_ids: np.ndarray, ids) -> np.ndarray:
    where = {int(i): p for p, i in enumerate(all_ids)}
    return np.array([where[int(i)] for i in np.atleast_1d(ids)], dtype=np.int64)


def rebuild_frames(run: Run) -> Frames:
    route = build_route(run.cfg.data)
    database, queries = select_traversals(route, run.cfg.data, run.cfg.eval.split)
    query = next((q for q in queries if q.name == run.traversal), None)
    if query is None:
        raise DataError(f"{run.path}: config.yaml has no query traversal '{run.traversal}'")
    # evaluation dropped the undecodable frames it listed (on_bad_image=skip); so does this
    skipped = set(run.metrics.get("skipped_images", []))

    def evaluated(t: Traversal) -> Traversal:
        return t.subset([i for i, f in enumerate(t.frames) if frame_text(f) not in skipped])

    return Frames(evaluated(database), evaluated(query))


def load_model(run: Run):
    """The network the run's results came from (``adapt.commands.loading.run_network``)."""
    return run_network(run.path, run.cfg, run.metrics.get("weights"))


def similarity(run: Run, model, frames: Frames) -> np.ndarray:
    """(queries, database) cosine similarity in saved-row order; the descriptor cache that
    evaluation filled usually answers this without running the ViT."""
    opts = extract_options(run.cfg)
    fp = model.fingerprint() if opts.cache_dir else None

    def describe(t: Traversal) -> np.ndarray:
        return extract_descriptors(model, t.frames, opts, fingerprint=fp, desc=f"{t.name} descriptors")[0]

    q = describe(frames.query)[frames.q_pos(run.rows.query_id)]
    return q @ describe(frames.database).T


def display_image(cfg: Config, path) -> np.ndarray:
    """The frame as the network saw it (size and crop), so patch maps align with its pixels."""
    return np.asarray(load_rgb(Path(path), cfg.data.image_size, cfg.data.crop_ratio))


def native_image(path, size: tuple[int, int], crop_ratio: float = 1.0) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """The whole frame at its own aspect ratio, scaled as the network's input was before its
    centre crop (``load_rgb``), and where that crop lies in it: (left, top, width, height)."""
    im = load_rgb(Path(path))
    h, w = size
    big = cover_size(im.size, size, crop_ratio)
    if im.size != big:
        im = im.resize(big, Image.BILINEAR)
    return np.asarray(im), ((big[0] - w) // 2, (big[1] - h) // 2, w, h)


@dataclass
class PatchMaps:
    grid: tuple[int, int]
    patch: int  # pixels per patch side
    assign: np.ndarray | None  # (B, h, w) arg-max cluster (heads that assign patches: SALAD family)
    dustbin: np.ndarray | None  # (B, h, w) patch mass sent to the dustbin (likewise)
    attention: np.ndarray | None  # (B, h, w) last-block CLS attention (other heads)


@torch.no_grad()
def patch_maps(model, images: list[np.ndarray], precision: str = "fp32", batch_size: int = 16) -> PatchMaps:
    """Per-patch maps of the given display images on the model's device; ``precision`` is
    evaluation's, so the maps come from the same arithmetic as the saved rankings."""
    device = next(model.parameters()).device
    assigns = model.head.assigns_patches
    parts: dict[str, list[np.ndarray]] = {"assign": [], "dustbin": [], "attention": []}
    grid = (0, 0)
    for start in progress_bar(range(0, len(images), batch_size), desc="patch maps", unit="batch", leave=False):
        x = torch.stack([to_tensor(im) for im in images[start : start + batch_size]]).to(device)
        grid = model.backbone.grid(x.shape[-2], x.shape[-1])
        with autocast(device, precision):
            if assigns:
                plan = model.head.patch_assignment(model.backbone(x)[1]).float()
                parts["assign"].append(plan[..., :-1].argmax(-1).reshape(-1, *grid).cpu().numpy())
                parts["dustbin"].append(plan[..., -1].reshape(-1, *grid).cpu().numpy())
            else:
                parts["attention"].append(cls_attention(model.backbone, x).float().reshape(-1, *grid).cpu().numpy())
    stacked = {k: np.concatenate(v) if v else None for k, v in parts.items()}
    return PatchMaps(grid, model.backbone.patch_size, **stacked)


def nearest_positive(row, frames: Frames) -> int | None:
    """The true match closest to the query: in metres when positions exist, else in frames."""
    ids = np.asarray(row.positive_ids, dtype=np.int64)
    if ids.size == 0:
        return None
    q, db = frames.query, frames.database
    if q.positions is not None and db.positions is not None:
        d = np.linalg.norm(db.positions[frames.db_pos(ids)] - q.positions[frames.q_pos(row.query_id)], axis=1)
    else:
        d = np.abs(ids - row.query_id)
    return int(ids[np.argmin(d)])


def offset_label(frames: Frames, query_id: int, db_id: int) -> str:
    """'+5 fr, 4.9 m': where a database frame lies relative to the query's place."""
    text = f"{db_id - query_id:+d} fr"
    q, db = frames.query, frames.database
    if q.positions is not None and db.positions is not None:
        metres = np.linalg.norm(db.positions[frames.db_pos(db_id)[0]] - q.positions[frames.q_pos(query_id)[0]])
        text += f", {metres:.1f} m"
    return text


def disagreements(a: Run, b: Run) -> pd.DataFrame:
    """Queries of both runs with the kind of each: a_right_b_wrong, a_wrong_b_right or agree."""
    if a.traversal != b.traversal:
        raise DataError(f"the runs show different query traversals ('{a.traversal}' vs '{b.traversal}'); pass --traversal")
    where = [(r.cfg.data.root, r.cfg.data.database, r.cfg.eval.split) for r in (a, b)]
    if where[0] != where[1]:
        raise DataError(f"the runs searched different maps (data.root, data.database, eval.split): {where[0]} vs {where[1]}")
    both = a.rows.assign(correct=a.correct1).merge(b.rows.assign(correct=b.correct1), on="query_id", suffixes=("_a", "_b"))
    if both.empty:
        raise DataError(f"{a.path} and {b.path} share no query frame of '{a.traversal}'")
    kind = np.where(both.correct_a & ~both.correct_b, "a_right_b_wrong", np.where(~both.correct_a & both.correct_b, "a_wrong_b_right", "agree"))
    return both.assign(kind=kind)
