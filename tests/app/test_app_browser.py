"""The interactive tool in a real browser: Debian's chromium, headless,
driven by Playwright, against a server the suite starts on a free port.

Skips with a message when /usr/bin/chromium or playwright is missing.
Timings are measured and printed (run with -s), never asserted.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
LAUNCH_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync"]

if not os.path.exists(CHROMIUM):
    pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium)", allow_module_level=True)
try:
    from playwright.sync_api import sync_playwright
except ImportError:
    pytest.skip("playwright is missing (pip install playwright; no 'playwright install' needed)",
                allow_module_level=True)

from catamap.app.server import App, address, start_in_thread  # noqa: E402
from catamap.model import calibration as calib_mod  # noqa: E402


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("appwork")


@pytest.fixture(scope="module")
def server(workdir):
    # no --image: the tool renders the reference robot (catamap.render)
    app = App(calib_mod.reference(), workdir=workdir)
    srv = start_in_thread(app)
    yield srv
    srv.shutdown()
    srv.server_close()


@pytest.fixture(scope="module")
def browser():
    with tempfile.TemporaryDirectory(prefix="catamap-chromium-") as profile, sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True,
                                                   args=LAUNCH_ARGS, viewport={"width": 1600, "height": 1000},
                                                   bypass_csp=True)  # the tests evaluate JS strings
        yield ctx
        ctx.close()


@pytest.fixture()
def page(browser, server):
    pg = browser.new_page()
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(address(server))
    pg.wait_for_function("window.catamap && window.catamap.ready", timeout=60000)
    yield pg
    pg.close()
    assert not errors, f"JavaScript errors in the page: {errors}"


def settle(pg, timeout=30000):
    """Wait until no update is in flight or queued."""
    pg.wait_for_function("!catamap.inflight && !catamap.dirty && !catamap.mapInflight && catamap.map "
                         "&& catamap.map.key === JSON.stringify(catamap.doc)", timeout=timeout)
    pg.wait_for_timeout(50)


def canvas_pixels(pg, cid):
    return pg.evaluate(f"""() => {{ const c = document.getElementById('{cid}');
        return Array.from(c.getContext('2d').getImageData(0, 0, c.width, c.height).data
                          .filter((_, i) => i % 7 === 0)); }}""")


def changed_fraction(a, b):
    n = min(len(a), len(b))
    return sum(1 for i in range(n) if a[i] != b[i]) / n


def cli_trace(doc, points, tmp):
    """``catamap trace CALIB U V ... --json`` on the page's calibration."""
    path = Path(tmp) / "page-calib.yaml"
    calib_mod.from_dict(doc, "page").save(path)
    coords = [str(c) for p in points for c in p]
    out = subprocess.run([sys.executable, "-m", "catamap", "trace", str(path), *coords, "--json"],
                         capture_output=True, text=True, check=True)
    return [json.loads(line) for line in out.stdout.splitlines()]


def number(pg, sel):
    return float(pg.locator(sel).inner_text())


def move_to_pixel(pg, cid, u, v):
    """Put the pointer on the centre of pixel (u, v) of a canvas."""
    box = pg.locator(f"#{cid}").bounding_box()
    w, h = pg.evaluate(f"[document.getElementById('{cid}').width, document.getElementById('{cid}').height]")
    pg.mouse.move(box["x"] + (u + 0.5) * box["width"] / w, box["y"] + (v + 0.5) * box["height"] / h)


def set_number(pg, key, value):
    field = pg.locator(f'input[type=number][data-key="{key}"]')
    field.fill(str(value))
    field.press("Enter")
    settle(pg)


