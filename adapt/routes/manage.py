"""``adapt route use`` and ``adapt route prune``: which version is active, and which go.

Both run under the route's writer lock, check every name first (``adapt.routes.versions.get``)
and change nothing on bad input. ``use`` switches ``active.json`` and then builds the maps
the new active version lacks, for the traversals the previous one had mapped. ``prune`` keeps
the newest ``keep`` versions, and never removes v000 (the off-the-shelf start, a config
only), the active version, or one that a running Localizer holds; each removal goes through
``RouteStore.discard``, inside the route's folder.
"""

from __future__ import annotations

from adapt.errors import ConfigError
from adapt.routes import versions
from adapt.routes.growth import ensure_model
from adapt.routes.mapping import _build_map, map_names
from adapt.routes.store import RouteStore
from adapt.utils.console import notice


def use_version(store: RouteStore, name: str) -> list[str]:
    """Make ``name`` active; returns the traversals whose maps were built for it now."""
    with store.require().writer():
        versions.migrate(store)
        versions.get(store, name)  # an unknown name fails here, listing the valid ones
        before = versions.active_name(store)
        ensure_model(store, name)
        versions.set_active(store, name)
        wanted = map_names(store, before) if before and before != name else []
        built = [t for t in wanted if t not in map_names(store, name)]
        for t in built:
            notice(f"map '{t}' for {name}: building it (maps belong to a version)")
            _build_map(store, t, name)
        return built


def prune(store: RouteStore, keep: int) -> tuple[list[str], list[str]]:
    """Remove all but the newest ``keep`` versions (with their maps); returns (removed, kept
    because they are in use)."""
    if isinstance(keep, bool) or not isinstance(keep, int) or keep < 1:
        raise ConfigError(f"--keep: must be an integer >= 1 (the active version always stays), got {keep!r}")
    with store.require().writer():
        versions.migrate(store)
        active = versions.active_name(store)
        adapted = [n for n in versions.names(store) if n != versions.BASE]
        old = [n for n in adapted[: max(0, len(adapted) - keep)] if n != active]
        removed, held = [], []
        for name in old:
            v = versions.get(store, name)
            if versions.in_use(v):
                held.append(name)
                continue
            # the record goes first: a kill halfway leaves a folder that lists as no version
            (v.dir / versions.INFO).unlink()
            store.discard(v.maps_dir)
            store.discard(v.dir)
            removed.append(name)
        return removed, held
