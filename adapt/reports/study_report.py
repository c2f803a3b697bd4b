"""``reports/study/README.md``: the paper's findings, the pretraining check and the schedule
curves of ``make study``, from its three grids (the validation world, the target world and
Gardens Point). The measurements and the rules that turn them into verdicts are in
``adapt.reports.study_verdicts``; this module says which comparisons make each finding and
writes the README and its figures.
"""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd

from adapt.commands.grid import Cell, Grid
from adapt.reports.plots import _save, new_figure, read_train_log
from adapt.reports.study_changes import changes_section, previous_verdicts
from adapt.reports.study_verdicts import ALPHA, MARGIN, Comparison, Finding, cells_with, finding_rows, fmt_row, measure
from adapt.utils.io import atomic_write_text

T, GP = "target", "gardens_point"
# in-context GeM is the paper's Table II baseline; the off-the-shelf GeM rows are extra rows
FINDINGS = [
    Finding(
        "in-context adaptation of the backbone improves over the generic backbone off the shelf (Table I)",
        (
            Comparison(T, ("gem_video",), ("gem_none",), "greater", "in-context GeM (temporal DINO) vs off-the-shelf GeM"),
            Comparison(GP, ("gem_video",), ("gem_none",), "greater", "in-context GeM (temporal DINO) vs off-the-shelf GeM, GP"),
        ),
    ),
    Finding(
        "frozen SALAD/CriSALAD on unadapted features underperform in-context GeM (Table II)",
        (
            Comparison(T, ("salad_frozen",), ("gem_video",), "less", "frozen SALAD vs in-context GeM"),
            Comparison(T, ("crisalad_frozen",), ("gem_video",), "less", "frozen CriSALAD vs in-context GeM"),
            Comparison(GP, ("salad_frozen",), ("gem_video",), "less", "frozen SALAD vs in-context GeM, GP"),
            Comparison(T, ("salad_frozen",), ("gem_none",), "less", "frozen SALAD vs off-the-shelf GeM", counted=False),
            Comparison(T, ("crisalad_frozen",), ("gem_none",), "less", "frozen CriSALAD vs off-the-shelf GeM", counted=False),
            Comparison(GP, ("salad_frozen",), ("gem_none",), "less", "frozen SALAD vs off-the-shelf GeM, GP", counted=False),
        ),
    ),
    Finding(
        "joint backbone + SALAD training restores and surpasses the baseline (Table II)",
        (
            Comparison(T, ("salad_joint",), ("salad_frozen",), "greater", "joint SALAD vs frozen SALAD"),
            Comparison(T, ("salad_joint",), ("gem_video",), "greater", "joint SALAD vs in-context GeM", network="student"),
            Comparison(T, ("salad_joint",), ("gem_video",), "greater", "joint SALAD vs in-context GeM", network="teacher"),
            Comparison(GP, ("salad_joint",), ("gem_video",), "greater", "joint SALAD vs in-context GeM, GP", network="student"),
            Comparison(GP, ("salad_joint",), ("gem_video",), "greater", "joint SALAD vs in-context GeM, GP", network="teacher"),
            Comparison(T, ("salad_joint",), ("gem_none",), "greater", "joint SALAD vs off-the-shelf GeM", counted=False),
            Comparison(GP, ("salad_joint",), ("gem_none",), "greater", "joint SALAD vs off-the-shelf GeM, GP", counted=False),
        ),
    ),
    Finding(
        "CriSALAD brings no gain over SALAD in single-traversal batches (Table II)",
        (Comparison(T, ("crisalad_frozen",), ("salad_frozen",), "no_gain", "frozen CriSALAD vs frozen SALAD"),),
    ),
    # the paper's finding compares pretraining on video (DoRA) with pretraining on images (DINO,
    # DINOv2); no video backbone can be pretrained here, so the study measures the in-context
    # analogue, with temporal DINO as the video recipe (DoRA's tracking is beyond its 2 hours)
    Finding(
        "in-context distillation on video clips (temporal DINO) brings no gain over distillation on single frames (DINO)",
        (Comparison(T, ("gem_video",), ("gem_image",), "no_gain", "in-context GeM, temporal DINO vs DINO distillation"),),
    ),
]
# the bar for the generic checkpoint, off the shelf, against random init
PRETRAIN_BAR = {"day_offset": 0.15, "night": 0.10}
CURVES = {"in-context GeM": ("gem_video",), "frozen SALAD": ("salad_frozen",), "joint SALAD": ("salad_joint",)}


def _schedule(grid: Grid) -> str:
    cfg = next(c.cfg for c in grid.cells if c.cfg.train.regime != "none")
    t = cfg.train
    return f"{t.epochs} epochs of {t.steps_per_epoch} steps (head stage {t.head_epochs} epochs), lr {cfg.optim.lr:g} per 256 at lr_batch {cfg.optim.lr_batch}, ±{cfg.infonce.pos_window} positives"