def test_slider_changes_both_views_and_readout_equals_catamap_trace(page, tmp_path):
    pg = page
    cam0, be0 = canvas_pixels(pg, "camera"), canvas_pixels(pg, "birdseye")
    hmf0 = pg.evaluate("catamap.doc.ground.mirror_height_mm")
    slider = pg.locator('input[type=range][data-key="ground.mirror_height_mm"]')
    box = slider.bounding_box()
    # drag the hmf slider's thumb from the middle (680 mm) to the right, as a user would
    y = box["y"] + box["height"] / 2
    pg.mouse.move(box["x"] + box["width"] / 2, y)
    pg.mouse.down()
    for i in range(1, 16):
        pg.mouse.move(box["x"] + box["width"] / 2 + 4 * i, y)
        pg.wait_for_timeout(60)
    pg.mouse.up()
    settle(pg)
    hmf1 = pg.evaluate("catamap.doc.ground.mirror_height_mm")
    assert hmf1 > hmf0 + 5, "the drag did not move the slider"
    hmf_box = pg.locator('input[type=number][data-key="ground.mirror_height_mm"]')
    assert float(hmf_box.input_value()) == pytest.approx(hmf1)
    cam1, be1 = canvas_pixels(pg, "camera"), canvas_pixels(pg, "birdseye")
    # a higher mirror shrinks the grid in the image and the ground in the bird's-eye view
    assert changed_fraction(cam0, cam1) > 0.002, "camera view (grid overlay) did not change"
    assert changed_fraction(be0, be1) > 0.05, "bird's-eye view did not change"

    lat = pg.evaluate("catamap.latencies")
    drafts = [x["ms"] for x in lat[1:] if x["draft"]]
    fulls = [x["ms"] for x in lat[1:] if not x["draft"]]
    server_ms = [x["server_ms"] for x in lat[1:] if x["draft"]]
    if drafts:
        print(f"\nslider move -> redrawn views (640x480, {len(drafts)} drag updates): median "
              f"{statistics.median(drafts):.0f} ms, max {max(drafts):.0f} ms (server median "
              f"{statistics.median(server_ms):.0f} ms); after release (full quality): "
              f"{', '.join(f'{m:.0f}' for m in fulls)} ms")
        for key in ("wait_ms", "fetch_ms", "draw_ms", "server_ms"):
            print(f"  {key}: median {statistics.median(x[key] for x in lat[1:] if x['draft']):.0f}")

    # the readout under the pointer equals catamap trace for that pixel
    doc = pg.evaluate("catamap.doc")
    u, v = 421, 166
    move_to_pixel(pg, "camera", u, v)
    assert pg.locator("#ro-u").inner_text() == str(u) and pg.locator("#ro-v").inner_text() == str(v)
    pts = [(421, 166), (250, 300)]   # the second one is pinned below
    ref, ref2 = cli_trace(doc, pts, tmp_path)
    assert ref["status"] == 0
    assert number(pg, "#ro-x") == pytest.approx(ref["x_mm"], abs=0.051)
    assert number(pg, "#ro-y") == pytest.approx(ref["y_mm"], abs=0.051)
    assert number(pg, "#ro-r") == pytest.approx(ref["r_mm"], abs=0.051)
    assert number(pg, "#ro-phi") == pytest.approx(math.degrees(ref["phi_rad"]), abs=0.0051)
    # physics: the pixel right of and above the image centre of the aligned robot's
    # mirror-reversed image (front at the top, left on the right) is front-left
    assert ref["x_mm"] > 0 and ref["y_mm"] > 0

    # a pixel outside the mirror says so
    move_to_pixel(pg, "camera", 2, 2)
    assert pg.locator("#ro-status").inner_text().startswith("1 ")
    assert pg.locator("#ro-x").inner_text() == "-"

    # two pinned points give their ground distance
    for p in pts:
        move_to_pixel(pg, "camera", *p)
        pg.mouse.down()
        pg.mouse.up()
    pg.wait_for_function("document.getElementById('pin-distance').textContent !== '-'")
    a, b = ref, ref2
    d = math.hypot(a["x_mm"] - b["x_mm"], a["y_mm"] - b["y_mm"])
    assert float(pg.locator("#pin-distance").inner_text().split()[0]) == pytest.approx(d, abs=0.051)

    # the bird's-eye view: the ground point under the pointer and the pixel that
    # sees it (forward projection) trace back to that ground point
    move_to_pixel(pg, "birdseye", 350, 200)
    pg.wait_for_function("document.getElementById('ro-u').textContent !== '-'")
    x, y = number(pg, "#ro-x"), number(pg, "#ro-y")
    n = pg.evaluate("catamap.view.birdseye.size")
    mm = pg.evaluate("catamap.view.birdseye.mm_per_px")
    assert x == pytest.approx((n / 2 - 0.5 - 200) * mm, abs=mm) and y == pytest.approx((n / 2 - 0.5 - 350) * mm, abs=mm)
    back = cli_trace(doc, [(number(pg, "#ro-u"), number(pg, "#ro-v"))], tmp_path)[0]
    assert back["x_mm"] == pytest.approx(x, abs=1.0) and back["y_mm"] == pytest.approx(y, abs=1.0)


