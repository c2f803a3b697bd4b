"""Where ``make demo`` and ``make study`` start: DINO ViT-S/16, the paper's generic backbone, where
this machine can get it, else the generic ViT-S/16 made here (issue 22).

A start is one of the backbone presets, ``dino`` (``configs/backbones/dino_vits16.yaml``) or
``generic`` (``configs/backbones/generic_vits16.yaml``); its ``model.backbone`` and
``model.weights`` go before every other override of a run, so the resolved config, its hash and
its run differ between the two starts and never mix. ``auto`` is resolved once, here, into one
of the two (``python -m adapt.commands.start auto`` prints it; the Makefile passes it on), and
tables and run metadata record the resolved name, never ``auto``: a header's command reruns the
same start on any machine.

    python -m adapt.commands.start auto|dino|generic   # the start's name on stdout, one line on stderr saying why
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from adapt.config import load_config, read_overrides
from adapt.errors import ConfigError
from adapt.models.aliases import resolve_backbone
from adapt.utils.paths import checkout_root


@dataclass(frozen=True)
class Start:
    name: str
    preset: str  # the backbone preset under configs/, without .yaml
    title: str
    when: str  # when ``auto`` picks it

    @property
    def file(self) -> str:
        return f"configs/{self.preset}.yaml"

    def overrides(self) -> list[str]:
        """``model.backbone=...`` and ``model.weights=...`` of its preset."""
        model = read_overrides(Path(self.preset)).get("model", {})
        return [f"model.{key}={model[key]}" for key in ("backbone", "weights")]


STARTS = {
    "dino": Start("dino", "backbones/dino_vits16", "DINO ViT-S/16", "where the hub answers or its cache holds it"),
    "generic": Start("generic", "backbones/generic_vits16", "the generic ViT-S/16 made here", "without the hub"),
}
CHOICES = ("auto", *STARTS)


def _dino_pretrained_cfg() -> dict:
    import timm

    backbone = read_overrides(Path(STARTS["dino"].preset))["model"]["backbone"]
    return timm.models.get_pretrained_cfg(resolve_backbone(backbone)).to_dict()


def resolve_start(choice: str) -> tuple[Start, str]:
    """The start ``choice`` names and why: ``auto`` is dino when DINO ViT-S/16 is in the hub
    cache, or the hub answers and its download succeeds (so the runs that follow find it
    cached), else generic."""
    from adapt.models.weights import cached_timm_file, download_timm_file, hub_endpoint, hub_offline, hub_reachable

    if choice in STARTS:
        return STARTS[choice], f"as asked (--start {choice})"
    if choice != "auto":
        raise ConfigError(f"--start {choice!r}: expected one of {', '.join(CHOICES)}")
    pretrained = _dino_pretrained_cfg()
    if cached_timm_file(pretrained) is not None:
        return STARTS["dino"], "DINO ViT-S/16 is in the hub cache"
    if hub_reachable():
        if download_timm_file(pretrained) is not None:
            return STARTS["dino"], f"downloaded DINO ViT-S/16 from {hub_endpoint()} into the hub cache"
        return STARTS["generic"], f"{hub_endpoint()} answers but the download of DINO ViT-S/16 failed"
    why = "HF_HUB_OFFLINE is set" if hub_offline() else f"{hub_endpoint()} is unreachable"
    return STARTS["generic"], f"DINO ViT-S/16 is not in the hub cache and {why}"


def banner(start: Start, why: str) -> str:
    other = STARTS["generic" if start.name == "dino" else "dino"]
    return (
        f"start: {start.title} ({start.file}: {' '.join(start.overrides())}): {why}; --start {other.name} (make START={other.name}) starts from {other.title}"
    )


def pick_start(choice: str) -> str:
    """``choice`` resolved to a start's name, saying why on stderr when it was ``auto``."""
    start, why = resolve_start(choice)
    if choice == "auto":
        print(banner(start, why), file=sys.stderr, flush=True)
    return start.name


def resolved_argv(argv: list[str], name: str) -> list[str]:
    """``argv`` with ``--start auto`` (or ``--start=auto``) replaced by the start it resolved
    to: the command a table header names must rerun the same start."""
    out = []
    for i, arg in enumerate(argv):
        if arg == "auto" and i and argv[i - 1] == "--start":
            arg = name
        elif arg == "--start=auto":
            arg = f"--start={name}"
        out.append(arg)
    return out


def check_starts_generic(config: str | Path | None, overrides: list[str] = (), where: str = "") -> None:
    """A start replaces the generic ViT-S/16 a config starts from; any other backbone (a
    paper grid's DoRA, say) is the config's own choice and the start would mislabel it."""
    model = load_config(config, list(overrides)).model
    generic = STARTS["generic"].overrides()
    if [f"model.backbone={model.backbone}", f"model.weights={model.weights}"] != generic:
        raise ConfigError(
            f"{where or config}: --start replaces the generic ViT-S/16 ({' '.join(generic)}), but this starts from "
            f"model.backbone={model.backbone} model.weights={model.weights}"
        )


def generic_hint(backbone: str) -> str:
    """For the DINO ViT-S/16 that the dino start loads, the overrides that start from the
    generic ViT-S/16 made here instead ('' for any other backbone); its path as this working
    directory reaches it."""
    dino = read_overrides(Path(STARTS["dino"].preset))["model"]["backbone"]
    if resolve_backbone(backbone) != resolve_backbone(dino):
        return ""
    model = read_overrides(Path(STARTS["generic"].preset))["model"]
    weights, root = model["weights"], checkout_root()
    if not Path(weights).exists() and root is not None and (root / weights).exists():
        weights = str(root / weights)
    return f"; or start from the generic ViT-S/16 made here: model.backbone={model['backbone']} model.weights={weights}"


def weights_note(start: str, weights: Iterable) -> str:
    """The line under a table's title saying where its backbones started: the ``--start`` (if
    any) and the weights labels of its finished runs ('' when there is neither)."""
    labels = [w for w in dict.fromkeys(weights) if isinstance(w, str) and w]
    parts = []
    if start:
        s = STARTS[start]
        parts.append(f"Started from {s.title} (`--start {start}`: {s.file}; `make demo` and `make study` start here {s.when}).")
    if labels:
        parts.append(f"Backbone weights (column `weights` of the CSV): {', '.join(labels)}.")
    return " ".join(parts)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m adapt.commands.start", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("choice", choices=CHOICES)
    args = p.parse_args(argv)
    start, why = resolve_start(args.choice)
    print(banner(start, why), file=sys.stderr, flush=True)
    print(start.name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
