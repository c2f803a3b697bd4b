"""The code blocks of README.md and docs/*.md run as written. Each block carries a marker on the
line above it: ``<!-- readme-test: run -->`` (run here, in an empty folder outside the clone,
with ``adapt`` on PATH) or ``<!-- readme-test: skip (REASON) -->``; ```` ```text ```` blocks
(trees, layouts) and ```` ```mermaid ```` pictures are never run. A block with neither marker
fails, so no new block goes untested silently."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass

import pytest

from adapt.utils.paths import REPO_ROOT

PAGES = [REPO_ROOT / "README.md", *sorted((REPO_ROOT / "docs").glob("*.md"))]
MARKER = re.compile(r"^<!-- readme-test: (run|skip \((?P<reason>[^)]*\))) -->$")
RUNNERS = ("bash", "python")
PICTURES = ("text", "mermaid")


@dataclass(frozen=True)
class Block:
    page: str  # relative to the repository root
    line: int  # of the opening fence, 1-based
    lang: str
    code: str
    marker: str | None  # the line above the fence, when it is a marker

    @property
    def id(self) -> str:
        return f"{self.page}:{self.line}"


def blocks(text: str, page: str = "README.md") -> list[Block]:
    found, lines, i = [], text.split("\n"), 0
    while i < len(lines):
        if lines[i].startswith("```"):
            start, lang = i, lines[i][3:].strip()
            i += 1
            while i < len(lines) and lines[i].rstrip() != "```":
                i += 1
            if i == len(lines):
                raise AssertionError(f"{page}:{start + 1}: code block never closed")
            above = lines[start - 1].strip() if start else ""
            found.append(Block(page, start + 1, lang, "\n".join(lines[start + 1 : i]) + "\n", above if above.startswith("<!--") else None))
        i += 1
    return found


ALL = [b for p in PAGES for b in blocks(p.read_text(), p.relative_to(REPO_ROOT).as_posix())]
RUN = [b for b in ALL if b.marker == "<!-- readme-test: run -->"]


@pytest.mark.parametrize("block", [b for b in ALL if b.lang not in PICTURES], ids=lambda b: b.id)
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
    assert [(b.page, b.line, b.lang, b.code, b.marker) for b in got] == [
        ("README.md", 3, "bash", "echo hi\n", "<!-- readme-test: run -->"),
        ("README.md", 6, "text", "tree\n", None),
        ("README.md", 10, "python", "x\n", "<!-- readme-test: skip (no data) -->"),
    ]
    assert any(b.page == "README.md" for b in RUN), "the README runs no block at all"


@pytest.fixture
def shell_env(tmp_path) -> dict[str, str]:
    """``adapt`` on PATH as this checkout's ``python -m adapt`` (installed or not)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    shim = bin_dir / "adapt"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m adapt "$@"\n')
    shim.chmod(0o755)
    return {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}", "PYTHONPATH": str(REPO_ROOT), "OMP_NUM_THREADS": "1", "TQDM_DISABLE": "1"}


@pytest.mark.parametrize("block", RUN, ids=lambda b: b.id)
def test_run_blocks_exit_zero(block, tmp_path, shell_env):
    cwd = tmp_path / "work"
    cwd.mkdir()
    argv = ["bash", "-euo", "pipefail", "-c", block.code] if block.lang == "bash" else [sys.executable, "-c", block.code]
    done = subprocess.run(argv, cwd=cwd, env=shell_env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"{block.id} exited {done.returncode}:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
