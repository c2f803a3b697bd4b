"""``adapt route adapt``: joint in-context adaptation on a route's traversals, no labels; each
run writes a new version (``adapt.routes.versions``), which the gate (``adapt.routes.gate``)
makes active only if it is no worse than the version it would replace.

Route defaults (each applies only where the user's CONFIG and overrides leave the key unset):
``train.regime=joint``, ``head.name=salad``, and a positive window of the frames within
``POSITIVE_SECONDS`` of each other at the route's lowest frame rate (``infonce.pos_window``, also
``data.window`` so the split guard and index matching use it). The data keys
(``data.format``, ``data.root``, ``train.traversals``) and the run location are the route's.

Continuing (the default once the active version has a ``state.pt`` and the route has a
traversal it has not seen): the run starts from that state (``train.init_state``: student,
EMA teacher, DINO head and centre, retrieval head), trains on the new traversals plus a
``train.replay_fraction`` sample of the seen ones (``train.replay``), for
``train.continue_fraction`` of ``train.epochs`` unless the user sets them. ``--from-start``
(and a route whose active version is v000) trains every traversal from the start weights.

Training runs in ``runs/<key>/`` (key: the resolved config and the traversals' fingerprints;
``runs/<key>.json`` says what it will become), so an interrupted adaptation resumes, and
``--resume`` finishes it whatever was ingested since. Its run dir becomes ``models/<v>/``
only after training and the gate, so a killed run never becomes a version, let alone the
active one (``adapt.routes.growth``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
from pathlib import Path

from adapt.commands import build
from adapt.commands.loading import load
from adapt.config import Config, load_config, read_overrides, to_yaml
from adapt.data.formats import route as dataset
from adapt.data.traversal import Route
from adapt.errors import ConfigError, DataError
from adapt.models.adapted import AdaptedModel
from adapt.routes import versions
from adapt.routes.store import RouteStore
from adapt.routes.versions import Version
from adapt.training.plan import TrainFrames
from adapt.utils.confine import NAME
from adapt.utils.console import notice

log = logging.getLogger(__name__)

POSITIVE_SECONDS = 1.0
ROUTE_DEFAULTS = {"train.regime": "joint", "head.name": "salad"}
ROUTE_KEYS = ("data.format", "data.root", "train.traversals", "train.init_state", "train.replay", "name", "out_dir")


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


def continuation(store: RouteStore, parent: Version | None, names: list[str], fingerprints: dict) -> dict:
    """What continuing from ``parent`` sets: {} to start afresh (no parent, or one without a
    state to continue from); else the state, the replayed traversals and the new ones."""
    if parent is None:
        return {}
    if not (parent.dir / "state.pt").is_file():
        notice(f"{parent.name} has no continuation state (state.pt): adapting route '{store.name}' from the start weights")
        return {}
    seen = parent.info().get("traversals") or {}
    new = [n for n in names if seen.get(n) != fingerprints[n]]
    return {"parent": parent.name, "state": str((parent.dir / "state.pt").resolve()), "replay": [n for n in names if n not in new], "new": new}


def route_config(store: RouteStore, config_path: str | None, overrides: list[str], parent: Version | None = None) -> tuple[Config, dict, Route]:
    """(resolved config, what version.json records, the route it reads) for adapting ``store``,
    continuing from ``parent`` where it can (``continuation``)."""
    names = store.require().traversal_names()
    if not names:
        raise DataError(f"route '{store.name}' has no traversals; add one with `adapt route ingest SOURCE --route {store.name}`")
    given = user_keys(config_path, overrides)
    fixed = sorted(k for k in given if k in ROUTE_KEYS)
    if fixed:
        raise ConfigError(f"{', '.join(fixed)}: set by `adapt route adapt` (the route's traversals and folder)")
    fingerprints = {n: store.meta(n).get("fingerprint", "") for n in names}
    cont = continuation(store, parent, names, fingerprints)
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
    if cont.get("new"):
        forced.update({"train.init_state": cont["state"], "train.replay": _yaml_list(cont["replay"])})
    route_overrides = [f"{key}={v}" for key, v in defaults.items() if key not in given] + [f"{key}={v}" for key, v in forced.items()]
    cfg = load_config(config_path, route_overrides + list(overrides))
    if cont.get("new") and "train.epochs" not in given:
        t = cfg.train
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(t, epochs=max(1, math.ceil(t.epochs * t.continue_fraction))))
    route = build.build_route(cfg.data)
    cfg = fit_batches(store, cfg, given, route)
    key = hashlib.sha1((to_yaml(cfg) + json.dumps(fingerprints, sort_keys=True)).encode()).hexdigest()[:12]
    cfg = dataclasses.replace(cfg, name=key)
    evaluation = (
        f"self-check: odd vs even frames of the held-out '{cfg.eval.split}' block of '{names[0]}' (no second traversal)"
        if single
        else f"{', '.join(cfg.data.queries)} against {cfg.data.database} ('{cfg.eval.split}' blocks)"
    )
    info = {"route": store.name, "key": key, "traversals": fingerprints, "pos_window": cfg.infonce.pos_window, "evaluation": evaluation}
    info["parent"] = cont["parent"] if cont.get("new") else versions.BASE
    info["new_traversals"] = cont.get("new", names)
    if cont and not cont["new"]:
        info["up_to_date"] = cont["parent"]
    return cfg, info, route


def adapt_route(
    store: RouteStore,
    config_path: str | None = None,
    overrides: list[str] = (),
    argv: list[str] | None = None,
    *,
    from_start: bool = False,
    promote: bool = False,
    resume: bool = False,
):
    """Adapt the route into a new version and gate it (``adapt.routes.growth.Adapted``)."""
    from adapt.routes.growth import grow

    return grow(store, config_path, list(overrides), argv, from_start=from_start, promote=promote, resume=resume)


def load_adapted(store: RouteStore, device: str = "cpu", version: str | None = None) -> tuple[Config, AdaptedModel, str]:
    """(config, adapted model, sha1 of model.pt) of ``version`` (default: the active one): the
    model is rebuilt from model.pt alone, never from the backbone checkpoint it started from."""
    path = store.model_file(version)
    cfg = load_config(path.parent / "config.yaml")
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