def _checkpoint_line(grid: Grid) -> str:
    model = next(c.cfg.model for c in grid.cells if c.cfg.model.weights != "none")
    if model.weights in ("auto", "timm"):
        return f"`{model.backbone}`, timm's pretrained weights through the Hugging Face hub cache (model.weights={model.weights})"
    weights = Path(model.weights)
    card = weights.with_suffix(".md")
    sha = re.search(r"sha256[^`]*`([0-9a-f]{64})`", card.read_text()) if card.is_file() else None
    return f"`{weights}`" + (f" (sha256 `{sha.group(1)}`, model card `{card}`)" if sha else " (no model card found)")


def pretrain_check(grids: dict[str, Grid]) -> list[str]:
    lines = ["| world | query | generic R@1 | random init R@1 | chance R@1 (band) | ΔR@1 [95% CI] | bar | met |", "|---|---|---|---|---|---|---|---|"]
    for key, world, a, b in (
        ("val", "validation (seed 501)", ("gem_none",), ("gem_random",)),
        (T, "target (seed 0)", ("gem_none",), ("gem_random",)),
        (GP, "Gardens Point", ("gem_none",), ("gem_random",)),
    ):
        grid = grids.get(key)
        if grid is None:
            continue
        for q in dict.fromkeys(q for c in grid.cells for q in c.cfg.data.queries):
            m = measure(grid, a, b, q)
            if m is None:
                continue
            bar = PRETRAIN_BAR.get(q)
            met = "-" if bar is None or key != T else ("yes" if m["delta"] >= bar else "no")
            lo, hi = m["ci"]
            lines.append(
                f"| {world} | {q} | {m['r1_a']:.3f} | {m['r1_b']:.3f} | {m['chance']:.3f} ({m['band']:.3f}) | "
                f"{m['delta']:+.3f} [{lo:+.3f}, {hi:+.3f}] | {'-' if bar is None else f'+{bar:.2f}'} | {met} |"
            )
    return lines


def _seed(cell: Cell) -> int:
    return int(cell.cfg.seed)


def monitor_curves(grid: Grid, settings: dict[str, tuple[str, ...]], metric: str = "R@1") -> pd.DataFrame:
    """(setting, query, global_step, mean, std) of ``metric`` over the seeds' monitor.jsonl."""
    rows = []
    for label, parts in settings.items():
        for cell in cells_with(grid, parts):
            path = cell.run_dir / "monitor.jsonl"
            if not path.is_file():
                continue
            log = read_train_log(path, key="global_step")
            for col in (c for c in log.columns if c.startswith(f"{metric}/")):
                for step, value in zip(log["global_step"], log[col]):
                    rows.append((label, col.split("/")[-1], int(step), float(value), _seed(cell)))
    df = pd.DataFrame(rows, columns=["setting", "query", "global_step", "value", "seed"])
    if df.empty:
        return df
    return df.groupby(["setting", "query", "global_step"])["value"].agg(["mean", "std"]).reset_index()


def plot_curves(curves: pd.DataFrame, out_path, title: str, ylabel: str = "R@1 (mean over seeds)"):
    """One panel per query traversal, one line (with a ±std band) per setting."""
    if curves.empty:
        return None
    queries = list(dict.fromkeys(curves["query"]))
    fig = new_figure(figsize=(5 * len(queries), 3.8))
    for i, q in enumerate(queries):
        ax = fig.add_subplot(1, len(queries), i + 1)
        for j, (setting, g) in enumerate(curves[curves["query"] == q].groupby("setting", sort=False)):
            ax.plot(g["global_step"], g["mean"], marker="o", markersize=3, color=f"C{j}", label=setting)
            if g["std"].notna().any():
                ax.fill_between(g["global_step"], g["mean"] - g["std"].fillna(0), g["mean"] + g["std"].fillna(0), color=f"C{j}", alpha=0.15)
        ax.set(xlabel="optimiser step", ylabel=ylabel, title=f"{title}: {q}", ylim=(0, 1.02))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, out_path)


def plot_losses(grid: Grid, settings: dict[str, tuple[str, ...]], out_path, title: str, window: int = 16):
    """Every setting's total loss against the step (seed 0, running mean over ``window`` steps)."""
    fig = new_figure(figsize=(6, 3.8))
    ax = fig.add_subplot()
    drawn = False
    for j, (label, parts) in enumerate(settings.items()):
        cells = [c for c in cells_with(grid, parts) if (c.run_dir / "train_log.jsonl").is_file()]
        if not cells:
            continue
        log = read_train_log(cells[0].run_dir / "train_log.jsonl")
        loss = log["loss"].astype(float)
        ax.plot(log["global_step"], loss / loss.iloc[:window].mean(), color=f"C{j}", alpha=0.25, linewidth=0.8)
        smooth = loss.rolling(window, min_periods=1).mean()
        ax.plot(log["global_step"], smooth / loss.iloc[:window].mean(), color=f"C{j}", label=label)
        drawn = True
    if not drawn:
        return None
    ax.set(xlabel="optimiser step", ylabel="loss / mean of its first steps", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, out_path)


