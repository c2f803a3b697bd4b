"""The import rule: every arrow points down the layers, and only the top layers see the config.

Every ``import`` of every module under ``adapt/`` is read from its source (those inside
functions too: a late import is still an arrow), so a new upward import fails here with the
file, the line and both layers named. The rule itself is ``adapt.utils.layers``, which
docs/architecture.md is drawn from; the package docstrings that state it are read against it
too, so no docstring tells a reader another rule.
"""

import ast
import re
from pathlib import Path

import pytest

from adapt.utils.layers import LAYERS, PACKAGE, SEE_CONFIG, docstring, source_of


def imports(path: Path):
    """(line, module) of every absolute import of an ``adapt`` module in ``path``."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names if a.name == "adapt" or a.name.startswith("adapt."))
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "adapt":
                # `from adapt import x` imports the module x, or else an attribute of the façade
                yield from ((node.lineno, f"adapt.{a.name}" if source_of(a.name).exists() else "adapt") for a in node.names)
            elif node.module.startswith("adapt."):
                yield node.lineno, node.module


def layer_of(path: Path) -> str:
    return path.relative_to(PACKAGE).with_suffix("").parts[0]


MODULES = sorted(PACKAGE.rglob("*.py"))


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
        theirs = module.split(".")[1] if "." in module else "__init__"
        if theirs not in LAYERS:
            wrong.append(f"{path}:{line}: {mine} imports {module}, which has no layer")
        elif LAYERS[theirs] > LAYERS[mine]:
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
    bad.write_text(
        "def f():\n    from adapt.config import load_config\n    from adapt.commands import build\n    import adapt.utils.io\n"
        "    from adapt import __version__\n    from adapt.version import __version__\n"
    )
    found = violations(bad, "training")
    assert len(found) == 3 and "imports adapt.config (layer 4)" in found[0] and "imports adapt.commands (layer 5)" in found[1]
    # the version has its own module: reaching it through the façade is an upward arrow
    assert "imports adapt (layer 7)" in found[2]
    # one layer up the commands may read the config, but the façade is still above them
    assert [w.split(": ", 1)[1] for w in violations(bad, "commands")] == ["commands (layer 5) imports adapt (layer 7)"]


# what a package docstring says of the rule: its layer, the packages beside it, what it may import
STATED_LAYER = re.compile(r"\b[Ll]ayer (\d+)\b")
BESIDE = re.compile(r"\bbeside ((?:``adapt\.\w+``(?:, | and |, and )?)+)")
MAY_IMPORT = re.compile(r"\b[Mm]ay import (.*?)(?:;|\.(?:\s|$))")
NAMED = re.compile(r"``adapt\.(\w+)")
PACKAGES = sorted(p for p in PACKAGE.rglob("__init__.py") if p.parent != PACKAGE)


def misstatements(text: str, mine: str) -> list[str]:
    """What ``text``, the docstring of a package of layer ``mine`` on one line, says against LAYERS."""
    layer = LAYERS[mine]
    wrong = [f"says layer {n}, LAYERS has {layer}" for n in map(int, STATED_LAYER.findall(text)) if n != layer]
    for clause in BESIDE.findall(text):
        wrong += [f"says it is beside adapt.{n} (layer {LAYERS[n]})" for n in NAMED.findall(clause) if LAYERS[n] != layer]
    for clause in MAY_IMPORT.findall(text):
        wrong += [f"says it may import adapt.{n} (layer {LAYERS[n]})" for n in NAMED.findall(clause) if LAYERS[n] > layer]
    return wrong


@pytest.mark.parametrize("init", PACKAGES, ids=lambda p: str(p.parent.relative_to(PACKAGE)))
def test_package_docstrings_state_the_rule_as_layers_does(init):
    package = init.parent
    mine = layer_of(init)
    text = " ".join(docstring(package).split())
    # a top-level package says where it sits, so a reader of its docstring needs no other file
    assert package.parent != PACKAGE or STATED_LAYER.search(text), f"{init}: the docstring states no layer (LAYERS: {LAYERS[mine]})"
    wrong = misstatements(text, mine)
    if "never the config" in text:
        wrong += [
            f"says never the config, but {p}:{line} imports {m}"
            for p in sorted(package.rglob("*.py"))
            for line, m in imports(p)
            if m.startswith("adapt.config")
        ]
    assert not wrong, f"{init}: " + "; ".join(wrong)


def test_the_config_names_the_layers_that_see_it():
    said = re.search(r"Only ((?:``adapt\.\w+``(?:, | and )?)+) import this package", " ".join(docstring(source_of("config")).split()))
    assert said, "adapt/config/__init__.py no longer says who imports it"
    # __main__ only runs cli, so the docstring need not name it
    assert set(NAMED.findall(said[1])) == SEE_CONFIG - {"__main__"}


def test_the_docstring_check_catches_a_wrong_layer():
    text = "Layer 3, beside ``adapt.data`` and ``adapt.models``: may import those and ``adapt.commands``; never ``adapt.cli``."
    assert misstatements(text, "losses") == [
        "says layer 3, LAYERS has 2",
        "says it is beside adapt.data (layer 1)",
        "says it may import adapt.commands (layer 5)",
    ]
