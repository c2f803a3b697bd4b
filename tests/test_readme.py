"""README.md's code blocks run as written. Each block carries a marker on the line above it:
``<!-- readme-test: run -->`` (run here, in an empty folder outside the clone, with ``adapt`` on
PATH) or ``<!-- readme-test: skip (REASON) -->``; ```` ```text ```` blocks (trees, layouts) are
never run. A block with neither marker fails, so no new block goes untested silently."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass

import pytest

from adapt.utils.paths import REPO_ROOT

README = REPO_ROOT / "README.md"
MARKER = re.compile(r"^<!-- readme-test: (run|skip \((?P<reason>[^)]*\))) -->$")
RUNNERS = ("bash", "python")


@dataclass(frozen=True)
class Block:
    line: int  # of the opening fence, 1-based
    lang: str
    code: str
    marker: str | None  # the line above the fence, when it is a marker

    @property
    def id(self) -> str:
        return f"README.md:{self.line}"


def blocks(text: str) -> list[Block]:
    found, lines, i = [], text.split("\n"), 0
    while i < len(lines):
        if lines[i].startswith("```"):
            start, lang = i, lines[i][3:].strip()
            i += 1
            while i < len(lines) and lines[i].rstrip() != "```":
                i += 1
            if i == len(lines):
                raise AssertionError(f"README.md:{start + 1}: code block never closed")
            above = lines[start - 1].strip() if start else ""
            found.append(Block(start + 1, lang, "\n".join(lines[start + 1:i]) + "\n", above if above.startswith("<!--") else None))
        i += 1
    return found


ALL = blocks(README.read_text())
RUN = [b for b in ALL if b.marker == "<!-- readme-test: run -->"]


@pytest.mark.parametrize("block", [b for b in ALL if b.lang != "text"], ids=lambda b: b.id)
def test_every_block_is_marked(block):
    assert block.marker, f"{block.id}: add <!-- readme-test: run --> or <!-- readme-test: skip (REASON) --> on the line above"
    m = MARKER.match(block.marker)
    assert m, f"{block.id}: malformed marker {block.marker!r}"
    if m["reason"] is not None:
        assert m["reason"].strip(), f"{block.id}: a skip says why"
    else:
        assert block.lang in RUNNERS, f"{block.id}: a run block is one of {RUNNERS}, got {block.lang!r}"


def test_markers_parse_as_meant():
    text = "a\n<!-- readme-test: run -->\n```bash\necho hi\n```\n```text\ntree\n```\n<!-- readme-test: skip (no data) -->\n```python\nx\n```\n"
    got = blocks(text)
    assert [(b.line, b.lang, b.code, b.marker) for b in got] == [
        (3, "bash", "echo hi\n", "<!-- readme-test: run -->"), (6, "text", "tree\n", None), (10, "python", "x\n", "<!-- readme-test: skip (no data) -->"),
    ]
    assert RUN, "the README runs no block at all"


@pytest.fixture
def shell_env(tmp_path) -> dict[str, str]:
    """``adapt`` on PATH as this checkout's ``python -m adapt`` (installed or not)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    shim = bin_dir / "adapt"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m adapt "$@"\n')
    shim.chmod(0o755)
    return {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}", "PYTHONPATH": str(REPO_ROOT),
            "OMP_NUM_THREADS": "1", "TQDM_DISABLE": "1"}


@pytest.mark.parametrize("block", RUN, ids=lambda b: b.id)
def test_run_blocks_exit_zero(block, tmp_path, shell_env):
    cwd = tmp_path / "work"
    cwd.mkdir()
    argv = ["bash", "-euo", "pipefail", "-c", block.code] if block.lang == "bash" else [sys.executable, "-c", block.code]
    done = subprocess.run(argv, cwd=cwd, env=shell_env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"{block.id} exited {done.returncode}:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
