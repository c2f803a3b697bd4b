"""The import rule, in one place: the layer of every top-level module of ``adapt`` and the
layers that may read the config. ``tests/test_layers.py`` checks every import and every
package docstring against it; ``python -m adapt.utils.layers`` (``make architecture``) draws
it, with each package's docstring, into docs/architecture.md. Layer 0: it reads the sources
of the modules it places and imports none of them, so the rule does not depend on the code it
rules."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

from adapt.utils.paths import REPO_ROOT

PACKAGE = Path(__file__).resolve().parents[1]

# bottom to top; a module may import its own layer and the ones below it. ``__init__`` is the
# public façade (adapt.load, adapt.Localizer), above everything it re-exports
LAYERS = {
    "errors": 0,
    "utils": 0,
    "version": 0,
    "data": 1,
    "augment": 1,
    "synth": 1,
    "models": 2,
    "losses": 2,
    "deploy": 2,
    "training": 3,
    "evaluation": 3,
    "visualization": 3,
    "config": 4,
    "commands": 5,
    "reports": 5,
    "inspect": 5,
    "routes": 6,
    "cli": 7,
    "__main__": 7,
    "__init__": 7,
}
# the layers that may import the config schema
SEE_CONFIG = {"config", "commands", "inspect", "routes", "cli", "__main__"}

ARCHITECTURE = REPO_ROOT / "docs" / "architecture.md"
BEGIN = "<!-- drawn by `make architecture` from adapt/utils/layers.py and the package docstrings: edit those, not this block -->"
END = "<!-- end of the drawn block -->"


def source_of(name: str) -> Path:
    """The file or package folder of the top-level module ``name``."""
    folder = PACKAGE / name
    return folder if (folder / "__init__.py").is_file() else PACKAGE / f"{name}.py"


def docstring(path: Path) -> str:
    """The docstring of a module file or a package folder, read from its source."""
    source = path / "__init__.py" if path.is_dir() else path
    return ast.get_docstring(ast.parse(source.read_text(), str(source))) or ""


def summary(path: Path) -> str:
    """The docstring's first sentence, on one line, in markdown."""
    text = " ".join(docstring(path).split()).replace("``", "`")
    return re.split(r"(?<=\.)\s", text, maxsplit=1)[0]


def subpackages(package: Path) -> list[Path]:
    return sorted(p for p in package.iterdir() if (p / "__init__.py").is_file())


def entry(path: Path, depth: int) -> list[str]:
    """One list line for a module or package (its modules named), then its sub-packages'."""
    name = path.relative_to(PACKAGE).as_posix()
    if not path.is_dir():
        return [f"{'  ' * depth}- `{'adapt/' if name == '__init__.py' else ''}{name}`: {summary(path)}"]
    if "pkgutil.iter_modules" in (path / "__init__.py").read_text(encoding="utf-8"):
        # a registry folder imports every module it holds: naming them here would make adding
        # one (a head, a method, a runtime) an edit of this picture too, not just its own file
        modules = "every module imported at start, each registering its entries by name"
    else:
        modules = ", ".join(p.stem for p in sorted(path.glob("*.py")) if p.name != "__init__.py")
    line = f"{'  ' * depth}- `{name}/` ({modules}): {summary(path)}"
    return [line, *(sub for p in subpackages(path) for sub in entry(p, depth + 1))]


def node(name: str) -> str:
    label = "adapt/__init__.py" if name == "__init__" else f"{name}/" if source_of(name).is_dir() else f"{name}.py"
    return f'{name.strip("_")}["{label}"]'


def render() -> str:
    """The drawn block: the layers as a graph, bottom to top, then each layer's modules."""
    layers = sorted(set(LAYERS.values()))
    members = {n: sorted(k for k, v in LAYERS.items() if v == n) for n in layers}
    # top to bottom as edges go: each layer above the layers it imports, layer 0 at the bottom
    graph = ["```mermaid", "flowchart TB"]
    for n in reversed(layers):
        graph += [f'  subgraph layer{n}["layer {n}"]', *(f"    {node(m)}" for m in members[n]), "  end"]
    graph += [f"  layer{n} --> layer{n - 1}" for n in reversed(layers[1:])]
    graph += ["  classDef seesconfig fill:#fde2c8", f"  class {','.join(sorted(m.strip('_') for m in SEE_CONFIG))} seesconfig", "```"]
    listing = []
    for n in layers:
        listing += ["", f"### Layer {n}", ""]
        listing += [line for m in members[n] for line in entry(source_of(m), 0)]
    return "\n".join([BEGIN, "", *graph, *listing, "", END])


def drawn(text: str) -> str:
    """``text`` with its drawn block replaced by what the code says today."""
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        raise SystemExit(f"{ARCHITECTURE}: the markers of the drawn block are missing")
    return text[:start] + render() + text[end + len(END) :]


def main() -> None:
    ARCHITECTURE.write_text(drawn(ARCHITECTURE.read_text()))
    print(f"drew the layers into {ARCHITECTURE}", file=sys.stderr)


if __name__ == "__main__":
    main()
