"""Off-the-shelf Recall@K: one frozen backbone, several parameter-free heads, one table.

    python experiments/offtheshelf.py configs/demo.yaml --heads cls,mean,gem --out reports/demo/offtheshelf
"""

from __future__ import annotations

import argparse
import sys

from adapt.cli import main as adapt_main


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config")
    p.add_argument("overrides", nargs="*")
    p.add_argument("--heads", default="cls,mean,gem")
    p.add_argument("--out", default="reports/demo/offtheshelf")
    args = p.parse_args()
    runs = []
    for head in args.heads.split(","):
        name = f"offtheshelf_{head}"
        rc = adapt_main(["eval", args.config, *args.overrides, f"head.name={head}", f"name={name}"])
        if rc:
            return rc
        runs.append(name)
    from adapt.config import load_config

    out_dir = load_config(args.config, args.overrides).out_dir
    sys.argv = ["python", "experiments/offtheshelf.py", *sys.argv[1:]]
    return adapt_main(["report", *(f"{out_dir}/{r}" for r in runs), "--out", args.out, "--title", "Off-the-shelf Recall@K (procedural world)"])


if __name__ == "__main__":
    raise SystemExit(main())
