"""Off-the-shelf Recall@K: one frozen backbone, several parameter-free heads, one table, and
the same backbone at random init as the contrast rows (``--random-init``; "none" to skip).
``--start`` swaps the config's generic ViT-S/16 for DINO ViT-S/16 (``adapt.commands.start``).

    python experiments/offtheshelf.py configs/demo.yaml [--start auto|dino|generic] --heads cls,mean,gem --random-init gem --out reports/demo/offtheshelf
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from adapt.cli import main as adapt_main
from adapt.commands.start import CHOICES, STARTS, check_starts_generic, pick_start, resolved_argv, weights_note
from adapt.config import load_config
from adapt.errors import AdaptError
from adapt.reports.tables import recall_rows, write_table


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config")
    p.add_argument("overrides", nargs="*")
    p.add_argument("--heads", default="cls,mean,gem")
    p.add_argument("--random-init", default="gem", help="heads also evaluated on the random-init backbone (model.weights=none), or 'none'")
    p.add_argument("--out", default="reports/demo/offtheshelf")
    p.add_argument(
        "--start",
        choices=CHOICES,
        default=None,
        help="start from dino (DINO ViT-S/16), generic (the ViT-S/16 made here) or auto (dino where this machine can get it) in place of the config's generic ViT-S/16",
    )
    args = p.parse_args()
    start = pick_start(args.start) if args.start else ""
    if start:
        check_starts_generic(args.config, args.overrides)
    # the start goes before the user's overrides: theirs, and the random-init rows' none, still win
    first = STARTS[start].overrides() if start else []
    out_dir = Path(load_config(args.config, [*first, *args.overrides]).out_dir)
    random_heads = [] if args.random_init == "none" else args.random_init.split(",")
    jobs = [(f"offtheshelf_{h}", h, []) for h in args.heads.split(",")]
    jobs += [(f"offtheshelf_random_{h}", h, ["model.weights=none"]) for h in random_heads]
    runs = []
    for name, head, extra in jobs:
        rc = adapt_main(["eval", args.config, *first, *args.overrides, *extra, f"head.name={head}", f"name={name}", "--overwrite"])
        if rc:
            return rc
        runs.append(out_dir / name)
    command = shlex.join(["python", "experiments/offtheshelf.py", *resolved_argv(sys.argv[1:], start)])
    rows = recall_rows(runs)
    md, csv = write_table(rows, args.out, command, "Off-the-shelf Recall@K", note=weights_note(start, rows["weights"]))
    print(md.read_text())
    print(f"tables in {md} and {csv}")
    return 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except AdaptError as e:
        print(f"offtheshelf.py: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