def test_overlay_switch_undo_redo(page):
    pg = page
    # the page is shared with the previous tests: let their updates land
    # before taking the reference picture (a late redraw failed 1 run in 4)
    settle(pg)
    cam0 = canvas_pixels(pg, "camera")
    pg.locator('input[data-overlay="grid"]').uncheck()
    settle(pg)
    cam1 = canvas_pixels(pg, "camera")
    assert changed_fraction(cam0, cam1) > 0.002, "switching the grid off changed nothing"
    pg.locator('input[data-overlay="grid"]').check()
    settle(pg)
    assert canvas_pixels(pg, "camera") == cam0

    set_number(pg, "camera.ccd_rotation_deg[0]", 3.5)
    assert pg.evaluate("catamap.doc.camera.ccd_rotation_deg[0]") == 3.5
    pg.locator("#undo").click()
    settle(pg)
    assert pg.evaluate("catamap.doc.camera.ccd_rotation_deg[0]") == 0.0
    assert float(pg.locator('input[type=number][data-key="camera.ccd_rotation_deg[0]"]').input_value()) == 0.0
    assert canvas_pixels(pg, "camera") == cam0, "undo did not bring the views back"
    pg.locator("#redo").click()
    settle(pg)
    assert pg.evaluate("catamap.doc.camera.ccd_rotation_deg[0]") == 3.5


def test_automatic_mode_recovers_the_knocked_offset(page):
    pg = page
    if pg.locator("#autocal").is_disabled():
        pytest.skip("catamap.autocal is not available: " + pg.locator("#autocal").get_attribute("title"))
    # the image is the aligned reference robot; knock the CCD offset by 0.1 mm (~21 px)
    set_number(pg, "camera.ccd_offset_mm[0]", 0.1)
    pg.locator("#autocal").click()
    pg.wait_for_function("catamap.lastJob && catamap.lastJob.state === 'done'", timeout=90000)
    settle(pg)
    dx = pg.evaluate("catamap.doc.camera.ccd_offset_mm[0]")
    assert abs(dx) < 0.01, f"automatic mode left dx = {dx} mm (truth 0)"
    assert abs(pg.evaluate("catamap.doc.mirror.apex_height_mm") - 110.0) < 0.5
    assert "automatic mode done" in pg.locator("#message").inner_text()
    assert pg.locator("#progress").evaluate("e => e.value") == 1
    # undo goes back to the knocked value
    pg.locator("#undo").click()
    settle(pg)
    assert pg.evaluate("catamap.doc.camera.ccd_offset_mm[0]") == 0.1


