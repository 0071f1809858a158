"""Screenshots of the interactive tool for docs/app.md, and its measured
slider-to-redraw latency.

    python scripts/app_screenshots.py [--out docs] [--drags 40]

Starts the tool (catamap.app) on a free port of 127.0.0.1 in this process,
drives Debian's chromium headless with Playwright (the same set-up as
tests/app/test_app_browser.py; no downloaded browser), and writes

    app-overview.png   the rendered reference robot: grid, features, field
                       lines, two pinned points and the readout
    app-knocked.png    the rendered knocked robot (scene "knocked") under the
                       reference calibration: grid and field lines are off
    app-fitted.png     the same frame after the automatic mode and the field fit

Then it drags the hmf slider along its track (--drags moves, 60 ms apart,
as a hand would) and prints the latency from a slider move to the
redrawn views (median, 90th percentile, max), split into the wait behind the
previous update, the request (server + transfer) and the drawing.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

import cv2

CHROMIUM = "/usr/bin/chromium"
LAUNCH_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def shrink_png(path: Path, width: int = 1100) -> None:
    """Scale a screenshot down, keep 5 bits per channel and recompress it, so
    that each docs image stays under ~300 KB."""
    from catamap.util.fileio import write_bytes_atomic

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    h, w = img.shape[:2]
    if w > width:
        img = cv2.resize(img, (width, round(h * width / w)), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".png", img & 0xF8, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    write_bytes_atomic(path, buf.tobytes())


def settle(pg, timeout=60000):
    try:
        _settle(pg, timeout)
    except Exception:
        print("page state:", pg.evaluate("JSON.stringify({inflight: catamap.inflight, dirty: catamap.dirty, "
              "mapInflight: catamap.mapInflight, map: !!catamap.map, same: catamap.map && catamap.map.key === "
              "JSON.stringify(catamap.doc), msg: document.getElementById('message').textContent, "
              "last: catamap.latencies.slice(-2)})"), file=sys.stderr)
        import faulthandler

        faulthandler.dump_traceback(all_threads=True)
        raise


def _settle(pg, timeout):
    pg.wait_for_function("!catamap.inflight && !catamap.dirty && !catamap.mapInflight && catamap.map "
                         "&& catamap.map.key === JSON.stringify(catamap.doc)", timeout=timeout)
    pg.wait_for_timeout(100)


def set_number(pg, key, value):
    f = pg.locator(f'input[type=number][data-key="{key}"]')
    f.fill(str(value))
    f.press("Enter")
    settle(pg)


def hover_pixel(pg, cid, u, v, click=False):
    box = pg.locator(f"#{cid}").bounding_box()
    w, h = pg.evaluate(f"[document.getElementById('{cid}').width, document.getElementById('{cid}').height]")
    pg.mouse.move(box["x"] + (u + 0.5) * box["width"] / w, box["y"] + (v + 0.5) * box["height"] / h)
    if click:
        pg.mouse.down()
        pg.mouse.up()


def run_job(pg, kind, timeout=180000):
    pg.locator(f"#{kind}").click()
    pg.wait_for_function(f"catamap.lastJob && catamap.lastJob.kind === '{kind}' && catamap.lastJob.state === 'done' "
                         f"&& !document.getElementById('{kind}').disabled", timeout=timeout)
    settle(pg)


def shot(pg, path: Path):
    pg.screenshot(path=str(path), clip={"x": 0, "y": 0, "width": 1600, "height": 860})
    shrink_png(path)
    print(f"wrote {path} ({path.stat().st_size // 1024} KB)")


def measure_latency(pg, drags: int) -> dict:
    pg.evaluate("catamap.latencies = []")
    slider = pg.locator('input[type=range][data-key="ground.mirror_height_mm"]')
    box = slider.bounding_box()
    y = box["y"] + box["height"] / 2
    # one way along the track, so that every update is a new calibration
    # (the server caches recent ones: going back and forth would hit the cache)
    step = (box["width"] - 16) / drags
    x0 = box["x"] + 8
    pg.mouse.move(x0, y)
    pg.mouse.down()
    for i in range(1, drags + 1):
        pg.mouse.move(x0 + step * i, y)
        pg.wait_for_timeout(60)
    pg.mouse.up()
    settle(pg)
    lat = pg.evaluate("catamap.latencies")
    drafts = [x for x in lat if x["draft"]]
    out = {}
    for key in ("ms", "wait_ms", "fetch_ms", "draw_ms", "server_ms"):
        vals = sorted(x[key] for x in drafts)
        out[key] = (statistics.median(vals), vals[round(0.9 * (len(vals) - 1))], vals[-1])
    out["n"] = len(drafts)
    out["cached"] = sum(1 for x in drafts if x.get("cached"))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="docs", help="folder for the PNGs (default docs)")
    ap.add_argument("--drags", type=int, default=40, help="slider moves for the latency measurement")
    args = ap.parse_args(argv)
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("playwright is missing: pip install playwright (the browser is Debian's chromium)", file=sys.stderr)
        return 2
    if not Path(CHROMIUM).exists():
        print(f"{CHROMIUM} is missing: apt-get install chromium", file=sys.stderr)
        return 2

    from catamap.app.server import App, address, start_in_thread
    from catamap.model import calibration as calib_mod
    from catamap.synth import render

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    knocked_image, _ = render.render("knocked", "knocked")
    with tempfile.TemporaryDirectory(prefix="catamap-shots-") as work, \
            tempfile.TemporaryDirectory(prefix="catamap-chromium-") as profile, sync_playwright() as p:
        knocked_path = Path(work) / "knocked-frame.png"
        from catamap.util.fileio import write_png

        write_png(knocked_path, knocked_image)
        srv = start_in_thread(App(calib_mod.reference(), workdir=work))
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True,
                                                   args=LAUNCH_ARGS, viewport={"width": 1600, "height": 1000},
                                                   bypass_csp=True)  # the tests evaluate JS strings
        pg = ctx.new_page()
        pg.goto(address(srv))
        pg.wait_for_function("window.catamap && window.catamap.ready", timeout=60000)
        settle(pg)

        # 1. the reference robot, everything on
        pg.locator('input[data-overlay="field"]').check()
        settle(pg)
        hover_pixel(pg, "camera", 421, 166, click=True)
        hover_pixel(pg, "camera", 250, 300, click=True)
        pg.wait_for_function("document.getElementById('pin-distance').textContent !== '-'")
        hover_pixel(pg, "camera", 480, 120)
        pg.wait_for_timeout(200)
        shot(pg, out / "app-overview.png")

        load_before = os.getloadavg()[0]
        lat = measure_latency(pg, args.drags)
        load_after = os.getloadavg()[0]
        pg.locator("#undo").click()   # back to the reference calibration
        settle(pg)

        # 2. a knocked robot under the reference calibration, then fitted
        pg.locator("#image-file").set_input_files(str(knocked_path))
        pg.wait_for_function("catamap.image.name === 'knocked-frame.png' && catamap.features", timeout=60000)
        settle(pg)
        pg.locator("#pose-x").fill("600")
        pg.locator("#pose-y").fill("-400")
        pg.locator("#pose-h").fill("30")
        pg.locator("#pose-h").press("Enter")
        pg.locator("#clear-pins").click()
        settle(pg)
        shot(pg, out / "app-knocked.png")
        before = pg.evaluate("catamap.doc")
        run_job(pg, "autocal")
        after_auto = pg.evaluate("catamap.doc")
        after_fit = None
        if not pg.locator("#selfcal").is_disabled():
            run_job(pg, "selfcal")
            after_fit = pg.evaluate("catamap.doc")
        shot(pg, out / "app-fitted.png")
        ctx.close()
        srv.shutdown()
        srv.server_close()

    from catamap.synth.render import resolve_calibration

    truth = resolve_calibration("knocked")
    print("knocked frame: calibration in the page against the knocked truth "
          "(start = reference; after the automatic mode; after the field fit)")
    cols = [("start", before), ("auto", after_auto)] + ([("field fit", after_fit)] if after_fit else [])
    print(f"  {'key':28s} {'truth':>9s} " + " ".join(f"{c:>10s}" for c, _ in cols))
    for key in ("camera.ccd_offset_mm[0]", "camera.ccd_offset_mm[1]", "camera.ccd_rotation_deg[0]",
                "camera.ccd_rotation_deg[1]", "camera.ccd_rotation_deg[2]", "mirror.apex_height_mm",
                "mirror.axis_offset_mm[0]", "mirror.axis_offset_mm[1]", "ground.mirror_height_mm",
                "ground.tilt_deg[0]", "ground.tilt_deg[1]", "robot.center_offset_mm[0]", "robot.center_offset_mm[1]"):
        vals = [calib_mod.from_dict(d).get(key) for _, d in cols]
        print(f"  {key:28s} {truth.get(key):9.4f} " + " ".join(f"{v:10.4f}" for v in vals))
    n = lat.pop("n")
    cached = lat.pop("cached")
    print(f"slider move -> redrawn views, 640 x 480 frame, {n} updates while dragging "
          f"({cached} answered from the cache; median / 90th percentile / max, ms; "
          f"load average {load_before:.1f} -> {load_after:.1f} on {os.cpu_count()} cores):")
    for key, label in (("ms", "total"), ("wait_ms", "waiting behind the previous update"),
                       ("fetch_ms", "request: server + transfer"), ("server_ms", "  of which server compute"),
                       ("draw_ms", "drawing both canvases")):
        med, p90, mx = lat[key]
        print(f"  {label:38s} {med:6.0f} {p90:6.0f} {mx:6.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
