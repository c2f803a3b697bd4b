"""Open an ``adapt inspect`` recording in the web viewer bundled with rerun-sdk, in headless
Chromium, and save a screenshot once the recording's views are drawn; or record run(s) and
shoot the whole layout and then each view alone, one PNG each.

    python benchmarks/inspect_screenshot.py RUN_DIR/inspect.rrd reports/inspect/inspect.png
    python benchmarks/inspect_screenshot.py --runs RUN_DIR [RUN_B] --views reports/inspect/NAME

Needs Debian's chromium (``make browser``) and playwright (the ``dev`` extra). The viewer is
served by ``rerun --serve-web`` on localhost; nothing leaves the machine.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
from PIL import Image

from adapt.visualization.rerun_views import free_port, viewer_command

CHROMIUM = "/usr/bin/chromium"
# software rendering (no GPU in a container), and no traffic to Google's services
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def unavailable() -> str | None:
    """Why a screenshot cannot be taken here, or None when it can."""
    if not Path(CHROMIUM).is_file():
        return f"{CHROMIUM} not found (install it with `make browser`)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install -e '.[dev]')"
    return None


def serve(rrd: Path, blueprint: Path | None = None) -> tuple[subprocess.Popen, str]:
    """``rerun --serve-web FILE``: the viewer over HTTP plus a gRPC server holding the file."""
    web = free_port()
    cmd, url = viewer_command(rrd, web, free_port(), blueprint)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(100):
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=1).close()
            return proc, url
        except OSError:
            if proc.poll() is not None:
                break
            time.sleep(0.2)
    proc.kill()
    raise RuntimeError(f"rerun --serve-web did not come up (exit code {proc.poll()})")


def varied(png: Path) -> float:
    """Fraction of 32-px tiles whose pixels vary: ~0 on the dark loading screen, large once
    photos, maps and charts are drawn in the views."""
    a = np.asarray(Image.open(png).convert("L"), dtype=np.float32)
    h, w = (a.shape[0] // 32) * 32, (a.shape[1] // 32) * 32
    tiles = a[:h, :w].reshape(h // 32, 32, w // 32, 32).std(axis=(1, 3))
    return float((tiles > 12).mean())


def changed(a: Path, b: Path, top: int = 40) -> float:
    """Fraction of pixels that differ between two screenshots, below the viewer's top bar
    (its latency readout ticks while nothing else moves)."""
    x, y = (np.asarray(Image.open(p).convert("L"), dtype=np.int16)[top:] for p in (a, b))
    return float((np.abs(x - y) > 8).mean()) if x.shape == y.shape else 1.0


def screenshot(
    rrd: Path,
    out: Path,
    width: int = 1800,
    height: int = 1100,
    settle: float = 6.0,
    timeout: float = 120.0,
    min_varied: float = 0.08,
    blueprint: Path | None = None,
    still: int = 3,
) -> float:
    """Serve, open, wait for the canvas, then for varied pixels and then for ``still``
    screenshots in a row, 2 s apart, that no longer change; save ``out``. Returns the
    varied-tile fraction; raises when the views never fill in, or never stop changing,
    within ``timeout`` seconds.

    Varied pixels alone said "drawn" while photos were still arriving: a view's border,
    title and colour bar vary as much as a photo. A view that stops changing has drawn all
    it was sent."""
    from playwright.sync_api import sync_playwright

    out.parent.mkdir(parents=True, exist_ok=True)
    proc, url = serve(rrd, blueprint)
    score, calm = 0.0, 0
    try:
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, headless=True, args=FLAGS, viewport={"width": width, "height": height}
            )
            page = ctx.new_page()
            page.goto(url, wait_until="load", timeout=timeout * 1000)
            page.wait_for_selector("canvas", state="attached", timeout=timeout * 1000)
            deadline = time.monotonic() + timeout
            time.sleep(settle)  # the wasm viewer fetches the recording after its own start-up
            last = Path(profile) / "last.png"
            while time.monotonic() < deadline:
                page.screenshot(path=str(out), timeout=timeout * 1000)
                score = varied(out)
                calm = calm + 1 if score >= min_varied and last.is_file() and changed(out, last) < 0.001 else 0
                if calm >= still - 1:
                    ctx.close()
                    return score
                last.write_bytes(out.read_bytes())
                time.sleep(2.0)
            ctx.close()
    finally:
        proc.kill()
        proc.wait()
    what = "never drew the recording" if score < min_varied else "never stopped changing"
    raise RuntimeError(f"the viewer {what} within {timeout:.0f} s ({score:.0%} varied tiles); last screenshot in {out}")


def shrink(png: Path) -> None:
    """A 256-colour PNG: screenshots of flat viewer panels lose nothing visible, and stay small."""
    Image.open(png).convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT).save(png, optimize=True)


def shoot_views(run_dirs: list[Path], prefix: Path, timeout: float) -> list[Path]:
    """Record ``run_dirs`` with ``adapt inspect``, then shoot the whole layout and each view
    alone: PREFIX_layout.png, PREFIX_<view>.png."""
    from adapt.inspect.record import inspect

    shots = []
    with tempfile.TemporaryDirectory() as tmp:
        rrd = inspect([str(d) for d in run_dirs], out=str(Path(tmp) / "views.rrd"), views_dir=Path(tmp))
        for name, blueprint in [("layout", None), *sorted((p.stem, p) for p in Path(tmp).glob("*.rbl"))]:
            out = prefix.with_name(f"{prefix.name}_{name}.png")
            size = (1800, 1100) if blueprint is None else (900, 560)
            screenshot(rrd, out, *size, timeout=timeout, min_varied=0.02, blueprint=blueprint)
            shrink(out)
            shots.append(out)
    return shots


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("rrd", type=Path, nargs="?", help="recording written by `adapt inspect`")
    p.add_argument("out", type=Path, nargs="?", default=Path("reports/inspect/inspect.png"), help="screenshot PNG")
    p.add_argument("--width", type=int, default=1800)
    p.add_argument("--height", type=int, default=1100)
    p.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for the views")
    p.add_argument("--runs", type=Path, nargs="+", help="record these run dirs and shoot each view (with --views)")
    p.add_argument("--views", type=Path, help="PNG path prefix for the per-view screenshots")
    args = p.parse_args()
    if args.runs:
        why = unavailable()
        if why or not args.views:
            print(f"inspect_screenshot: skipped: {why or '--runs needs --views PREFIX'}")
            return 0
        for shot in shoot_views(args.runs, args.views, args.timeout):
            print(f"screenshot in {shot} ({shot.stat().st_size // 1024} KB)")
        return 0
    # `make bench` runs every benchmark without arguments: nothing to show then
    why = "no recording given" if args.rrd is None else unavailable()
    if why:
        print(f"inspect_screenshot: skipped: {why}")
        return 0
    score = screenshot(args.rrd, args.out, args.width, args.height, timeout=args.timeout)
    print(f"screenshot in {args.out} ({score:.0%} of the window shows varied pixels)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
