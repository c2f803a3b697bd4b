"""Where a route lives on disk (``ROOT/NAME/``, ROOT = ``routes`` unless ``--root``):

    traversals/<T>/frames/000000.jpg ...   one ingested recording each, generic traversal format
    traversals/<T>/poses.csv | timestamps.csv
    traversals/<T>/meta.json               source, topic, time range, sampling, fingerprint
    models/v000/ v001/ ... active.json     model versions (``adapt.routes.versions``)
    maps/<version>/<T>/index.faiss, frames.csv, map.json
    runs/<key>/                            fit's run dir while adapting (resumable)
    .staging/                              traversals and maps being written

Every traversal and map is written under ``.staging`` and renamed into place, so a reader
never sees half of one. A command that writes holds the route's lock (``writer``), which also
clears what a killed command left in ``.staging``. Names are single folder names
(``check_name``) and nothing is replaced or deleted outside ``ROOT/NAME/``.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from adapt.data.formats.route import read_meta
from adapt.errors import DataError
from adapt.utils.confine import check_name, remove_tree, replace_folder
from adapt.utils.io import temp_dir
from adapt.utils.lock import exclusive

DEFAULT_ROOT = "routes"


def safe_name(stem: str) -> str:
    """A traversal name from a file name: letters, digits, '.', '_' and '-' only."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._-") or "traversal"


@dataclass(frozen=True)
class RouteStore:
    root: Path
    name: str

    def __post_init__(self):
        check_name(self.name, "route name")
        object.__setattr__(self, "root", Path(self.root))

    @property
    def dir(self) -> Path:
        return self.root / self.name

    @property
    def traversals_dir(self) -> Path:
        return self.dir / "traversals"

    @property
    def model_dir(self) -> Path:
        """The active version's folder (``model/`` on a route of the layout before versions)."""
        from adapt.routes import versions

        return versions.get(self).dir

    @property
    def maps_dir(self) -> Path:
        """The active version's maps, one folder per traversal."""
        from adapt.routes import versions

        return versions.get(self).maps_dir

    @property
    def runs_dir(self) -> Path:
        return self.dir / "runs"

    def require(self) -> RouteStore:
        """This store, or an error listing the routes that do exist under the root."""
        if not self.traversals_dir.is_dir():
            others = sorted(p.name for p in self.root.iterdir() if (p / "traversals").is_dir()) if self.root.is_dir() else []
            listed = ", ".join(others) or "none"
            raise DataError(
                f"no route '{self.name}' under {self.root}/ (routes there: {listed}); create it with `adapt route ingest SOURCE --route {self.name}`"
            )
        return self

    def traversal_names(self) -> list[str]:
        """Ingested traversals, oldest first (the first is the default database)."""
        if not self.traversals_dir.is_dir():
            return []
        folders = [p for p in self.traversals_dir.iterdir() if p.is_dir() and not p.name.startswith(".")]
        return [p.name for p in sorted(folders, key=lambda p: (read_meta(p).get("ingested", ""), p.name))]

    def traversal_dir(self, name: str) -> Path:
        folder = self.traversals_dir / name
        if not (folder / "frames").is_dir():
            raise DataError(f"route '{self.name}' has no traversal '{name}'; traversals: {', '.join(self.traversal_names()) or 'none'}")
        return folder

    def meta(self, name: str) -> dict:
        return read_meta(self.traversal_dir(name))

    def find_fingerprint(self, fingerprint: str) -> str | None:
        return next((n for n in self.traversal_names() if self.meta(n).get("fingerprint") == fingerprint), None)

    def utm_zone(self) -> int | None:
        """The UTM zone of the route's GPS traversals, so a new one is projected alike."""
        for n in self.traversal_names():
            zone = (self.meta(n).get("positions") or {}).get("utm_zone")
            if zone is not None:
                return int(zone)
        return None

    def free_name(self, stem: str) -> str:
        base = safe_name(stem)
        taken = set(self.traversal_names())
        name, i = base, 2
        while name in taken:
            name, i = f"{base}-{i}", i + 1
        return name

    @contextlib.contextmanager
    def writer(self) -> Iterator[RouteStore]:
        """Hold the route's lock for a writing command; first drop the staging folders a
        killed command left (no other writer can be using them now)."""
        with exclusive(self.dir):
            stale = self.dir / ".staging"
            for p in sorted(stale.iterdir()) if stale.is_dir() else []:
                self.discard(p)
            yield self

    def staging(self) -> Path:
        (self.dir / ".staging").mkdir(parents=True, exist_ok=True)
        return temp_dir(self.dir / ".staging")

    def discard(self, path: Path) -> None:
        """Delete ``path`` (a staged folder, a finished run's resume state), never outside the route."""
        remove_tree(path, self.dir)

    def publish(self, staged: Path, target: Path, replace: bool = False) -> None:
        """Rename ``staged`` to ``target`` (an existing one is swapped out first when ``replace``);
        both must lie inside the route's folder."""
        if target.exists() and not replace:
            raise DataError(f"{target} already exists")
        replace_folder(staged, target, self.dir, self.staging())

    def model_file(self, version: str | None = None) -> Path:
        """``model.pt`` of ``version`` (default: the active one)."""
        from adapt.routes import versions

        v = versions.get(self, version)
        if not v.model_file.is_file():
            raise DataError(f"route '{self.name}' has no adapted model yet ({v.name} holds none); run `adapt route adapt {self.name}`")
        return v.model_file
