"""The app's redraw: a slider change to redrawn views, as the page measures it.

Starts the interactive tool on the reference robot in this process, opens it
in Debian's headless Chromium (driven by Playwright, as tests/app does),
drags the ground-height slider as a user would, and prints one JSON line:
the medians of the page's own figures (``catamap.latencies``: slider change
to both views repainted) over the drag's draft updates and the full-quality
redraws after each release, with the server's share.

    python bench/app_redraw.py [DRAGS]

Needs /usr/bin/chromium and the playwright package (no browser download).
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile

from playwright.sync_api import sync_playwright

from catamap.app.server import App, address, start_in_thread
from catamap.model import calibration as calib_mod

CHROMIUM = "/usr/bin/chromium"
LAUNCH_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SETTLED = ("!catamap.inflight && !catamap.dirty && !catamap.mapInflight && catamap.map "
           "&& catamap.map.key === JSON.stringify(catamap.doc)")


def drag(pg, key: str, steps: int, direction: int) -> None:
    """Drag a slider's thumb ``steps`` times 4 px from the middle, 60 ms apart, and let go."""
    box = pg.locator(f'input[type=range][data-key="{key}"]').bounding_box()
    y = box["y"] + box["height"] / 2
    pg.mouse.move(box["x"] + box["width"] / 2, y)
    pg.mouse.down()
    for i in range(1, steps + 1):
        pg.mouse.move(box["x"] + box["width"] / 2 + direction * 4 * i, y)
        pg.wait_for_timeout(60)
    pg.mouse.up()
    pg.wait_for_function(SETTLED, timeout=60000)
    pg.wait_for_timeout(100)


def measure(drags: int) -> dict:
    """The page's latencies over ``drags`` drags of the ground-height slider."""
    with tempfile.TemporaryDirectory(prefix="catamap-bench-") as work:
        srv = start_in_thread(App(calib_mod.reference(), workdir=work))
        try:
            with tempfile.TemporaryDirectory(prefix="catamap-chromium-") as profile, sync_playwright() as p:
                ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True,
                                                           args=LAUNCH_ARGS, viewport={"width": 1600, "height": 1000},
                                                           bypass_csp=True)
                pg = ctx.new_page()
                pg.goto(address(srv))
                pg.wait_for_function("window.catamap && window.catamap.ready", timeout=120000)
                pg.wait_for_function(SETTLED, timeout=120000)
                drag(pg, "ground.mirror_height_mm", 8, 1)          # warm-up: caches, compilation
                pg.evaluate("catamap.latencies.length = 0")
                for k in range(drags):
                    drag(pg, "ground.mirror_height_mm", 15, 1 if k % 2 == 0 else -1)
                lat = pg.evaluate("catamap.latencies")
                ctx.close()
        finally:
            srv.shutdown()
            srv.server_close()
    drafts = [x for x in lat if x["draft"]]
    fulls = [x for x in lat if not x["draft"]]

    def med(rows, key):
        return round(statistics.median(r[key] for r in rows), 1) if rows else None

    return {"name": "app_redraw_640x480", "drafts": len(drafts), "draft_median_ms": med(drafts, "ms"),
            "draft_server_median_ms": med(drafts, "server_ms"), "full": len(fulls),
            "full_median_ms": med(fulls, "ms"), "full_server_median_ms": med(fulls, "server_ms"),
            "target_ms": 100.0}


if __name__ == "__main__":
    print(json.dumps(measure(int(sys.argv[1]) if len(sys.argv) > 1 else 4)), flush=True)