def write_study_report(grids: dict[str, Grid], out_dir: Path, command: str) -> Path:
    """The README and its figures under ``out_dir``; ``grids`` maps val / target / gardens_point
    to the loaded grids (a missing one leaves its rows out)."""
    out_dir = Path(out_dir)
    previous = previous_verdicts(out_dir / "README.md")
    rows, overalls = finding_rows(FINDINGS, grids)
    figures = []
    if "val" in grids:
        figures.append(("val_curves.png", plot_curves(monitor_curves(grids["val"], CURVES), out_dir / "val_curves.png", "validation world")))
        figures.append(("val_losses.png", plot_losses(grids["val"], CURVES, out_dir / "val_losses.png", "validation world: training loss")))
    if T in grids:
        figures.append(("target_curves.png", plot_curves(monitor_curves(grids[T], CURVES), out_dir / "target_curves.png", "target world")))
    lines = [
        f"<!-- Generated by `{command}`; do not edit by hand. -->",
        "# What reproduces: the paper's findings on this project's grids",
        "",
        f"Generated by `{command}` (the last step of `make study`) from the grids' run directories; do not edit by hand.",
        "",
    ]
    if T in grids:
        lines += [
            f"- generic backbone: {_checkpoint_line(grids[T])}",
            f"- schedule of every in-context cell: {_schedule(grids[T])}, chosen on the validation world (below), never on the target or Gardens Point",
        ]
    for key, grid in grids.items():
        lines.append(f"- grid `{key}`: `{grid.path}`, {len(grid.cells)} cells, tables in `{grid.report_dir}/`")
    lines += ["", "## Verdicts", "", "| # | the paper's finding | verdict here |", "|---|---|---|"]
    lines += [f"| {n} | {f.text} | {v} |" for n, (f, v) in enumerate(zip(FINDINGS, overalls), 1)]
    lines += ["", *changes_section(previous, [f.text for f in FINDINGS], overalls, rows)]
    lines += [
        "## Measurements",
        "",
        "Per comparison and query traversal: R@1 of A and of B (means over seeds and queries); the chance R@1 of",
        "the queries (random retrieval) and, in brackets, the upper end of its 95 % range; ΔR@1 = A - B with its 95 %",
        "interval, whose null holds the seeds' spread and the correlation of neighbouring queries",
        "(`adapt.evaluation.stats.paired_effect`); the one-sided p of the finding's claim, raw and Holm-adjusted over",
        "every counted row; the minimum detectable effect at 80 % power (one-sided, 0.025); the expectation; the",
        "retrieval steps of A / B; seeds of A + B x queries (effective independent queries); the verdict.",
        "`network`: the network evaluated (student, or the EMA teacher's backbone with the student's head), shared by",
        "both sides or A / B. Extra rows are measured but count for no verdict; rows whose sides both lie in the",
        "chance band are `at chance` and count for none either.",
        "",
        "| # | grid | A vs B | network | query | R@1 A | R@1 B | chance R@1 (band) | ΔR@1 [95% CI] | p | p Holm | MDE | expect | ret. steps | runs x queries (eff.) | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *[fmt_row(r) for r in rows],
        "",
        "## The generic backbone against random init, off the shelf (GeM)",
        "",
        "The pretraining check: the bar is the issue's (+0.15 R@1 on day_offset, +0.10 on night, on the target world).",
        "",
        *pretrain_check(grids),
        "",
        "## Curves",
        "",
    ]
    for name, path in figures:
        if path is not None:
            lines.append(f"![{name}]({name})")
    lines += [
        "",
        "`val_curves.png` and `val_losses.png`: the validation world's in-context runs on 1.5 times the target's schedule",
        "(seed 0), read to choose the target's schedule. `target_curves.png`: R@1 of the evaluated network against the",
        "optimiser step on the target's test blocks, mean ± std over seeds (reported only: nothing is selected from it).",
        "",
        "## How a measurement becomes a verdict",
        "",
        f"Fixed before the runs: two-sided α = {ALPHA}, so each one-sided test is at {ALPHA / 2} (a bound outside the 95 %",
        f"interval), and the margin δ = {MARGIN}, the smallest R@1 difference the paper calls a gain (joint DoRA + SALAD is",
        '"best on all three adapted datasets" in its Table I, St Lucia included, where it leads in-context GeM by',
        "0.301 - 0.287 = +0.014). A comparison is reproduced when its claim's Holm-adjusted p is below 0.025, not",
        "reproduced when its counter test's is, and inconclusive otherwise:",
        "",
        "| the paper found A ... B | claim (H0 rejected: reproduced) | counter (H0 rejected: not reproduced) |",
        "|---|---|---|",
        "| better than | ΔR@1 <= 0 | ΔR@1 >= +δ: any gain is smaller than a gain |",
        "| worse than | ΔR@1 >= 0 | ΔR@1 <= -δ |",
        "| no better than (no gain) | ΔR@1 >= +δ: non-superiority | ΔR@1 <= +δ: A gains more than δ |",
        "",
        "A finding is reproduced when every counted comparison of it is, not reproduced when none is and at least one",
        "is not reproduced, at chance when none is counted, and inconclusive otherwise. An MDE above the observed |ΔR@1|",
        "says that the comparison could not have come out significant at an effect of its own size.",
    ]
    path = out_dir / "README.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
