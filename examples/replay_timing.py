"""Size and time-to-interactive of replay pages in headless Chromium (docs/performance.md).

    python examples/replay_timing.py runs/a/replay.html runs/a/compare-b.html [--loads 5]

For each page: its size, the median over --loads fresh loads of ``replay.readyMs`` (the time from
navigation start until the page is drawn and ``window.replay`` answers), and the mean time to
draw one step while stepping through the whole episode.  Needs the view-test extra and Debian's
chromium (or SWARMSEARCH_CHROMIUM).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
from pathlib import Path

from playwright.sync_api import sync_playwright


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("pages", nargs="+", type=Path)
    ap.add_argument("--loads", type=int, default=5)
    args = ap.parse_args()
    exe = os.environ.get("SWARMSEARCH_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=exe,
            args=[
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--disable-background-networking",
            ],
        )
        for page_path in args.pages:
            ready = []
            for _ in range(args.loads):
                ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
                pg = ctx.new_page()
                pg.goto(page_path.resolve().as_uri())
                pg.wait_for_function("() => window.replay && window.replay.ready")
                ready.append(pg.evaluate("() => window.replay.readyMs"))
                ctx.close()
            ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
            pg = ctx.new_page()
            pg.goto(page_path.resolve().as_uri())
            pg.wait_for_function("() => window.replay && window.replay.ready")
            per_step = pg.evaluate(
                """() => { const r = window.replay, t0 = performance.now();
                           for (let k = 0; k <= r.steps; k++) r.setStep(k);
                           return (performance.now() - t0) / (r.steps + 1); }"""
            )
            ctx.close()
            size = page_path.stat().st_size / 1e6
            print(
                f"{page_path}: {size:.2f} MB, interactive after {statistics.median(ready):.0f} ms "
                f"(median of {args.loads}; min {min(ready):.0f}, max {max(ready):.0f}), "
                f"{per_step:.1f} ms to draw a step"
            )
        browser.close()


if __name__ == "__main__":
    main()
