"""Ablation grids: the cartesian product of labelled settings, run cell by cell, resumably.

A grid file (``configs/grids/NAME.yaml``); paths in it are relative to the file, except
``out_dir``/``report_dir`` and paths inside overrides, which (like every config path) resolve
from the working directory::

    base: ../backbones/dora_vits16.yaml   # required: the config every cell starts from
    name: table1                          # default: the file's stem
    out_dir: runs/table1                  # default runs/<name>; cell C runs in <out_dir>/<C>/
    report_dir: reports/table1            # default reports/<name>
    overrides: {eval.split: test}         # dotted overrides for every cell (applied first)
    axes:                                 # required, ordered; cells = product of all axes
      dataset:                            # an axis of labelled settings
        st_lucia:                         # setting name = its part of the cell id
          dataset: UQ St Lucia            # any other scalar key is a label
          configs: [../datasets/st_lucia.yaml]   # config files, applied as overrides in order
          overrides: {data.root: data/st_lucia}  # dotted overrides, after ``configs``
      seed: {key: seed, values: [0, 1, 2]}   # a value axis: one cell per value of ``key``
    tables:                               # paper-layout tables <report_dir>/<table>.md/.tex
      table1:
        title: Table I                    # default: the table's name
        rows: [features, adaptation]      # label keys that make a row (required)
        columns: [dataset]                # label keys that make a column group (default none)
        metrics: [R@1, R@5, R@10]         # default R@1 R@5 R@10; also AUC-PR, R@100%P,
                                          # R@99%P and any of these along the route: seq R@1
        baseline: {features: DoRA, adaptation: none}   # optional: every other row gets a column
                                          # of its R@1 difference and a paired test over queries
    plots: {by: [dataset], lines: [features, adaptation]}
    resources: {partition: gpu, gpus_per_task: 1, time: "4:00:00"}   # what a cell asks a cluster
                                          # for (adapt grid --launcher slurm): see ``resources``;
                                          # a setting may add its own ``resources`` mapping

Names of axes, settings and tables match ``[A-Za-z0-9][A-Za-z0-9_.-]*`` without ``__``; a
cell id joins one part per axis with ``__`` (a value axis contributes ``<axis><value>``, e.g.
``st_lucia__dino_none__seed0``). Every setting of an axis has the same label keys, a value axis
has one label named after the axis, no two axes share a label, and no label takes the name of
a results.csv column (``seed`` only as a value axis over ``seed``). A cell's overrides are the
backbone preset of ``adapt grid --start`` (if given), then the grid's, then each axis's in order, then those of ``adapt grid --set``, then ``name=<cell id>``
and ``out_dir=<out_dir>`` (which settings may not set). Tables pool the cells that share a row and a column group (typically
the seeds: mean +- sample std). ``plots`` defaults to one Recall@K figure per value of the
first axis's labels with one line per value of the other labelled axes' labels.

Running (``--launcher local``, the default; ``slurm`` and ``submitit`` submit the same cells
as jobs, ``launchers``): a cell is done when its metrics.json covers every query of its config and its
cell.json (written by the grid after each attempt) records the same config hash; done cells
are skipped. A failing cell gets an error.json (one-line message, traceback) and the grid goes
on; Ctrl-C records the cell in flight as interrupted and stops the grid. ``--check`` instead
builds every selected cell's model, data plan and first batch of every stage and runs one
forward pass, training nothing (``adapt.commands.check``).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from adapt.commands.grid import resources as cell_resources
from adapt.commands.start import STARTS, check_starts_generic
from adapt.config import Config, load_config, presets, read_overrides, read_yaml, to_yaml
from adapt.errors import ConfigError
from adapt.evaluation.recall import METRIC_FORMS, METRIC_NAME, recall_k
from adapt.utils.confine import NAME, NAME_MAX

_GRID_KEYS = ("base", "name", "out_dir", "report_dir", "overrides", "axes", "tables", "plots", "resources")
_TABLE_KEYS = ("title", "rows", "columns", "metrics", "baseline")
_PLOT_KEYS = ("by", "lines")
# results.csv columns that a label of the same name would shadow
_RESERVED_LABELS = {"cell", "status", "route", "query", "database", "queries", "weights", "config_hash", "git_sha", "wall_s", "error"}

RunCell = Callable[[Config, list[str]], Path]


@dataclass(frozen=True)
class Cell:
    id: str
    labels: dict[str, Any]
    sources: tuple[str, ...]  # as written in the grid: '@file' for a config file, else key=value
    overrides: tuple[str, ...]  # what load_config received
    cfg: Config
    config_hash: str
    # what the cell asks a cluster for (adapt.commands.grid.resources.check): the grid's, then
    # its settings'; not part of its config, nor of its hash
    resources: dict[str, Any] = field(default_factory=dict)

    @property
    def run_dir(self) -> Path:
        return Path(self.cfg.out_dir) / self.cfg.name


@dataclass(frozen=True)
class TableSpec:
    name: str
    title: str
    rows: tuple[str, ...]
    columns: tuple[str, ...]
    metrics: tuple[str, ...]
    # (row label, value) pairs naming the row every other row is tested against; () for none
    baseline: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class Grid:
    path: Path
    name: str
    out_dir: str
    report_dir: str
    cells: tuple[Cell, ...]
    tables: tuple[TableSpec, ...]
    plot_by: tuple[str, ...]
    plot_lines: tuple[str, ...]
    base: str = ""  # as written in the grid file
    start: str = ""  # adapt grid --start: the backbone preset before every override (adapt.commands.start)


@dataclass(frozen=True)
class Outcome:
    cell: Cell
    status: str  # planned | skipped | done | failed, or of a check: ok | failed | unchecked
    seconds: float = 0.0
    error: str = ""


# ----------------------------------------------------------------------------- schema


class _Where:
    """Error messages that name the grid file and the offending key."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, msg: str):
        raise ConfigError(f"{self.path}: {key}: {msg}")

    def mapping(self, value, key: str, allowed: tuple[str, ...] | None = None) -> dict:
        if not isinstance(value, dict):
            self.fail(key, f"expected a mapping, got {value!r}")
        for k in value if allowed else ():
            if k not in allowed:
                self.fail(f"{key}.{k}" if key else str(k), f"unknown key; valid: {', '.join(allowed)}")
        return value

    def names(self, value, key: str, known: set[str] | None = None, pattern: re.Pattern | None = None, forms: str = "") -> tuple[str, ...]:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            self.fail(key, f"expected a list of names, got {value!r}")
        for v in value:
            if known is not None and v not in known:
                self.fail(key, f"unknown label '{v}'; labels: {', '.join(sorted(known))}")
            if pattern is not None and not pattern.match(v):
                self.fail(key, f"invalid name {v!r}" + (f"; valid: {forms}" if forms else ""))
        return tuple(value)

    def resources(self, value, key: str) -> dict:
        try:
            return cell_resources.check(value, f"{key}.")
        except ConfigError as e:
            raise ConfigError(f"{self.path}: {e}") from None

    def name(self, value, key: str) -> str:
        if not isinstance(value, str) or not NAME.fullmatch(value) or len(value) > NAME_MAX or "__" in value:
            self.fail(key, f"expected a name of letters, digits, '.', '-', '_' (no '__'), got {value!r}")
        return value


