"""The import rule: every arrow points down the layers, and only the top layers see the config.

Every ``import`` of every module under ``adapt/`` is read from its source (those inside
functions too: a late import is still an arrow), so a new upward import fails here with the
file, the line and both layers named.
"""

import ast
from pathlib import Path

import pytest

from adapt.utils.paths import REPO_ROOT

PACKAGE = REPO_ROOT / "adapt"

# bottom to top; a module may import its own layer and the ones below it
LAYERS = {
    "errors": 0, "utils": 0,
    "data": 1, "augment": 1, "world": 1,
    "models": 2, "losses": 2, "deploy": 2,
    "training": 3, "evaluation": 3, "visualization": 3,
    "config": 4,
    "recipes": 5,
    "routes": 6,
    "cli": 7, "__main__": 7,
}
# the layers that may import the config schema
SEE_CONFIG = {"config", "recipes", "routes", "cli", "__main__"}


def imports(path: Path):
    """(line, module) of every absolute import of an ``adapt`` module in ``path``."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names if a.name.startswith("adapt."))
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "adapt":
                # `from adapt import x` imports the submodule x (or a root attribute)
                yield from ((node.lineno, f"adapt.{a.name}") for a in node.names)
            elif node.module.startswith("adapt."):
                yield node.lineno, node.module


def layer_of(path: Path) -> str:
    return path.relative_to(PACKAGE).with_suffix("").parts[0]


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if p != PACKAGE / "__init__.py")


def test_every_module_has_a_layer():
    # a new top-level folder must be placed in LAYERS, or the rule below would skip it
    assert {layer_of(p) for p in MODULES} <= set(LAYERS), {layer_of(p) for p in MODULES} - set(LAYERS)


def test_no_relative_imports():
    # the rule reads absolute names only: a relative import would slip past it
    relative = [f"{p}:{n.lineno}" for p in MODULES for n in ast.walk(ast.parse(p.read_text())) if isinstance(n, ast.ImportFrom) and n.level]
    assert not relative


def violations(path: Path, mine: str) -> list[str]:
    """The imports of ``path``, a module of layer ``mine``, that break the rule."""
    wrong = []
    for line, module in imports(path):
        theirs = module.split(".")[1]
        if theirs not in LAYERS:
            continue  # a root attribute such as adapt.__version__
        if LAYERS[theirs] > LAYERS[mine]:
            wrong.append(f"{path}:{line}: {mine} (layer {LAYERS[mine]}) imports {module} (layer {LAYERS[theirs]})")
        elif theirs == "config" and mine not in SEE_CONFIG:
            wrong.append(f"{path}:{line}: {mine} imports the config schema ({module})")
    return wrong


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_arrows_point_down(path):
    wrong = violations(path, layer_of(path))
    assert not wrong, "\n".join(wrong)


def test_the_rule_catches_upward_and_config_imports(tmp_path):
    # the checker itself, on late imports inside a function
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from adapt.config import load_config\n    from adapt.recipes import build\n    import adapt.utils.io\n")
    found = violations(bad, "training")
    assert len(found) == 2 and "imports adapt.config (layer 4)" in found[0] and "imports adapt.recipes (layer 5)" in found[1]
    # the same imports are fine one layer up, where recipes may read the config
    assert violations(bad, "recipes") == []
