"""README.md and docs/*.md hold together: every relative link reaches a file (and a heading, where
it names one), the README stays a short entry for its readers, and docs/architecture.md's picture
of the layers is the one the code draws today."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from adapt.utils.layers import ARCHITECTURE, drawn
from adapt.utils.paths import REPO_ROOT

README = REPO_ROOT / "README.md"
PAGES = [README, *sorted((REPO_ROOT / "docs").glob("*.md"))]
README_MAX_LINES = 230
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.M | re.S)


def prose(page: Path) -> str:
    """The page without its code blocks, whose ``#`` comments and brackets are not markdown."""
    return FENCE.sub("", page.read_text())


def anchor(heading: str) -> str:
    """GitHub's id of a heading: lower case, punctuation dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    return {anchor(m[1]) for m in re.finditer(r"^#+ (.*)$", prose(page), re.M)}


def links(page: Path) -> list[str]:
    return [t for t in LINK.findall(prose(page)) if not re.match(r"[a-z]+:", t)]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(REPO_ROOT).as_posix())
def test_every_relative_link_resolves(page):
    broken = []
    for target in links(page):
        path, _, fragment = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        if not file.exists():
            broken.append(f"{target}: no such file")
        elif fragment and file.suffix == ".md" and fragment not in anchors(file):
            broken.append(f"{target}: no such heading in {file.relative_to(REPO_ROOT)}")
    assert not broken, f"{page.relative_to(REPO_ROOT)}: " + "; ".join(broken)


def test_the_link_check_reads_what_github_does(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("## 7. Export for the robot\n\n[a](p.md#7-export-for-the-robot) [b](https://x.org)\n```bash\n# not a heading [c](gone.md)\n```\n")
    assert links(page) == ["p.md#7-export-for-the-robot"] and anchors(page) == {"7-export-for-the-robot"}


def test_the_readme_stays_short():
    lines = len(README.read_text().splitlines())
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines: move detail into docs/ (at most {README_MAX_LINES})"


def test_the_readme_links_every_page_of_docs():
    linked = {(README.parent / t.partition("#")[0]).resolve() for t in links(README)}
    assert set(PAGES[1:]) <= linked, {p.name for p in PAGES[1:]} - {p.name for p in linked}


def test_the_architecture_picture_is_drawn_from_todays_code():
    text = ARCHITECTURE.read_text()
    assert drawn(text) == text, "docs/architecture.md is stale: run `make architecture`"
