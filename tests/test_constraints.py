"""constraints.txt pins every package pyproject.toml asks for, at a version its range allows:
`make demo` and `make test` install through it, so a dependency added without `make lock`
would install at whatever the index has that day."""

from __future__ import annotations

import re
import tomllib

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from adapt.utils.paths import REPO_ROOT


def pins() -> dict[str, str]:
    out = {}
    for line in (REPO_ROOT / "constraints.txt").read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        match = re.fullmatch(r"([A-Za-z0-9_.\-]+)==([^\s;]+)", line.strip())
        assert match, f"constraints.txt: {line!r} is no name==version pin"
        out[canonicalize_name(match[1])] = match[2]
    return out


def test_every_requirement_is_pinned_within_its_range():
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
    wanted = list(project["dependencies"]) + [r for extra in project["optional-dependencies"].values() for r in extra]
    pinned = pins()
    for text in wanted:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        if name == canonicalize_name(project["name"]):
            continue  # the extras that name other extras
        assert name in pinned, f"{req.name} is in pyproject.toml but not in constraints.txt: run `make lock`"
        assert req.specifier.contains(pinned[name], prereleases=True), f"constraints.txt pins {req.name}=={pinned[name]}, outside {req.specifier}"
