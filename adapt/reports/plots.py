"""Report figures: Recall@K curves per dataset, loss curves per training run and the
precision-recall curves of one run (PNG).

Figures are drawn on ``matplotlib.figure.Figure`` (the Agg canvas) rather than pyplot, so
report writing never touches a display or global pyplot state. matplotlib is the ``plots``
extra: every figure starts in ``new_figure``, which says how to install it when it is missing.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from adapt.errors import DataError
from adapt.evaluation.recall import recall_k
from adapt.utils.extras import require
from adapt.utils.io import atomic_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from adapt.evaluation.precision_recall import PRCurve


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.-]+", "_", text).strip("_").lower() or "all"


def new_figure(**kwargs) -> Figure:
    """A pyplot-free ``Figure(**kwargs)``."""
    return require("matplotlib.figure", "drawing report plots", "plots").Figure(**kwargs)


def _save(fig: Figure, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
    return path


def plot_recall_curves(results: pd.DataFrame, out_dir: Path, by: tuple[str, ...], lines: tuple[str, ...]) -> list[Path]:
    """One figure per value of the ``by`` labels (and query, when it has several): Recall@K
    against K, one line per value of the ``lines`` labels, mean (and +-std band) over the rest."""
    done = results[results["status"] == "done"]
    ks = sorted(k for c in done.columns if (k := recall_k(c)) is not None and done[c].notna().any())
    if done.empty or not ks:
        return []
    cols = [f"R@{k}" for k in ks]
    paths = []
    for key, sub in done.groupby(list(by), sort=False) if by else [((), done)]:
        queries = list(sub["query"].unique())
        for query in queries:
            part = sub[sub["query"] == query]
            title = " / ".join(map(str, key)) + (f" ({query})" if len(queries) > 1 or not key else "")
            fig = new_figure(figsize=(5, 3.6))
            ax = fig.add_subplot()
            for line, runs in part.groupby(list(lines), sort=False) if lines else [(("all",), part)]:
                mean = runs[cols].mean().to_numpy(float)
                ax.plot(ks, mean, marker="o", label=" / ".join(map(str, line)))
                if len(runs) > 1:
                    std = runs[cols].std(ddof=1).to_numpy(float)
                    ax.fill_between(ks, mean - std, mean + std, alpha=0.15)
            ax.set(xlabel="K", ylabel="Recall@K", title=title, xticks=ks, ylim=(0, 1.02))
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="lower right")
            paths.append(_save(fig, Path(out_dir) / f"recall_{_slug(title)}.png"))
    return paths


def read_train_log(path: Path, key: str = "step") -> pd.DataFrame:
    """The records of a train_log.jsonl (or monitor.jsonl, whose rows have ``key``
    global_step); a truncated last line (a crash mid-write) is dropped."""
    lines = Path(path).read_text().splitlines()
    records = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except ValueError:
            if n == len(lines):
                break
            raise DataError(f"{path}:{n}: not a JSON record: {line[:60]!r}") from None
        if not isinstance(rec, dict) or key not in rec:
            raise DataError(f"{path}:{n}: a record needs a '{key}' key, got {line[:60]!r}")
        records.append(rec)
    return pd.DataFrame(records)


def plot_loss_curve(log_path: Path, out_path: Path, title: str) -> Path | None:
    """Every ``loss*`` key of ``log_path`` against the step; None when the log has no loss yet."""
    log = read_train_log(log_path)
    keys = [c for c in log.columns if c.startswith("loss")]
    if log.empty or not keys:
        return None
    # the training loop's ``step`` restarts every epoch; ``global_step`` does not
    x = "global_step" if "global_step" in log else "step"
    fig = new_figure(figsize=(5, 3.6))
    ax = fig.add_subplot()
    for key in keys:
        series = log[[x, key]].dropna()
        ax.plot(series[x], series[key].astype(float), label=key, linewidth=1)
    if "stage" in log:
        for start in log[x][log["stage"] != log["stage"].shift()].iloc[1:]:
            ax.axvline(start, color="grey", linestyle=":", linewidth=1)
    ax.set(xlabel=x.replace("_", " "), ylabel="loss", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, out_path)


def plot_loss_curves(run_dirs: dict[str, Path], out_dir: Path) -> list[Path]:
    """``loss_<name>.png`` for every run directory (by name) that has a train_log.jsonl."""
    paths = []
    for name, run_dir in run_dirs.items():
        log = Path(run_dir) / "train_log.jsonl"
        if log.is_file() and (p := plot_loss_curve(log, Path(out_dir) / f"loss_{name}.png", name)):
            paths.append(p)
    return paths


def plot_pr_curves(curves: dict[str, dict[str, PRCurve]], out_path: Path, title: str) -> Path | None:
    """Precision against recall of the top-1 answers, one colour per query traversal and one
    line style per matching mode (single-frame solid, along the route dashed), AUC-PR in the
    legend; None when no traversal has a curve."""
    if not any(curves.values()):
        return None
    fig = new_figure(figsize=(5, 3.6))
    ax = fig.add_subplot()
    styles = ("-", "--", ":", "-.")
    for colour, (query, modes) in enumerate(curves.items()):
        for style, (mode, curve) in zip(styles, modes.items()):
            # a step plot from (0, first precision): precision holds until the next answer is accepted
            recall = [0.0, *curve.recall.tolist()]
            precision = [float(curve.precision[0]), *curve.precision.tolist()]
            ax.step(
                recall, precision, where="post", color=f"C{colour % 10}", linestyle=style, linewidth=1.2, label=f"{query}, {mode} (AUC-PR {curve.auc():.3f})"
            )
    ax.set(xlabel="recall (top-1 answers accepted by score)", ylabel="precision", title=title, xlim=(0, 1.02), ylim=(0, 1.02))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="lower left")
    return _save(fig, out_path)
