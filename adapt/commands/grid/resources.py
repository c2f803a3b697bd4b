"""What a grid cell asks a cluster for: ``resources`` in the grid file (for every cell, then per
setting of an axis), then ``adapt grid --resources KEY=VALUE``; the later wins key by key.

Keys (all optional)::

    resources:
      partition: gpu          # SLURM partition (default: the cluster's default partition)
      nodes: 1                # nodes per cell
      tasks_per_node: 4       # processes per node: the DDP ranks (torchrun's nproc_per_node)
      gpus_per_task: 1        # 0 (CPU) or 1: one GPU per rank
      cpus_per_task: 8        # CPU cores per rank (default: the partition's)
      mem: 64G                # per node; a number is GB, or with a unit K/M/G/T
      time: "4:00:00"         # limit: minutes, or [D-]H:MM:SS, MM:SS, D-H[:MM]; default 60
      account: vision         # --account
      qos: normal             # --qos
      sbatch: {constraint: a100, exclusive: true}   # further sbatch flags, as --KEY=VALUE
      setup: ["module load cuda/12.4"]              # shell lines before the job starts

A cell of more than one rank (``nodes * tasks_per_node > 1``) trains through DDP, each rank one
process of the job; the ranks of a node see all of its GPUs (``--gpus-per-node``) and take the
one of their local rank, as under torchrun. None of these keys changes a cell's config or its
hash: where a cell ran never changes what it computes.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields
from typing import Any

from adapt.errors import ConfigError

DEFAULT_TIME_MIN = 60
# submitit's default: the job gets USR2 this long before its limit, to requeue in time
SIGNAL_DELAY_S = 90

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.:-]*")
_FLAG = re.compile(r"[a-z][a-z0-9_-]*")
_MEM = re.compile(r"(?i)^\s*(\d+(?:\.\d+)?)\s*([KMGT])?B?\s*$")
_UNIT_GB = {"K": 1 / 1024**2, "M": 1 / 1024, "G": 1.0, "T": 1024.0}


@dataclass(frozen=True)
class Resources:
    partition: str = ""
    nodes: int = 1
    tasks_per_node: int = 1
    gpus_per_task: int = 0
    cpus_per_task: int = 0  # 0: the partition's default
    mem_gb: float = 0.0  # 0: the partition's default
    time_min: int = DEFAULT_TIME_MIN
    account: str = ""
    qos: str = ""
    sbatch: tuple[tuple[str, Any], ...] = ()
    setup: tuple[str, ...] = ()

    @property
    def ranks(self) -> int:
        return self.nodes * self.tasks_per_node


KEYS = ("partition", "nodes", "tasks_per_node", "gpus_per_task", "cpus_per_task", "mem", "time", "account", "qos", "sbatch", "setup")


def _positive(key: str, value, where: str, zero: bool = False) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < (0 if zero else 1):
        raise ConfigError(f"{where}{key}: expected an integer >= {0 if zero else 1}, got {value!r}")
    return value


def parse_time(value, where: str = "") -> int:
    """A SLURM time limit in whole minutes: an integer of minutes, or MM:SS, H:MM:SS, D-H,
    D-H:MM, D-H:MM:SS (sbatch's forms)."""
    if isinstance(value, int) and not isinstance(value, bool) and value >= 1:
        return value
    text = str(value).strip() if isinstance(value, str) else ""
    m = re.fullmatch(r"(?:(\d+)-)?(\d+)(?::(\d+))?(?::(\d+))?", text)
    if not m:
        raise ConfigError(f"{where}time: expected minutes or [D-]H:MM:SS, got {value!r}")
    days, a, b, c = (int(g) if g is not None else None for g in m.groups())
    if days is not None:  # D-H, D-H:MM, D-H:MM:SS
        seconds = days * 86400 + a * 3600 + (b or 0) * 60 + (c or 0)
    elif c is not None:  # H:MM:SS
        seconds = a * 3600 + b * 60 + c
    elif b is not None:  # MM:SS
        seconds = a * 60 + b
    else:  # minutes
        seconds = a * 60
    if seconds < 1:
        raise ConfigError(f"{where}time: must be at least a second, got {value!r}")
    return max(1, math.ceil(seconds / 60))


def parse_mem(value, where: str = "") -> float:
    """Memory per node in GB: a number (GB) or a string with a unit, e.g. 64G, 500M."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
        return float(value)
    m = _MEM.match(value) if isinstance(value, str) else None
    if not m or float(m[1]) <= 0:
        raise ConfigError(f"{where}mem: expected GB or a size such as 64G or 500M, got {value!r}")
    return float(m[1]) * _UNIT_GB[(m[2] or "G").upper()]


def check(raw, where: str = "resources.") -> dict[str, Any]:
    """``raw`` (a grid file's ``resources`` mapping) validated, each value in its normal form;
    errors name ``where`` and the key."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{where.rstrip('.')}: expected a mapping of {', '.join(KEYS)}, got {raw!r}")
    out: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in KEYS:
            raise ConfigError(f"{where}{key}: unknown key; valid: {', '.join(KEYS)}")
        if key in ("partition", "account", "qos"):
            if not isinstance(value, str) or not _NAME.fullmatch(value):
                raise ConfigError(f"{where}{key}: expected a name, got {value!r}")
            out[key] = value
        elif key in ("nodes", "tasks_per_node", "cpus_per_task"):
            out[key] = _positive(key, value, where)
        elif key == "gpus_per_task":
            if _positive(key, value, where, zero=True) > 1:
                raise ConfigError(f"{where}gpus_per_task: a rank trains on one GPU; for {value} GPUs set tasks_per_node: {value}, gpus_per_task: 1")
            out[key] = value
        elif key == "mem":
            out[key] = parse_mem(value, where)
        elif key == "time":
            out[key] = parse_time(value, where)
        elif key == "sbatch":
            if not isinstance(value, dict):
                raise ConfigError(f"{where}sbatch: expected a mapping of sbatch flags to values, got {value!r}")
            for flag, v in value.items():
                if not isinstance(flag, str) or not _FLAG.fullmatch(flag):
                    raise ConfigError(f"{where}sbatch.{flag}: expected a long sbatch flag without its dashes, e.g. constraint")
                if isinstance(v, (dict, list)) or v is None or v is False:
                    raise ConfigError(f"{where}sbatch.{flag}: expected a value or true, got {v!r}")
            out[key] = dict(value)
        else:  # setup
            if not isinstance(value, list) or not all(isinstance(s, str) for s in value):
                raise ConfigError(f"{where}setup: expected a list of shell lines, got {value!r}")
            out[key] = list(value)
    return out


def parse_assignments(items) -> dict[str, Any]:
    """``adapt grid --resources KEY=VALUE ...`` as a checked mapping (``sbatch.FLAG=VALUE`` for a
    flag, ``setup=LINE`` adds one line)."""
    import yaml

    raw: dict[str, Any] = {}
    for item in items or ():
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--resources '{item}': expected KEY=VALUE (keys: {', '.join(KEYS)})")
        if key.startswith("sbatch."):
            raw.setdefault("sbatch", {})[key[len("sbatch.") :]] = text or True
            continue
        if key == "setup":
            raw.setdefault("setup", []).append(text)
            continue
        if key in ("partition", "account", "qos", "time", "mem"):
            raw[key] = int(text) if key == "time" and text.isdigit() else text
        else:
            try:
                raw[key] = yaml.safe_load(text)
            except yaml.YAMLError:
                raw[key] = text
    return check(raw, "--resources ")


def merge(*layers: dict[str, Any]) -> dict[str, Any]:
    """Later layers win key by key; ``sbatch`` flags merge flag by flag, ``setup`` lines add up."""
    out: dict[str, Any] = {}
    for layer in layers:
        for key, value in layer.items():
            if key == "sbatch":
                out[key] = {**out.get(key, {}), **value}
            elif key == "setup":
                out[key] = [*out.get(key, []), *value]
            else:
                out[key] = value
    return out


def resolve(checked: dict[str, Any]) -> Resources:
    """The ``Resources`` of a checked mapping (``check``, ``merge``)."""
    names = {f.name for f in fields(Resources)}
    values = {k: v for k, v in checked.items() if k in names}
    if "mem" in checked:
        values["mem_gb"] = checked["mem"]
    if "time" in checked:
        values["time_min"] = checked["time"]
    values["sbatch"] = tuple(sorted(checked.get("sbatch", {}).items()))
    values["setup"] = tuple(checked.get("setup", ()))
    return Resources(**values)


def _mem_flag(gb: float) -> str:
    return f"{int(gb)}GB" if gb == int(gb) else f"{math.ceil(gb * 1024)}MB"


def slurm_parameters(r: Resources, job_name: str) -> dict[str, Any]:
    """``submitit.SlurmExecutor.update_parameters`` of one cell: sbatch's own names. GPUs go by
    node (``--gpus-per-node``), so every rank of a node sees them all, as under torchrun."""
    p: dict[str, Any] = {
        "job_name": job_name,
        "time": r.time_min,
        "nodes": r.nodes,
        "ntasks_per_node": r.tasks_per_node,
        # USR2 before the limit, so that the job checkpoints and requeues in time; a short limit
        # gets it after a quarter of its time instead
        "signal_delay_s": min(SIGNAL_DELAY_S, max(10, r.time_min * 15)),
    }
    if r.partition:
        p["partition"] = r.partition
    if r.gpus_per_task:
        p["gpus_per_node"] = r.gpus_per_task * r.tasks_per_node
    if r.cpus_per_task:
        p["cpus_per_task"] = r.cpus_per_task
    if r.mem_gb:
        p["mem"] = _mem_flag(r.mem_gb)
    if r.account:
        p["account"] = r.account
    if r.qos:
        p["qos"] = r.qos
    if r.sbatch:
        p["additional_parameters"] = dict(r.sbatch)
    if r.setup:
        p["setup"] = list(r.setup)
    return p


def local_parameters(r: Resources) -> dict[str, Any]:
    """``submitit.LocalExecutor.update_parameters`` of one cell: this machine has one node, and
    no partition, account or queue."""
    if r.nodes != 1:
        raise ConfigError(f"resources nodes={r.nodes}: --launcher submitit runs cells on this machine, one node")
    p: dict[str, Any] = {"timeout_min": r.time_min, "tasks_per_node": r.tasks_per_node, "signal_delay_s": min(SIGNAL_DELAY_S, max(10, r.time_min * 15))}
    if r.gpus_per_task:
        p["gpus_per_node"] = r.gpus_per_task * r.tasks_per_node
    if r.setup:
        p["setup"] = list(r.setup)
    return p
