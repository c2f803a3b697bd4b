"""What changed against the report a new study report replaces: its verdicts, read from that
report's own table before it is overwritten, and what decided each verdict now.

A regenerated report must say where its verdicts moved (issue 22): a reader of the old one
would otherwise take the new one for a confirmation.
"""

from __future__ import annotations

import re
from pathlib import Path

from adapt.reports.study_verdicts import fmt_p

_ROW = re.compile(r"^\| (\d+) \| (.+) \| ([a-z ]+) \|$")


def previous_verdicts(readme: Path) -> dict[int, tuple[str, str]]:
    """finding number -> (its text, its verdict) in the Verdicts table of ``readme``; empty when
    there is no previous report or it has no such table."""
    if not Path(readme).is_file():
        return {}
    out, inside = {}, False
    for line in Path(readme).read_text().splitlines():
        if line.startswith("## "):
            inside = line == "## Verdicts"
            continue
        if inside and (m := _ROW.match(line)):
            out[int(m[1])] = (m[2], m[3])
    return out


def decided_by(rows: list[dict], finding: int, verdict: str) -> str:
    """The counted comparisons of ``finding`` whose verdict is ``verdict`` (the finding's own),
    or what kept it inconclusive."""
    counted = [r for r in rows if r["finding"] == finding and r["counted"]]

    def name(r: dict) -> str:
        p = r["p_holm"] if r["verdict"] == "reproduced" else r["p_counter_holm"]
        return f"{r['comparison']} on {r['query']} (ΔR@1 {r['delta']:+.3f}, p Holm {fmt_p(p)})"

    if not counted:
        return "every comparison at chance"
    decisive = [r for r in counted if r["verdict"] == verdict]
    if verdict in ("reproduced", "not reproduced"):
        return "; ".join(name(r) for r in decisive)
    split = [r for r in counted if r["verdict"] != "inconclusive"]
    if split:
        return "split: " + "; ".join(f"{name(r)} {r['verdict']}" for r in split)
    return f"none of its {len(counted)} counted comparisons is decisive (largest MDE {max(r['mde'] for r in counted):.3f})"


def changes_section(previous: dict[int, tuple[str, str]], texts: list[str], overalls: list[str], rows: list[dict]) -> list[str]:
    """The report's section on its verdicts against the previous report's."""
    lines = ["## Verdicts against the report this one replaced", ""]
    if not previous:
        return lines + ["No previous report: nothing to compare.", ""]
    moved = [n for n, v in enumerate(overalls, 1) if n in previous and previous[n][1] != v]
    lines += [
        f"{len(moved)} of {len(overalls)} verdicts changed. The previous verdicts came from the report this command "
        "overwrote, under the rules it was made with; what decided each verdict now is read from the measurements below.",
        "",
        "| # | before | now | what decided it now |",
        "|---|---|---|---|",
    ]
    for n, (text, v) in enumerate(zip(texts, overalls), 1):
        before = previous.get(n, ("", "-"))
        renamed = f" (was: {before[0]})" if before[0] and before[0] != text else ""
        lines.append(f"| {n} | {before[1]}{renamed} | {v} | {decided_by(rows, n, v)} |")
    return lines + [""]
