"""``adapt route adapt``: joint in-context adaptation on every traversal of a route, no labels.

Route defaults (each applies only where the user's CONFIG and overrides leave the key unset):
``train.regime=joint``, ``head.name=salad``, and a positive window of the frames within
``POSITIVE_SECONDS`` of each other at the route's lowest frame rate (``infonce.pos_window``, also
``data.window`` so the split guard and index matching use it). The data keys
(``data.format``, ``data.root``, ``train.traversals``) and the run location are the route's.

Training runs in ``runs/<key>/`` (key: the resolved config and the traversals' fingerprints),
so an interrupted adaptation resumes; when it finishes the run dir becomes ``model/``, with
``route.json`` saying what it was trained on.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from pathlib import Path

from adapt.commands import build
from adapt.commands.fit import fit
from adapt.commands.loading import load
from adapt.config import Config, load_config, read_overrides, to_yaml
from adapt.data.formats import route as dataset
from adapt.data.traversal import Route
from adapt.errors import ConfigError, DataError
from adapt.models.adapted import AdaptedModel
from adapt.routes.store import RouteStore
from adapt.training.plan import TrainFrames
from adapt.utils.confine import NAME
from adapt.utils.console import notice
from adapt.utils.io import atomic_write_json, read_json_object, sha1_file

log = logging.getLogger(__name__)

POSITIVE_SECONDS = 1.0
ROUTE_DEFAULTS = {"train.regime": "joint", "head.name": "salad"}
ROUTE_KEYS = ("data.format", "data.root", "train.traversals", "name", "out_dir")


def _keys(tree: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in tree.items():
        out |= _keys(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}"}
    return out


def _yaml_list(names: list[str]) -> str:
    """A flow list of quoted names, so a name such as 0.10 stays a string."""
    return "[" + ", ".join(f"'{n}'" for n in names) + "]"


def user_keys(config_path: str | None, overrides: list[str]) -> set[str]:
    """Dotted keys the user set, in the YAML file (with its ``_base_`` chain) or overrides."""
    keys = _keys(read_overrides(Path(config_path))) if config_path else set()
    return keys | {o.partition("=")[0] for o in overrides}


def positive_window(store: RouteStore, names: list[str]) -> int | None:
    """Frames within ~POSITIVE_SECONDS at the lowest frame rate (at least 1); None when a
    traversal has no clock to tell."""
    rates = [store.meta(n).get("frame_rate_hz") for n in names]
    if any(r is None for r in rates):
        return None
    return max(1, int(POSITIVE_SECONDS * min(rates) + 0.5))


def fit_batches(store: RouteStore, cfg, given: set[str], route: Route):
    """``cfg`` with the per-step batches that the user left unset shrunk to what the train
    blocks of ``route`` (``cfg.data``'s) fill (short recordings cannot fill the defaults), said
    in one line. A batch the user set stays, and fails as it would anywhere else."""
    stages = build.stages_for(cfg)
    t = cfg.train
    ret, dist = build.largest_batches(cfg, TrainFrames(build.train_traversals(route, cfg)))
    changes = {}
    # one pair is no contrast: below two the sampler's own error says why
    if any(s.retrieval for s in stages) and "train.batch_ret" not in given and 2 <= ret < t.batch_ret:
        changes["batch_ret"] = ret
    if any(s.distill for s in stages) and "train.batch_dist" not in given and 1 <= dist < t.batch_dist:
        changes["batch_dist"] = dist
    if not changes:
        return cfg
    said = ", ".join(f"train.{k} {getattr(t, k)} -> {v}" for k, v in changes.items())
    notice(f"route '{store.name}' is short: {said} (the most its train blocks fill per step; set them to override)")
    return dataclasses.replace(cfg, train=dataclasses.replace(t, **changes))


def route_config(store: RouteStore, config_path: str | None, overrides: list[str]) -> tuple[Config, dict, Route]:
    """(resolved config, what route.json records, the route it reads) for adapting ``store``."""
    names = store.require().traversal_names()
    if not names:
        raise DataError(f"route '{store.name}' has no traversals; add one with `adapt route ingest SOURCE --route {store.name}`")
    given = user_keys(config_path, overrides)
    fixed = sorted(k for k in given if k in ROUTE_KEYS)
    if fixed:
        raise ConfigError(f"{', '.join(fixed)}: set by `adapt route adapt` (the route's traversals and folder)")
    defaults = dict(ROUTE_DEFAULTS)
    k = positive_window(store, names)
    if k is not None:
        defaults.update({"infonce.pos_window": k, "data.window": k})
    else:
        log.info("a traversal has no clock: keeping the configured infonce.pos_window")
    single = len(names) == 1
    if single:
        defaults["data.database"], queries = f"{names[0]}.even", [f"{names[0]}.odd"]
    else:
        defaults["data.database"], queries = names[0], names[1:]
    defaults["data.queries"] = _yaml_list(queries)
    forced = {
        "data.format": dataset.FORMAT,
        "data.root": str(store.dir.resolve()),
        "train.traversals": _yaml_list(names),
        "out_dir": str(store.runs_dir.resolve()),
        "name": "pending",  # becomes the run key, a hash of everything else
    }
    route_overrides = [f"{key}={v}" for key, v in defaults.items() if key not in given] + [f"{key}={v}" for key, v in forced.items()]
    cfg = load_config(config_path, route_overrides + list(overrides))
    route = build.build_route(cfg.data)
    cfg = fit_batches(store, cfg, given, route)
    fingerprints = {n: store.meta(n).get("fingerprint", "") for n in names}
    key = hashlib.sha1((to_yaml(cfg) + json.dumps(fingerprints, sort_keys=True)).encode()).hexdigest()[:12]
    cfg = dataclasses.replace(cfg, name=key)
    evaluation = (
        f"self-check: odd vs even frames of the held-out '{cfg.eval.split}' block of '{names[0]}' (no second traversal)"
        if single
        else f"{', '.join(cfg.data.queries)} against {cfg.data.database} ('{cfg.eval.split}' blocks)"
    )
    info = {"route": store.name, "key": key, "traversals": fingerprints, "pos_window": cfg.infonce.pos_window, "evaluation": evaluation}
    return cfg, info, route


def adapt_route(store: RouteStore, config_path: str | None = None, overrides: list[str] = (), argv: list[str] | None = None) -> tuple[Path, bool]:
    """Adapt the route's model; returns (model dir, whether it was trained now)."""
    cfg, info, route = route_config(store, config_path, list(overrides))
    with store.writer():
        done = store.model_dir / "route.json"
        if done.is_file() and read_json_object(done).get("key") == info["key"]:
            return store.model_dir, False
        log.info("adapting route '%s' (%s); evaluation: %s", store.name, ", ".join(info["traversals"]), info["evaluation"])
        run_dir = fit(cfg, argv, route=route)
        info["checkpoint_sha1"] = sha1_file(run_dir / "model.pt")
        atomic_write_json(run_dir / "route.json", info)
        # the resume state (optimiser, teacher, DINO head) is several times model.pt and is of
        # no use once the run has finished
        store.discard(run_dir / "checkpoints")
        store.publish(run_dir, store.model_dir, replace=True)
        return store.model_dir, True


def load_adapted(store: RouteStore, device: str = "cpu") -> tuple[Config, AdaptedModel, str]:
    """(config, adapted model, sha1 of model.pt): the model is rebuilt from model.pt alone,
    never from the backbone checkpoint it started from."""
    path = store.model_file()
    cfg = load_config(store.model_dir / "config.yaml")
    model = load(path, device=device)
    return cfg, model, model.checkpoint_sha1


def export_source(spec: str, routes_root: str | Path = "routes"):
    """What ``adapt export`` converts: a run dir, else a route's name under ``routes_root``
    (its adapted model)."""
    from adapt.commands.export import Source, plain, run_source

    if Path(spec).is_dir():
        return run_source(spec)
    if not NAME.fullmatch(spec):
        raise DataError(f"{spec}: no such run directory (and not a route name)")
    store = RouteStore(Path(routes_root), spec).require()
    cfg, adapted, sha = load_adapted(store)
    return Source("route", spec, store.dir, cfg, plain(adapted), sha)
