"""The route of ``data.*``, its split blocks and the traversals a run reads (evaluation, training,
pretraining and its validation world)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from adapt.config import Config, DataConfig, unknown_name
from adapt.data.formats import FORMATS
from adapt.data.splits import route_blocks
from adapt.data.summary import summarize
from adapt.data.traversal import Route, Traversal
from adapt.errors import ConfigError
from adapt.training.plan import TrainFrames


def lookup(registry: Mapping, name: str, key: str):
    """``registry[name]``, or a ConfigError naming the key and listing the valid names."""
    if name not in registry:
        raise unknown_name(key, name, registry)
    return registry[name]


def build_route(d: DataConfig) -> Route:
    """Read the dataset at ``data.root`` with the reader ``data.format``."""
    reader = lookup(FORMATS, d.format, "data.format")
    return reader(Path(d.root), match=d.match, window=d.window, radius_m=d.radius_m)


def split_route(route: Route, d: DataConfig) -> dict[str, dict[str, np.ndarray]]:
    """Frame indices of every traversal's train/val/test blocks (and ``all``) under ``data.*``,
    val and test guarded against the train frames of every traversal in the same metric frame
    (``adapt.data.splits.route_blocks``; a route's recordings say their frame per traversal)."""
    frame_of = getattr(route.correspondence, "position_frame", None)
    frames = {name: frame_of(name) for name, t in route.traversals.items() if t.positions is not None} if frame_of else None
    return route_blocks(route.traversals, d.splits, d.guard, d.guard_m, d.window, d.radius_m, frames)


def cut_blocks(route: Route, d: DataConfig, names: Sequence[str], split: str) -> list[Traversal]:
    """The traversals ``names`` of ``route`` cut to their block ``split`` (train | val | test |
    all): the one place that cuts."""
    traversals = [route.traversal(name) for name in names]
    blocks = split_route(route, d)
    return [t.subset(blocks[t.name][split]) for t in traversals]


def data_summary(d: DataConfig):
    """``adapt data show``: the route of ``data.*``, its traversals' blocks and ground-truth
    coverage (``adapt.data.summary``)."""
    route = build_route(d)
    return route, *summarize(route, split_route(route, d), d.database, d.queries)


def select_traversals(route: Route, d: DataConfig, split: str) -> tuple[Traversal, list[Traversal]]:
    """The database and query traversals of ``data.*``, cut to the temporal block ``split``."""
    names = [d.database, *d.queries]
    if not d.queries:
        raise ConfigError("data.queries: at least one query traversal is needed")
    if d.database in d.queries:
        raise ConfigError(f"data.queries: '{d.database}' is also data.database")
    cut = cut_blocks(route, d, names, split)
    for t in cut:
        if len(t) == 0:
            raise ConfigError(
                f"eval.split: the '{split}' block of traversal '{t.name}' is empty (data.splits={list(d.splits)}; "
                f"data.guard={d.guard} and data.guard_m={d.guard_m} drop frames near earlier blocks and near every traversal's train block)"
            )
    return cut[0], cut[1:]


def train_traversals(route, cfg: Config):
    """The train blocks of ``train.traversals`` (default: all), those in ``train.replay`` cut
    to a ``train.replay_fraction`` sample (``replay_sample``)."""
    names = cfg.train.traversals or tuple(route.traversals)
    unknown = [n for n in cfg.train.replay if n not in names]
    if unknown:
        raise ConfigError(f"train.replay: {', '.join(unknown)} not among the traversals trained on ({', '.join(names)})")
    t = cfg.train
    run = max(8, 4 * cfg.infonce.pos_window, cfg.video.clip_len * cfg.video.clip_stride)
    blocks = cut_blocks(route, cfg.data, names, "train")
    return [b.subset(replay_sample(len(b), t.replay_fraction, run)) if b.name in t.replay else b for b in blocks]


def replay_sample(n: int, fraction: float, run: int) -> np.ndarray:
    """Positions of ``fraction`` of ``n`` frames as evenly spaced runs of about ``run``
    consecutive frames: runs keep each frame's temporal positives (ids within the positive
    window) and clips, and their spread covers the whole route."""
    keep = min(n, max(run, int(np.ceil(fraction * n))))
    runs = max(1, keep // run)
    starts = np.linspace(0, n - keep // runs, runs).astype(int)
    index = np.unique(np.concatenate([np.arange(s, s + keep // runs) for s in starts]))
    return index[index < n]


def pretrain_frames(route: Route, d: DataConfig):
    """Every frame of every traversal of the corpus at ``data.root``: pretraining holds
    nothing out of its corpus (its validation world is another world), so ``data.splits``
    must say so."""
    if tuple(d.splits) != (1.0, 0.0, 0.0):
        raise ConfigError(f"data.splits: pretraining trains on every frame of the corpus; set data.splits=[1,0,0], got {list(d.splits)}")
    return TrainFrames(cut_blocks(route, d, list(route.traversals), "train"))


def build_val_world(cfg: Config) -> tuple[Route, Traversal, list[Traversal]]:
    """``pretrain.val_root``'s route (read as data.* reads the corpus) with its database and
    query traversals, all frames of each."""
    p = cfg.pretrain
    if not p.val_root:
        raise ConfigError("pretrain.val_root: required (a validation world in data.format, neither corpus nor target)")
    d = DataConfig(**{**vars(cfg.data), "root": p.val_root, "database": p.val_database, "queries": p.val_queries})
    route = build_route(d)
    database, queries = select_traversals(route, d, "all")
    return route, database, queries
