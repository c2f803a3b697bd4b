"""A route's model versions: ``models/v000`` (the off-the-shelf start), ``v001``, ... and which
one is active (``models/active.json``).

A version folder holds ``model.pt`` (v000 only once it was made active: the off-the-shelf
model is rebuilt from its ``config.yaml``), ``config.yaml``, ``version.json`` (parent,
traversals seen with their fingerprints, optimiser steps, created, R@1 per condition, the
gate's verdict), the run's metrics and logs, and ``state.pt``, what a continuation starts
from. Its maps are ``maps/<version>/<T>/``. Nothing in a version is overwritten; only
``active.json`` changes, by an atomic rename, so a reader sees the old or the new version.

A route of the layout before versions (``model/``, ``maps/<T>/``) is read as version v001
(``legacy``) until a command that changes versions moves it into place (``migrate``).
A running ``Localizer`` holds a shared lock on its version's ``.hold`` file, so ``route
prune`` can tell a version in use (``in_use``) and leaves it.
"""

from __future__ import annotations

import fcntl
import os
import re
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from adapt.errors import ConfigError
from adapt.routes.store import RouteStore
from adapt.utils.console import notice
from adapt.utils.io import atomic_write_json, read_json_object, read_json_object_or_empty

VERSION = re.compile(r"v\d{3,}")
BASE = "v000"  # the off-the-shelf start
INFO = "version.json"
ACTIVE = "active.json"
HOLD = ".hold"


@dataclass(frozen=True)
class Version:
    name: str
    dir: Path  # model.pt, config.yaml, version.json
    maps_dir: Path  # one folder per mapped traversal
    legacy: bool = False  # model/ of the layout before versions

    @property
    def model_file(self) -> Path:
        return self.dir / "model.pt"

    def info(self) -> dict:
        path = self.dir / INFO
        if path.is_file():
            return read_json_object(path)
        # a legacy model/ says what it was trained on in route.json
        return read_json_object_or_empty(self.dir / "route.json")


def models_dir(store: RouteStore) -> Path:
    return store.dir / "models"


def is_legacy(store: RouteStore) -> bool:
    return (store.dir / "model").is_dir() and not (models_dir(store) / "v001").exists()


def _version(store: RouteStore, name: str) -> Version:
    return Version(name, models_dir(store) / name, store.dir / "maps" / name)


def _legacy(store: RouteStore) -> Version:
    return Version("v001", store.dir / "model", store.dir / "maps", legacy=True)


def names(store: RouteStore) -> list[str]:
    """The route's versions, oldest first."""
    if is_legacy(store):
        return ["v001"]
    folder = models_dir(store)
    found = [p.name for p in folder.iterdir() if VERSION.fullmatch(p.name) and (p / INFO).is_file()] if folder.is_dir() else []
    return sorted(found, key=lambda n: int(n[1:]))


def active_name(store: RouteStore) -> str | None:
    if is_legacy(store):
        return "v001"
    path = models_dir(store) / ACTIVE
    return read_json_object(path).get("version") if path.is_file() else None


def get(store: RouteStore, name: str | None = None) -> Version:
    """Version ``name`` (default: the active one); an unknown name fails listing the valid ones."""
    if name is None:
        name = active_name(store)
        if name is None:
            # no version yet: where today's layout would hold the model, so errors read as before
            return _legacy(store)
    if not isinstance(name, str) or not VERSION.fullmatch(name) or name not in names(store):
        raise ConfigError(f"route '{store.name}' has no version {name!r}; versions: {', '.join(names(store)) or 'none yet'}")
    return _legacy(store) if is_legacy(store) else _version(store, name)


def set_active(store: RouteStore, name: str) -> None:
    """Make ``name`` the active version: one atomic rename, under the route's writer lock."""
    get(store, name)
    atomic_write_json(models_dir(store) / ACTIVE, {"version": name, "since": now()})


def next_name(store: RouteStore) -> str:
    # every folder counts, a half-pruned one too: a name is never given twice
    folder = models_dir(store)
    taken = [int(p.name[1:]) for p in folder.iterdir() if VERSION.fullmatch(p.name)] if folder.is_dir() else []
    return f"v{max(taken, default=0) + 1:03d}"


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def write_info(folder: Path, info: dict) -> None:
    atomic_write_json(folder / INFO, info)


def update_info(store: RouteStore, name: str, **fields) -> None:
    """Add ``fields`` to a version's record (measured metrics; never its model)."""
    v = get(store, name)
    write_info(v.dir, {**v.info(), **fields})


def migrate(store: RouteStore) -> bool:
    """Move a route of the layout before versions into place (under ``store.writer()``):
    ``model/`` becomes ``models/v001`` (active), its maps ``maps/v001/<T>``, and v000 records
    the off-the-shelf start of v001's config. Renaming ``model/`` is the last step, so a kill
    before it leaves a route that still reads as before and migrates on the next command."""
    if not is_legacy(store):
        return False
    old = store.dir / "model"
    route = read_json_object_or_empty(old / "route.json")
    metrics = read_json_object_or_empty(old / "metrics.json")
    config = (old / "config.yaml").read_text() if (old / "config.yaml").is_file() else ""
    write_base(store, config, route.get("started_from", ""))
    steps = int(metrics.get("distill_steps", 0)) + int(metrics.get("retrieval_steps", 0))
    info = {"version": "v001", "parent": BASE, "traversals": route.get("traversals", {}), "steps": steps, "created": now(), "migrated": True}
    write_info(old, {**route, **info, "metrics": {}})
    maps = store.dir / "maps"
    for p in [p for p in maps.iterdir() if (p / "map.json").is_file()] if maps.is_dir() else []:
        (maps / "v001").mkdir(exist_ok=True)
        os.replace(p, maps / "v001" / p.name)
    atomic_write_json(models_dir(store) / ACTIVE, {"version": "v001", "since": now()})
    os.replace(old, models_dir(store) / "v001")
    notice(f"route '{store.name}': model/ moved to models/v001 (active), its maps to maps/v001/; v000 is the off-the-shelf start")
    return True


def write_base(store: RouteStore, config_yaml: str, started_from: str) -> Version:
    """v000, the off-the-shelf start of ``config_yaml``, where the route has none yet (active
    until a first version is promoted). No model.pt: the config rebuilds it."""
    base = _version(store, BASE)
    if (base.dir / INFO).is_file():
        return base
    staged = store.staging()
    try:
        (staged / "config.yaml").write_text(config_yaml)
        info = {"version": BASE, "parent": None, "traversals": {}, "steps": 0, "created": now(), "off_the_shelf": True, "started_from": started_from}
        write_info(staged, {**info, "metrics": {}})
        models_dir(store).mkdir(exist_ok=True)
        store.publish(staged, base.dir)
    finally:
        store.discard(staged)
    if not (models_dir(store) / ACTIVE).is_file():
        atomic_write_json(models_dir(store) / ACTIVE, {"version": BASE, "since": now()})
    return base


def hold(version: Version) -> int | None:
    """A shared lock on ``version`` for as long as the returned descriptor is open (a running
    Localizer's); None where the folder cannot be written (a read-only robot image)."""
    try:
        fd = os.open(version.dir / HOLD, os.O_RDONLY | os.O_CREAT, 0o666)
    except OSError:
        return None
    fcntl.flock(fd, fcntl.LOCK_SH)
    return fd


def release(fd: int | None) -> None:
    if fd is not None:
        os.close(fd)


def in_use(version: Version) -> bool:
    """Whether a process holds ``version`` (``hold``); reads only, never keeps a lock."""
    path = version.dir / HOLD
    if not path.is_file():
        return False
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False
