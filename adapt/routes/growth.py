"""A route that grows: one ``adapt route adapt`` from its config to a new, gated version.

Under the route's writer lock (a second adaptation of the route is refused at once): resolve
the config (continuing from the active version where it can), train in ``runs/<key>/``, gate
the trained model against the active version, keep the run's continuation state, and rename
the run dir to ``models/<v>/`` with its ``version.json``. Only then is ``active.json``
switched, and only when the gate passed (or ``promote``). A kill at any step leaves the
active version as it was; ``resume`` finishes the run that ``runs/<key>.json`` records.

Before the rename, ``runs/<key>.json`` becomes a journal entry (``publishing``: the version,
``against``: the active one, ``activate``: the decision), removed only once that decision is
carried out. So a kill between the rename and the switch is finished by the next ``route
adapt`` of the route, ``--resume`` or not: the version is made active if that was decided and
the active version is still the one it was gated against (a ``route use`` since is kept).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

from adapt.commands import build
from adapt.commands.fit import fit
from adapt.commands.loading import load, off_the_shelf
from adapt.config import Config, load_config, to_yaml
from adapt.errors import DataError
from adapt.models.portable import save_model
from adapt.routes import gate, versions
from adapt.routes.adaptation import route_config
from adapt.routes.store import RouteStore
from adapt.training.checkpoint import load_checkpoint, save_continuation
from adapt.utils.console import notice
from adapt.utils.io import atomic_write_json, read_json_object, sha1_file

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Adapted:
    version: str  # the version this command wrote, or the one that was already up to date
    dir: Path
    trained: bool  # whether it trained now
    active: str  # the active version after the command
    verdict: dict | None  # the gate's, when it ran


def grow(store: RouteStore, config_path, overrides: list[str], argv, *, from_start: bool, promote: bool, resume: bool) -> Adapted:
    with store.require().writer():
        versions.migrate(store)
        finished = complete_interrupted(store)
        current = versions.active_name(store)
        if resume and finished and not _pending_records(store):
            return Adapted(finished[-1], versions.get(store, finished[-1]).dir, False, current, None)
        parent = None if from_start or current in (None, versions.BASE) else versions.get(store, current)
        cfg, info, route = pending(store) if resume else route_config(store, config_path, overrides, parent)
        same = _version_of_key(store, info["key"]) or info.get("up_to_date")
        if same is not None:
            if same != current and same not in finished:
                notice(
                    f"{same} was adapted from this config and these traversals already, but {current} is active; `adapt route use {store.name} {same}` makes {same} active"
                )
            return Adapted(same, versions.get(store, same).dir, False, current, None)
        base_cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, init_state="", replay=()))
        versions.write_base(store, to_yaml(base_cfg), cfg.model.weights)
        against = versions.get(store, versions.active_name(store))
        log.info("adapting route '%s' (%s); evaluation: %s", store.name, ", ".join(info["traversals"]), info["evaluation"])
        record = store.runs_dir / f"{info['key']}.json"
        atomic_write_json(record, {**info, "config": to_yaml(cfg)})
        run_dir = fit(cfg, argv, route=route)
        verdict = gate.run_gate(cfg, route, load(run_dir / "model.pt"), version_model(store, against, cfg))
        name = versions.next_name(store)
        _finish_run(store, run_dir, name, info, verdict, against.name)
        activate = bool(verdict["passed"] or promote)
        # the decision, before the rename: a kill from here on is finished by the next `route adapt`
        atomic_write_json(record, {**info, "config": to_yaml(cfg), "publishing": name, "against": against.name, "activate": activate})
        store.publish(run_dir, versions.models_dir(store) / name)
        _record_parent_metrics(store, against.name, verdict)
        notice(gate.describe(verdict, name, against.name))
        if activate:
            versions.set_active(store, name)
            if not verdict["passed"]:
                notice(f"{name} made active all the same (--promote)")
        else:
            notice(f"{against.name} stays active; `adapt route use {store.name} {name}` or --promote makes {name} active")
            ensure_model(store, against.name)
        store.discard(record)
        return Adapted(name, versions.get(store, name).dir, True, versions.active_name(store), verdict)


def complete_interrupted(store: RouteStore) -> list[str]:
    """Finish what a kill after the gate left undone (under the writer lock): each journal
    entry ``runs/<key>.json`` with ``publishing`` gets its run dir renamed into place if it
    still lies in ``runs/``, then the recorded decision carried out, in one line each, and
    goes. The version is made active only while the active version is still the one it was
    gated against. The versions so finished, oldest first."""
    runs = store.runs_dir
    entries = [(p, read_json_object(p)) for p in sorted(runs.glob("*.json"), key=lambda p: p.stat().st_mtime)] if runs.is_dir() else []
    finished = []
    for record, entry in entries:
        name = entry.get("publishing")
        if not isinstance(name, str):
            continue
        target, run_dir = versions.models_dir(store) / name, runs / record.stem
        if not target.exists() and (run_dir / versions.INFO).is_file():
            store.publish(run_dir, target)
        if name not in versions.names(store) or versions.get(store, name).info().get("key") != entry.get("key"):
            log.warning("route '%s': %s names version %s, which is not there; dropping it", store.name, record, name)
            store.discard(record)
            continue
        against, active = entry.get("against"), versions.active_name(store)
        verdict = versions.get(store, name).info().get("gate") or {}
        if against in versions.names(store) and verdict.get("conditions"):
            _record_parent_metrics(store, against, verdict)
        why = "the gate passed" if verdict.get("passed") else "--promote"
        if entry.get("activate") and active == against:
            versions.set_active(store, name)
            notice(f"route '{store.name}': finished the interrupted adaptation: {name} made active ({why}; {against} was active)")
        elif entry.get("activate"):
            notice(
                f"route '{store.name}': finished the interrupted adaptation: {name} was to become active, but {active} was made active since and stays; `adapt route use {store.name} {name}` makes {name} active"
            )
        else:
            if active == against:
                ensure_model(store, against)
            notice(
                f"route '{store.name}': finished the interrupted adaptation: {name} kept, {active} stays active (the gate failed); `adapt route use {store.name} {name}` makes {name} active"
            )
        store.discard(record)
        finished.append(name)
    return finished


def _pending_records(store: RouteStore) -> list[Path]:
    """``runs/<key>.json`` of interrupted trainings (their run dir still there, no journal entry), oldest first."""
    runs = store.runs_dir
    if not runs.is_dir():
        return []
    records = [p for p in runs.glob("*.json") if (runs / p.stem).is_dir() and "publishing" not in read_json_object(p)]
    return sorted(records, key=lambda p: p.stat().st_mtime)


def pending(store: RouteStore) -> tuple[Config, dict, object]:
    """The interrupted adaptation ``--resume`` finishes: the newest ``runs/<key>.json`` whose
    run dir is still there, with the config it was started with."""
    runs = store.runs_dir
    records = _pending_records(store)
    if not records:
        raise DataError(f"route '{store.name}' has no interrupted adaptation to resume; run `adapt route adapt {store.name}`")
    info = read_json_object(records[-1])
    cfg = load_config(runs / records[-1].stem / "config.yaml")
    notice(f"resuming the adaptation of route '{store.name}' in {runs / records[-1].stem}")
    return cfg, {k: v for k, v in info.items() if k != "config"}, build.build_route(cfg.data)


def _version_of_key(store: RouteStore, key: str) -> str | None:
    return next((n for n in reversed(versions.names(store)) if versions.get(store, n).info().get("key") == key), None)


def _steps(run_dir: Path) -> int:
    """Optimiser steps the run took: the last row of its train log."""
    log_file = run_dir / "train_log.jsonl"
    lines = log_file.read_text().splitlines() if log_file.is_file() else []
    return int(json.loads(lines[-1])["global_step"]) if lines else 0


def _finish_run(store: RouteStore, run_dir: Path, name: str, info: dict, verdict: dict, against: str) -> None:
    """The run dir as a version: its continuation state kept (the resume state, several times
    model.pt with its optimiser, goes), and its ``version.json``."""
    last = run_dir / "checkpoints" / "last.pt"
    if last.is_file():
        save_continuation(run_dir / "state.pt", load_checkpoint(last, ("student", "teacher", "center")))
    parent = info.get("parent", versions.BASE)
    steps = _steps(run_dir)
    before = versions.get(store, parent).info().get("steps_total", 0) if parent in versions.names(store) else 0
    metrics = {c: r["new"] for c, r in verdict["conditions"].items() if r["new"] is not None}
    record = {
        **info,
        "version": name,
        "parent": parent,
        "gated_against": against,
        "steps": steps,
        "steps_total": before + steps,
        "created": versions.now(),
        "checkpoint_sha1": sha1_file(run_dir / "model.pt"),
        "metrics": metrics,
        "gate": verdict,
    }
    versions.write_info(run_dir, record)
    # last: a kill before this leaves the resume state, so --resume finds the training done
    # instead of training the run again from its first step
    store.discard(run_dir / "checkpoints")


def _record_parent_metrics(store: RouteStore, against: str, verdict: dict) -> None:
    """The R@1 the gate measured for the version it judged against, on conditions it had none for."""
    old = versions.get(store, against).info().get("metrics") or {}
    measured = {c: r["parent"] for c, r in verdict["conditions"].items() if r["parent"] is not None and c not in old}
    if measured:
        versions.update_info(store, against, metrics={**old, **measured})


def version_model(store: RouteStore, version: versions.Version, cfg: Config):
    """The network of ``version``: its model.pt, or for v000 without one the off-the-shelf
    model of its config (``cfg``'s where it has none)."""
    if version.model_file.is_file():
        return load(version.model_file)
    path = version.dir / "config.yaml"
    return off_the_shelf(load_config(path) if path.is_file() and path.read_text().strip() else cfg)


def ensure_model(store: RouteStore, name: str) -> Path:
    """``model.pt`` of version ``name``, written from its config for v000 (so maps and
    localisation read every version alike); under the writer lock."""
    v = versions.get(store, name)
    if not v.model_file.is_file():
        cfg = load_config(v.dir / "config.yaml")
        save_model(v.model_file, off_the_shelf(cfg), build.model_spec(cfg, cfg.model.weights))
        notice(f"{name}: model.pt written from its config (the off-the-shelf model)")
    return v.model_file
