"""Off-the-shelf Recall@K: one frozen backbone, several parameter-free heads, one table, and
the same backbone at random init as the contrast rows (``--random-init``; "none" to skip).

    python experiments/offtheshelf.py configs/demo.yaml --heads cls,mean,gem --random-init gem --out reports/demo/offtheshelf
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from adapt.cli import main as adapt_main
from adapt.config import load_config
from adapt.recipes.reports.tables import recall_rows, write_table


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config")
    p.add_argument("overrides", nargs="*")
    p.add_argument("--heads", default="cls,mean,gem")
    p.add_argument("--random-init", default="gem", help="heads also evaluated on the random-init backbone (model.weights=none), or 'none'")
    p.add_argument("--out", default="reports/demo/offtheshelf")
    args = p.parse_args()
    out_dir = Path(load_config(args.config, args.overrides).out_dir)
    random_heads = [] if args.random_init == "none" else args.random_init.split(",")
    jobs = [(f"offtheshelf_{h}", h, []) for h in args.heads.split(",")]
    jobs += [(f"offtheshelf_random_{h}", h, ["model.weights=none"]) for h in random_heads]
    runs = []
    for name, head, extra in jobs:
        rc = adapt_main(["eval", args.config, *args.overrides, *extra, f"head.name={head}", f"name={name}", "--overwrite"])
        if rc:
            return rc
        runs.append(out_dir / name)
    command = shlex.join(["python", "experiments/offtheshelf.py", *sys.argv[1:]])
    md, csv = write_table(recall_rows(runs), args.out, command, "Off-the-shelf Recall@K")
    print(md.read_text())
    print(f"tables in {md} and {csv}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
