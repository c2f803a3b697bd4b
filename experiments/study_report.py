"""The study's report, ``reports/study/README.md``, from the grids ``make study`` ran (with the
``--start`` they ran with: ``adapt.commands.start``).

    python experiments/study_report.py [--start auto|dino|generic] [--out reports/study]
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from adapt.commands.grid import load_grid
from adapt.commands.start import CHOICES, pick_start, resolved_argv
from adapt.reports.study_report import write_study_report

GRIDS = {"val": "configs/grids/study_val.yaml", "target": "configs/grids/study.yaml", "gardens_point": "configs/grids/study_gardens_point.yaml"}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="reports/study")
    p.add_argument("--start", choices=CHOICES, default=None, help="the --start the grids ran with (auto: resolved as make study resolves it)")
    args = p.parse_args()
    start = pick_start(args.start) if args.start else ""
    grids = {key: load_grid(path, start=start) for key, path in GRIDS.items()}
    command = shlex.join(["python", "experiments/study_report.py", *resolved_argv(sys.argv[1:], start)])
    path = write_study_report(grids, Path(args.out), command)
    print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
