"""Wall time of `make demo`'s work after install: world rendering, the off-the-shelf table and
the demo grid, each timed, in a scratch directory so existing runs and reports stay as they are.

    python benchmarks/demo.py
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from _common import ROOT, machine, write


def timed_run(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        grid = yaml.safe_load((ROOT / "configs" / "grids" / "demo.yaml").read_text())
        grid.update(base=str(ROOT / "configs" / "demo_train.yaml"), out_dir=str(tmp / "runs"), report_dir=str(tmp / "reports"))
        grid.setdefault("overrides", {})["data.root"] = str(tmp / "synth")
        (tmp / "demo.yaml").write_text(yaml.safe_dump(grid, sort_keys=False))
        adapt = [sys.executable, "-m", "adapt"]
        steps = {
            "render the world (adapt synth)": timed_run([*adapt, "synth", "--out", str(tmp / "synth")]),
            "off-the-shelf table (experiments/offtheshelf.py)": timed_run(
                [
                    sys.executable,
                    "experiments/offtheshelf.py",
                    "configs/demo.yaml",
                    f"data.root={tmp / 'synth'}",
                    f"out_dir={tmp / 'runs'}",
                    "--out",
                    str(tmp / "ots"),
                ]
            ),
            "demo grid (adapt grid configs/grids/demo.yaml)": timed_run([*adapt, "grid", str(tmp / "demo.yaml")]),
        }
    total = sum(steps.values())
    rows = "\n".join(f"| {k} | {v:.0f} |" for k, v in steps.items())
    body = f"| step | wall s |\n| --- | --- |\n{rows}\n| **total** (target <= 900 s) | **{total:.0f}** |\n\nOne run, after install, nothing cached.\n"
    write("demo", "`make demo` wall time", body, {"machine": machine(), "steps_s": steps, "total_s": total})


if __name__ == "__main__":
    main()