def test_field_fit_moves_a_knocked_height_towards_the_truth(page):
    pg = page
    btn = pg.locator("#selfcal")
    if btn.is_disabled():
        assert "Not available yet" in btn.get_attribute("title")
        pytest.skip("catamap.selfcal is not available: " + btn.get_attribute("title"))
    # the rendered reference robot stands at the centre of an MSL field, hmf 680 mm
    set_number(pg, "ground.mirror_height_mm", 700.0)
    pg.locator("#field-name").select_option("msl2023")
    btn.click()
    pg.wait_for_function("catamap.lastJob && catamap.lastJob.kind === 'selfcal' && catamap.lastJob.state === 'done'",
                         timeout=120000)
    settle(pg)
    hmf = pg.evaluate("catamap.doc.ground.mirror_height_mm")
    assert abs(hmf - 680.0) < 0.5 * abs(700.0 - 680.0), f"field fit left hmf at {hmf} mm (truth 680)"
    # the fitted pose is shown with the field model's lines (robot at the centre spot)
    assert pg.locator('input[data-overlay="field"]').is_checked()
    assert abs(float(pg.locator("#pose-x").input_value())) < 100
    assert pg.evaluate("catamap.view.overlays.field.image.length") > 0


def test_save_and_reload_a_calibration(page, workdir):
    pg = page
    set_number(pg, "ground.mirror_height_mm", 701.5)
    pg.locator("#save-name").fill("robot1.yaml")
    pg.locator("#save").click()
    pg.wait_for_function("document.getElementById('message').textContent.startsWith('saved')")
    assert calib_mod.load(workdir / "robot1.yaml").ground.mirror_height_mm == 701.5
    set_number(pg, "ground.mirror_height_mm", 702.0)
    pg.locator("#save").click()
    pg.wait_for_function("document.getElementById('message').textContent.includes('previous version kept')")
    assert calib_mod.load(workdir / "robot1.yaml").ground.mirror_height_mm == 702.0
    assert calib_mod.load(workdir / "robot1.yaml~").ground.mirror_height_mm == 701.5

    pg.reload()
    pg.wait_for_function("window.catamap && window.catamap.ready", timeout=60000)
    settle(pg)
    assert pg.evaluate("catamap.doc.ground.mirror_height_mm") == 680.0
    be0 = canvas_pixels(pg, "birdseye")
    pg.locator("#folder-files").select_option("robot1.yaml")
    pg.locator("#open-folder").click()
    pg.wait_for_function("catamap.doc.ground.mirror_height_mm === 702")
    settle(pg)
    assert float(pg.locator('input[type=number][data-key="ground.mirror_height_mm"]').input_value()) == 702.0
    assert changed_fraction(be0, canvas_pixels(pg, "birdseye")) > 0.01


def test_upload_of_a_non_image_is_refused_with_a_message(page):
    pg = page
    image_id = pg.evaluate("catamap.image.id")
    pg.locator("#image-file").set_input_files(files=[{"name": "notes.txt", "mimeType": "image/png",
                                                      "buffer": b"these are not pixels\n"}])
    pg.wait_for_function("document.getElementById('message').className === 'error'")
    msg = pg.locator("#message").inner_text()
    assert "notes.txt" in msg and "not an image" in msg
    assert pg.evaluate("catamap.image.id") == image_id


def test_upload_of_a_real_image(page, tmp_path):
    real = Path(__file__).resolve().parents[3] / "shared" / "data" / "real" / "nubot-robot1-field-a.png"
    if not real.exists():
        pytest.skip(f"{real} is absent (the shared real images beside the repo)")
    pg = page
    pg.locator("#image-file").set_input_files(str(real))
    pg.wait_for_function("catamap.image.name === 'nubot-robot1-field-a.png' && "
                         "catamap.doc.camera.image_size_px[0] === 482 && catamap.view.width === 482")
    settle(pg)
    # the calibration follows the image's size (482 x 464), and the views are redrawn at it
    assert pg.evaluate("catamap.doc.camera.image_size_px") == [482, 464]
    size = pg.evaluate("[document.getElementById('camera').width, document.getElementById('camera').height]")
    assert size == [482, 464]
