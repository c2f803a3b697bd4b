"""The ``adapt`` command line. Every error the user can fix prints one line and exits 2."""

from __future__ import annotations

import argparse
import logging
import shlex
import sys
from pathlib import Path

from adapt.errors import AdaptError


def _config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", help="YAML config (overrides of the defaults)")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. data.window=2 eval.batch_size=16")


def _split_config(args) -> tuple[str | None, list[str]]:
    # ``adapt eval a.b=c`` without a file: the first positional is then an override
    if args.config and "=" in args.config and not Path(args.config).exists():
        return None, [args.config, *args.overrides]
    return args.config, list(args.overrides)


def cmd_config_show(args) -> int:
    from adapt.config import load_config, to_yaml

    path, overrides = _split_config(args)
    print(to_yaml(load_config(path, overrides)), end="")
    return 0


def cmd_eval(args) -> int:
    from adapt.config import load_config
    from adapt.evaluation.run import run_eval

    path, overrides = _split_config(args)
    run_dir, _ = run_eval(load_config(path, overrides), args.command_line)
    print(f"results in {run_dir}")
    return 0


def cmd_synth(args) -> int:
    from adapt.data.synth import montage, render_route

    traversals = tuple(t.strip() for t in args.traversals.split(",") if t.strip())
    size = (args.size, args.size)
    render_route(args.out, seed=args.seed, frames=args.frames, traversals=traversals, image_size=size)
    if args.montage:
        montage(args.out, args.montage)
        print(f"montage in {args.montage}")
    print(f"world in {args.out}")
    return 0


def cmd_report(args) -> int:
    from adapt.reports.tables import recall_rows, write_table

    df = recall_rows([Path(r) for r in args.runs])
    md, csv = write_table(df, args.out, shlex.join(args.command_line), args.title)
    print(md.read_text())
    print(f"tables in {md} and {csv}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="adapt", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("eval", help="evaluate a model on a route (Recall@K)")
    _config_args(p)
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("config", help="configuration tools")
    csub = p.add_subparsers(dest="config_command", required=True)
    show = csub.add_parser("show", help="print the resolved config as YAML")
    _config_args(show)
    show.set_defaults(func=cmd_config_show)

    p = sub.add_parser("synth", help="render the procedural route world")
    p.add_argument("--out", required=True, help="output folder (generic traversal format)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=300, help="frames per traversal")
    p.add_argument("--traversals", default="day,day_offset,night", help="comma-separated presets")
    p.add_argument("--size", type=int, default=224, help="square frame size in pixels")
    p.add_argument("--montage", default="", help="also write a montage PNG of the same places")
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("report", help="Recall@K table (markdown + CSV) from run directories")
    p.add_argument("runs", nargs="+", help="run directories with metrics.json")
    p.add_argument("--out", required=True, help="output path without extension")
    p.add_argument("--title", default="Off-the-shelf Recall@K")
    p.set_defaults(func=cmd_report)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    # the command as a user would retype it, recorded in run metadata and table headers
    args.command_line = ["adapt", *argv]
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        return args.func(args)
    except AdaptError as e:
        print(f"adapt: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("adapt: interrupted", file=sys.stderr)
        return 130