def _render(value) -> str:
    # a str-typed config field takes override text verbatim; anything else is parsed as YAML
    return value if isinstance(value, str) else json.dumps(value)


def _flatten(tree: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in tree.items():
        if isinstance(v, dict):
            out += _flatten(v, f"{prefix}{k}.")
        else:
            out.append(f"{prefix}{k}={_render(v)}")
    return out


def _setting(w: _Where, key: str, raw) -> tuple[dict, list[str], list[str], dict]:
    """(labels, sources, overrides, resources) of one labelled setting."""
    raw = w.mapping(raw, key)
    labels, sources, overrides = {}, [], []
    files = raw.get("configs", [])
    files = [files] if isinstance(files, str) else files
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        w.fail(f"{key}.configs", f"expected a list of config files, got {files!r}")
    for f in files:
        path = w.path.parent / f
        if not path.is_file():
            w.fail(f"{key}.configs", f"config file not found: {path}")
        sources.append(f"@{f}")
        overrides += _flatten(read_overrides(path))
    explicit = _flatten(w.mapping(raw.get("overrides", {}), f"{key}.overrides"))
    sources += explicit
    overrides += explicit
    for k, v in raw.items():
        if k in ("configs", "overrides", "resources"):
            continue
        if isinstance(v, (dict, list)) or v is None:
            w.fail(f"{key}.{k}", f"a label must be a scalar, got {v!r} (reserved keys: configs, overrides, resources)")
        labels[k] = v
    for o in overrides:
        if o.partition("=")[0] in ("name", "out_dir"):
            w.fail(f"{key}.overrides", f"'{o}': name and out_dir are set by the grid")
    return labels, sources, overrides, w.resources(raw.get("resources", {}), f"{key}.resources")


def _axis(w: _Where, axis: str, raw) -> list[tuple[str, dict, list[str], list[str], dict]]:
    """[(id part, labels, sources, overrides, resources)] of one axis."""
    key = f"axes.{w.name(axis, 'axes')}"
    raw = w.mapping(raw, key)
    if not raw:
        w.fail(key, "an axis needs at least one setting")
    if "values" in raw:
        w.mapping(raw, key, ("key", "values"))
        target = raw.get("key")
        if not isinstance(target, str) or not target:
            w.fail(f"{key}.key", f"expected a dotted config key, got {target!r}")
        values = raw["values"]
        if not isinstance(values, list) or not values or any(isinstance(v, (dict, list)) for v in values):
            w.fail(f"{key}.values", f"expected a non-empty list of scalars, got {values!r}")
        if len(set(map(str, values))) < len(values):
            w.fail(f"{key}.values", f"duplicate values in {values!r}")
        out = []
        for v in values:
            o = f"{target}={_render(v)}"
            out.append((axis + re.sub(r"[^A-Za-z0-9.-]+", "-", str(v)), {axis: v}, [o], [o], {}))
        return out
    out, label_keys = [], None
    for name, setting in raw.items():
        labels, sources, overrides, needs = _setting(w, f"{key}.{w.name(name, key)}", setting)
        if label_keys is None:
            label_keys = set(labels)
        elif set(labels) != label_keys:
            odd = sorted(set(labels) ^ label_keys)[0]
            w.fail(f"{key}.{name}", f"label '{odd}' is not on every setting of the axis ({', '.join(sorted(label_keys))})")
        out.append((name, labels, sources, overrides, needs))
    return out


def _table(w: _Where, name: str, raw, labels: set[str]) -> TableSpec:
    key = f"tables.{w.name(name, 'tables')}"
    raw = w.mapping(raw, key, _TABLE_KEYS)
    if "rows" not in raw:
        w.fail(f"{key}.rows", "missing: name the label keys that make a row")
    rows = w.names(raw["rows"], f"{key}.rows", labels)
    columns = w.names(raw.get("columns", []), f"{key}.columns", labels)
    if not rows or set(rows) & set(columns):
        w.fail(f"{key}.rows", f"needs at least one label, none shared with columns, got {list(rows)}")
    metrics = w.names(raw.get("metrics", ["R@1", "R@5", "R@10"]), f"{key}.metrics", pattern=METRIC_NAME, forms=METRIC_FORMS)
    title = raw.get("title", name)
    if not isinstance(title, str):
        w.fail(f"{key}.title", f"expected a string, got {title!r}")
    baseline = w.mapping(raw.get("baseline", {}), f"{key}.baseline")
    for label, value in baseline.items():
        if label not in rows:
            w.fail(f"{key}.baseline.{label}", f"not a row label of the table; rows: {', '.join(rows)}")
        if isinstance(value, (dict, list)) or value is None:
            w.fail(f"{key}.baseline.{label}", f"expected a label value, got {value!r}")
    return TableSpec(name, title, rows, columns, metrics, tuple((k, str(v)) for k, v in baseline.items()))


def load_grid(path: str | Path, extra: tuple[str, ...] | list[str] = (), start: str = "") -> Grid:
    """Parse and validate a grid file and resolve every cell's config (so errors surface now).

    ``extra`` are ``a.b=c`` overrides applied to every cell after its own (``adapt grid
    --set``), e.g. to check a grid cheaply; they may not set name or out_dir. ``start``
    (``adapt grid --start``: dino or generic, ``adapt.commands.start``) puts that backbone
    preset before every other override, in place of the generic ViT-S/16 the grid's base
    starts from. ``path`` may name a shipped grid (``demo``: ``adapt.config.presets``)."""
    path = presets.resolve(path, "grid")
    extra = list(extra)
    for o in extra:
        key, sep, _ = o.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set '{o}': expected a.b=value")
        if key in ("name", "out_dir"):
            raise ConfigError(f"--set '{o}': name and out_dir are set by the grid")
    raw = read_yaml(path, "grid")
    w = _Where(path)
    raw = w.mapping(raw, "", _GRID_KEYS)
    if "base" not in raw:
        w.fail("base", "missing: name the config every cell starts from")
    base = path.parent / str(raw["base"])
    if not base.is_file():
        w.fail("base", f"config file not found: {base}")
    name = w.name(raw.get("name", path.stem), "name")
    out_dir, report_dir = str(raw.get("out_dir", f"runs/{name}")), str(raw.get("report_dir", f"reports/{name}"))
    common = _flatten(w.mapping(raw.get("overrides", {}), "overrides"))
    needs = w.resources(raw.get("resources", {}), "resources")
    if start:
        if start not in STARTS:
            raise ConfigError(f"--start {start!r}: expected one of {', '.join(STARTS)}")
        check_starts_generic(base, where=f"{path}: base {raw['base']}")
    started = STARTS[start].overrides() if start else []
    axes_raw = w.mapping(raw.get("axes", {}), "axes")
    if not axes_raw:
        w.fail("axes", "missing or empty: a grid needs at least one axis")
    axes = [(a, _axis(w, a, s)) for a, s in axes_raw.items()]
    owner: dict[str, str] = {}
    for a, settings in axes:
        seed_axis = axes_raw[a].get("key") == "seed"
        for label in settings[0][1]:
            if label in _RESERVED_LABELS or recall_k(str(label)) is not None or (label == "seed" and not seed_axis):
                w.fail(f"axes.{a}", f"label '{label}' is reserved (a results.csv column)")
            if label in owner:
                w.fail(f"axes.{a}", f"label '{label}' is already set by axis '{owner[label]}'")
            owner[label] = a
    cells = []
    for combo in itertools.product(*(s for _, s in axes)):
        cid = "__".join(part for part, *_ in combo)
        labels = {k: v for _, lab, *_ in combo for k, v in lab.items()}
        sources = [*(f"--start {start}: {o}" for o in started), *common, *(s for _, _, src, *_ in combo for s in src), *extra]
        overrides = [*started, *common, *(o for *_, ov, _ in combo for o in ov), *extra, f"name={cid}", f"out_dir={out_dir}"]
        try:
            cfg = load_config(base, overrides)
        except ConfigError as e:
            raise ConfigError(f"{path}: cell {cid}: {e}") from None
        digest = hashlib.sha1(to_yaml(cfg).encode()).hexdigest()
        cells.append(Cell(cid, labels, tuple(sources), tuple(overrides), cfg, digest, cell_resources.merge(needs, *(r for *_, r in combo))))
    tables = tuple(_table(w, t, spec, set(owner)) for t, spec in w.mapping(raw.get("tables", {}), "tables").items())
    for t in tables:
        if t.baseline and not any(all(str(c.labels.get(k)) == v for k, v in t.baseline) for c in cells):
            w.fail(f"tables.{t.name}.baseline", f"no cell has the labels {dict(t.baseline)}")
    plots = w.mapping(raw.get("plots", {}), "plots", _PLOT_KEYS)
    first = tuple(axes[0][1][0][1])
    others = tuple(k for a, s in axes[1:] if "values" not in axes_raw[a] for k in s[0][1])
    by = w.names(plots.get("by", list(first)), "plots.by", set(owner))
    lines = w.names(plots.get("lines", [k for k in others if k not in by]), "plots.lines", set(owner))
    return Grid(path, name, out_dir, report_dir, tuple(cells), tables, by, lines, str(raw["base"]), start)
