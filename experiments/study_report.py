"""The study's report, ``reports/study/README.md``, from the grids ``make study`` ran.

    python experiments/study_report.py [--out reports/study]
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from adapt.recipes.grid import load_grid
from adapt.recipes.reports.study_report import write_study_report

GRIDS = {"val": "configs/grids/study_val.yaml", "target": "configs/grids/study.yaml", "gardens_point": "configs/grids/study_gardens_point.yaml"}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="reports/study")
    args = p.parse_args()
    grids = {key: load_grid(path) for key, path in GRIDS.items()}
    command = shlex.join(["python", "experiments/study_report.py", *sys.argv[1:]])
    path = write_study_report(grids, Path(args.out), command)
    print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
