"""The interactive tool's server API (no browser): the numbers it serves
against the command line and the physics, and its refusals (path traversal,
non-images, oversized uploads, invalid calibrations), saves that keep the
previous version and survive concurrent writers."""

from __future__ import annotations

import http.client
import json
import math
import os
import struct
import subprocess
import sys
import threading

import numpy as np
import pytest

from catamap.app import params as params_mod
from catamap.app.server import App, RequestError, safe_path, start_in_thread
from catamap.cli import build_parser
from catamap.model import calibration as calib_mod
from catamap.model import project, trace
from catamap.util.fileio import write_png

W, H = 640, 480
# seconds a request may take before the test calls it hung (kernels compiled cold, a busy machine)
COLD_REQUEST_S = 300


def gradient_image():
    """R encodes the column, G the row: a sampled colour says which pixel it came from."""
    vv, uu = np.mgrid[0:H, 0:W]
    img = np.zeros((H, W, 3), np.uint8)
    img[..., 0] = np.round(uu * 255 / (W - 1))
    img[..., 1] = np.round(vv * 255 / (H - 1))
    img[..., 2] = 128
    return img


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("appwork")
    (d / "inside.txt").write_text("inside the working folder\n")
    (d / "sub").mkdir()
    outside = tmp_path_factory.mktemp("outside")
    (outside / "secret.txt").write_text("TOP-SECRET-CONTENT\n")
    os.symlink(outside / "secret.txt", d / "link-out.txt")
    os.symlink(outside, d / "dir-out")
    return d


@pytest.fixture(scope="module")
def server(workdir):
    srv = start_in_thread(App(calib_mod.reference(), gradient_image(), "gradient", workdir=workdir))
    yield srv
    srv.shutdown()
    srv.server_close()


def request(server, method, path, body=None, headers=None):
    """Raw HTTP (paths are sent exactly as given, no client-side normalising)."""
    host, port = server.server_address[:2]
    # a hang guard: on a fresh checkout the first request compiles the kernels (no numba cache yet)
    conn = http.client.HTTPConnection(host, port, timeout=COLD_REQUEST_S)
    if method == "POST":  # the page's per-session token (catamap.app.guard)
        headers = {"X-Catamap-Token": server.app.token, **(headers or {})}
    if isinstance(body, (dict, list)):
        body = json.dumps(body).encode()
        headers = {"Content-Type": "application/json", **(headers or {})}
    conn.request(method, path, body=body, headers=headers or {})
    res = conn.getresponse()
    data = res.read()
    conn.close()
    return res.status, res.getheader("Content-Type", ""), data


def post(server, path, obj):
    status, ctype, data = request(server, "POST", path, obj)
    return status, (json.loads(data) if ctype.startswith("application/json") else data)


def unpack(data):
    assert data[:4] == b"CMAP"
    n = struct.unpack("<I", data[4:8])[0]
    header = json.loads(data[8:8 + n])
    base = 8 + n
    blocks = {b["name"]: data[base + b["offset"]: base + b["offset"] + b["bytes"]] for b in header["blocks"]}
    return header, blocks


def ref_doc():
    return calib_mod.reference().to_dict()


def cli_trace(calib_path, points):
    coords = [str(c) for p in points for c in p]
    out = subprocess.run([sys.executable, "-m", "catamap", "trace", str(calib_path), *coords, "--json"],
                         capture_output=True, text=True, check=True)
    return [json.loads(line) for line in out.stdout.splitlines()]


# -- parameters --------------------------------------------------------------

def test_every_scalar_of_the_file_has_a_control_in_file_order(server):
    status, st = post(server, "/api/params", {"calib": ref_doc()})
    assert status == 200
    keys = [p["key"] for p in st["params"]]
    expected = []
    for section in ("camera", "lens", "mirror", "ground", "robot"):
        for name, value in ref_doc()[section].items():
            if isinstance(value, list):
                expected += [f"{section}.{name}[{i}]" for i in range(len(value))]
            else:
                expected.append(f"{section}.{name}")
    assert keys == expected
    by_key = {p["key"]: p for p in st["params"]}
    # units from the key names, ranges around the values, MODEL.md knock ranges inside them
    assert by_key["ground.mirror_height_mm"]["unit"] == "mm"
    assert by_key["camera.ccd_rotation_deg[0]"]["unit"] == "deg"
    for key, (lo, hi) in {"camera.focal_mm": (4.3, 4.9), "mirror.apex_height_mm": (95, 125),
                          "ground.mirror_height_mm": (600, 760), "ground.tilt_deg[0]": (-1.5, 1.5),
                          "camera.ccd_offset_mm[1]": (-0.15, 0.15), "robot.center_offset_mm[0]": (-20, 20)}.items():
        p = by_key[key]
        assert p["min"] < lo and p["max"] > hi and p["min"] <= p["value"] <= p["max"]
    assert by_key["camera.flip_horizontal"]["kind"] == "bool"


def test_a_value_beyond_the_range_widens_it():
    lo, hi, _ = params_mod.slider_range("ground.mirror_height_mm", 1200.0)
    assert lo < 1200.0 < hi
    # the spin is a mounting's too: the knock's range about a camera mounted a quarter turn round
    lo, hi, _ = params_mod.slider_range("camera.ccd_rotation_deg[0]", 90.0)
    assert (lo, hi) == (80.0, 100.0)
    lo, hi, _ = params_mod.slider_range("mirror.A_mm2", 250.0)
    assert lo < 250.0 < hi and lo > 0


# -- the views and the readout ---------------------------------------------

def test_readout_map_equals_catamap_trace(server, tmp_path):
    doc = calib_mod.reference().with_values({"ground.mirror_height_mm": 700.0, "camera.ccd_offset_mm[0]": 0.05,
                                             "ground.tilt_deg[1]": 0.7}).to_dict()
    status, ctype, data = request(server, "POST", "/api/map", {"calib": doc})
    assert status == 200
    header, blocks = unpack(data)
    x = np.frombuffer(blocks["x_mm"], np.float32).reshape(H, W)
    y = np.frombuffer(blocks["y_mm"], np.float32).reshape(H, W)
    st = np.frombuffer(blocks["status"], np.uint8).reshape(H, W)
    path = tmp_path / "c.yaml"
    calib_mod.from_dict(doc).save(path)
    pts = [(421, 166), (100, 240), (320, 40), (5, 5), (600, 470)]
    cli = cli_trace(path, pts)
    for (u, v), ref in zip(pts, cli):
        assert st[v, u] == ref["status"]
        if ref["status"] == 0:
            assert x[v, u] == pytest.approx(ref["x_mm"], rel=1e-6, abs=1e-3)
            assert y[v, u] == pytest.approx(ref["y_mm"], rel=1e-6, abs=1e-3)
        else:
            assert math.isnan(x[v, u])
    # /api/trace gives the CLI's JSON objects (float64; the CLI runs a few pixels' kernels as
    # Python, the server compiled: fused multiply-adds apart, within 1e-7 mm)
    status, res = post(server, "/api/trace", {"calib": doc, "points": pts})
    for got, ref in zip(res["points"], cli):
        assert got["status"] == ref["status"] and set(got) == set(ref)
        for k in ("x_mm", "y_mm", "r_mm", "phi_rad"):
            assert (got[k] is None) == (ref[k] is None)
            if got[k] is not None:
                assert abs(got[k] - ref[k]) < 1e-7


def test_birdseye_view_shows_the_pixel_that_sees_each_ground_point(server):
    """Physics through the view: the colour at a bird's-eye pixel must come
    from the camera pixel whose ray lands on that ground point."""
    calib = calib_mod.reference().with_values({"ground.tilt_deg[0]": 1.0, "mirror.axis_offset_mm[0]": 1.0})
    status, ctype, data = request(server, "POST", "/api/update",
                                  {"calib": calib.to_dict(), "image": _image_id(server),
                                   "options": {"mm_per_px": 10, "extent_mm": 6000}})
    assert status == 200, data[:300]
    header, blocks = unpack(data)
    n = header["birdseye"]["size"]
    assert n == 600
    be = np.frombuffer(blocks["birdseye"], np.uint8).reshape(n, n, 4)
    rng = np.random.default_rng(3)
    ground = rng.uniform(-2500, 2500, size=(200, 2))
    ground = ground[np.hypot(*ground.T) > 600]
    rows = np.round(n / 2 - 0.5 - ground[:, 0] / 10).astype(int)
    cols = np.round(n / 2 - 0.5 - ground[:, 1] / 10).astype(int)
    # the ground point of those output pixel centres, and the pixel that sees it
    gx, gy = (n / 2 - 0.5 - rows) * 10.0, (n / 2 - 0.5 - cols) * 10.0
    u, v, st = project.pixel_from_ground(calib, gx, gy)
    ok = (st == 0) & (be[rows, cols, 3] == 255)
    assert ok.sum() > 100
    u_seen = be[rows, cols, 0][ok].astype(float) * (W - 1) / 255.0
    v_seen = be[rows, cols, 1][ok].astype(float) * (H - 1) / 255.0
    assert np.max(np.abs(u_seen - u[ok])) < 2.0   # 2.5 px per colour level
    assert np.max(np.abs(v_seen - v[ok])) < 2.0
    # the rim overlay is the tracer's projection of the rim circle
    from catamap.maps.analysis import rim_in_image

    rim = rim_in_image(calib)
    assert header["overlays"]["rim"]["radius_px"] == pytest.approx(rim["radius_px"], abs=0.05)
    curves = np.frombuffer(blocks["curves"], np.float32).reshape(-1, 2)
    grid = header["overlays"]["grid"]
    assert {c["kind"] for c in grid} >= {"x", "y", "circle"}
    # the 1 m circle's points trace back to 1 m from the robot centre
    c1 = next(c for c in grid if c["kind"] == "circle" and c["value_mm"] == 1000.0)
    pts = curves[c1["curve"][0]: c1["curve"][0] + c1["curve"][1]].astype(float)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    x, y, s = trace.ground_from_pixel(calib, pts[:, 0], pts[:, 1])
    assert np.all(s == 0) and np.max(np.abs(np.hypot(x, y) - 1000.0)) < 0.5


def _image_id(server):
    status, ctype, data = request(server, "GET", "/api/state")
    return json.loads(data)["image"]["id"]


def test_invalid_calibration_is_refused_with_the_key(server):
    doc = ref_doc()
    doc["ground"]["tilt_deg"] = [0.0, 45.0]
    status, res = post(server, "/api/update", {"calib": doc, "image": _image_id(server), "options": {}})
    assert status == 400 and "ground.tilt_deg[1]" in res["error"]
    status, res = post(server, "/api/update", {"calib": ref_doc(), "image": "nope", "options": {}})
    assert status == 400 and "not known" in res["error"]


# -- serving files: nothing outside the assets and the working folder -------

@pytest.mark.parametrize("path", ["/files/../../../../etc/passwd", "/files/%2e%2e/%2e%2e/etc/passwd",
                                  "/files//etc/passwd", "/files/%2Fetc%2Fpasswd", "/files/sub/../../x",
                                  "/files/link-out.txt", "/files/dir-out/secret.txt"])
def test_path_traversal_is_refused(server, path):
    status, ctype, data = request(server, "GET", path)
    assert status == 403, (path, status, data[:200])
    assert b"TOP-SECRET-CONTENT" not in data and b"root:" not in data
    assert "working folder" in json.loads(data)["error"]


def test_files_inside_the_folder_and_own_assets_are_served(server, workdir):
    status, _, data = request(server, "GET", "/files/inside.txt")
    assert status == 200 and data == b"inside the working folder\n"
    # a page in the working folder is served as text, never run as part of the tool
    (workdir / "page.html").write_text("<script>alert(1)</script>")
    status, ctype, data = request(server, "GET", "/files/page.html")
    assert status == 200 and ctype.startswith("text/plain")
    status, ctype, data = request(server, "GET", "/static/app.js")
    assert status == 200 and "javascript" in ctype
    for path in ("/static/../server.py", "/static/%2e%2e/server.py", "/static/nothere.js"):
        assert request(server, "GET", path)[0] == 404
    host, port = server.server_address[:2]
    conn = http.client.HTTPConnection(host, port, timeout=60)
    conn.request("GET", "/")
    res = conn.getresponse()
    page = res.read()
    assert res.status == 200 and b"<canvas" in page
    # and the browser is told so: nothing from another origin, no framing
    csp = res.getheader("Content-Security-Policy")
    assert "default-src 'self'" in csp and "frame-ancestors 'none'" in csp
    # everything is local: no script, style or font from another host
    assert b"http://" not in page and b"https://" not in page and b"//cdn" not in page


def test_open_refuses_paths_out_of_the_folder(server, workdir):
    for name in ("/etc/passwd", "../x.yaml", "dir-out/secret.txt"):
        status, res = post(server, "/api/open", {"name": name})
        assert status == 403, name
    status, res = post(server, "/api/save", {"name": "../escape.yaml", "calib": ref_doc()})
    assert status == 403 and not (workdir.parent / "escape.yaml").exists()


def test_safe_path_unit(tmp_path):
    (tmp_path / "a.yaml").write_text("x")
    assert safe_path(tmp_path, "a.yaml") == (tmp_path / "a.yaml").resolve()
    for bad in ("", "..", "../a.yaml", "/a.yaml", "x/../../a.yaml", "a\x00.yaml"):
        with pytest.raises(RequestError):
            safe_path(tmp_path, bad)


# -- uploads ----------------------------------------------------------------

def test_upload_a_png(server, tmp_path):
    img = np.zeros((200, 300, 3), np.uint8)
    img[50:60, 100:120] = (255, 0, 0)
    write_png(tmp_path / "a.png", img)
    status, ctype, data = request(server, "POST", "/api/upload?name=a.png", (tmp_path / "a.png").read_bytes(),
                                  {"Content-Type": "application/octet-stream"})
    info = json.loads(data)
    assert status == 200 and (info["width"], info["height"]) == (300, 200)
    status, ctype, png = request(server, "GET", f"/api/image?id={info['id']}")
    import cv2

    back = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, img)


@pytest.mark.parametrize("body,what", [(b"hello, not pixels\n", "not an image"),
                                       (b"", "empty file"),
                                       (b"\x89PNG\r\n\x1a\n" + b"\0" * 50, "a.png")])
def test_upload_of_a_non_image_is_refused(server, body, what):
    status, ctype, data = request(server, "POST", "/api/upload?name=a.png", body,
                                  {"Content-Type": "application/octet-stream"})
    assert status == 400
    msg = json.loads(data)["error"]
    assert what in msg and "a.png" in msg


def test_oversized_upload_is_refused(server):
    from catamap.app.engine import MAX_UPLOAD_BYTES

    # refused on the header alone: the answer comes before any of the body is sent
    host, port = server.server_address[:2]
    conn = http.client.HTTPConnection(host, port, timeout=10)
    conn.putrequest("POST", "/api/upload?name=big.png")
    for k, v in (("Content-Type", "application/octet-stream"), ("Content-Length", str(MAX_UPLOAD_BYTES + 10)),
                 ("X-Catamap-Token", server.app.token)):
        conn.putheader(k, v)
    conn.endheaders()
    res = conn.getresponse()
    assert res.status == 413 and "over the limit" in json.loads(res.read())["error"]
    conn.close()


# -- saving -----------------------------------------------------------------

def test_save_keeps_the_previous_version(server, workdir):
    a = calib_mod.reference().with_values({"ground.mirror_height_mm": 690.0})
    b = calib_mod.reference().with_values({"ground.mirror_height_mm": 695.0})
    assert post(server, "/api/save", {"name": "sub/r.yaml", "calib": a.to_dict()})[0] == 200
    status, res = post(server, "/api/save", {"name": "sub/r.yaml", "calib": b.to_dict()})
    assert status == 200 and res["backup"] == "r.yaml~"
    assert calib_mod.load(workdir / "sub/r.yaml") == b
    assert calib_mod.load(workdir / "sub/r.yaml~") == a
    assert "sub/r.yaml" in res["files"]["calibrations"]
    status, res = post(server, "/api/open", {"name": "sub/r.yaml"})
    assert status == 200 and res["calib"]["ground"]["mirror_height_mm"] == 695.0


def test_invalid_save_writes_nothing(server, workdir):
    good = calib_mod.reference().with_values({"ground.mirror_height_mm": 650.0})
    post(server, "/api/save", {"name": "keep.yaml", "calib": good.to_dict()})
    doc = ref_doc()
    doc["camera"]["focal_mm"] = "four"
    status, res = post(server, "/api/save", {"name": "keep.yaml", "calib": doc})
    assert status == 400 and "camera.focal_mm" in res["error"]
    status, res = post(server, "/api/save", {"name": "keep.txt", "calib": ref_doc()})
    assert status == 400 and ".yaml" in res["error"]
    assert calib_mod.load(workdir / "keep.yaml") == good


def test_concurrent_saves_never_corrupt_the_file(server, workdir):
    """Two (here eight) tabs saving at once: last write wins, the file and its
    backup are always complete calibrations."""
    values = [700.0 + i for i in range(8)]
    errors = []
    stop = threading.Event()

    def reader():
        while not stop.is_set():
            p = workdir / "shared.yaml"
            if p.exists():
                try:
                    assert calib_mod.load(p).ground.mirror_height_mm in values
                except Exception as exc:  # noqa: BLE001
                    errors.append(repr(exc))

    def writer(h):
        for _ in range(4):
            doc = calib_mod.reference().with_values({"ground.mirror_height_mm": h}).to_dict()
            status, res = post(server, "/api/save", {"name": "shared.yaml", "calib": doc})
            if status != 200:
                errors.append(res)

    r = threading.Thread(target=reader)
    r.start()
    ts = [threading.Thread(target=writer, args=(h,)) for h in values]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    stop.set()
    r.join()
    assert not errors, errors[:3]
    assert calib_mod.load(workdir / "shared.yaml").ground.mirror_height_mm in values
    assert calib_mod.load(workdir / "shared.yaml~").ground.mirror_height_mm in values
    assert not [p for p in workdir.iterdir() if p.name.endswith(".tmp")]


# -- parse, yaml, export, jobs ----------------------------------------------

def test_parse_and_yaml_round_trip(server):
    text = calib_mod.reference().with_values({"robot.center_offset_mm[1]": 12.5}).to_yaml()
    status, res = post(server, "/api/parse", {"name": "x.yaml", "text": text})
    assert status == 200 and res["calib"]["robot"]["center_offset_mm"] == [0.0, 12.5]
    status, ctype, data = request(server, "POST", "/api/yaml", {"calib": res["calib"]})
    assert status == 200 and calib_mod.loads(data.decode()) == calib_mod.loads(text)
    status, res = post(server, "/api/parse", {"name": "bad.yaml", "text": "catamap: 1\ncamera: [1, 2"})
    assert status == 400 and "bad.yaml" in res["error"]


def test_export_npz_and_lut(server, workdir):
    from catamap.maps.distance_map import load_map
    from catamap.maps.export import read_lut

    calib = calib_mod.reference().with_values({"ground.mirror_height_mm": 720.0})
    status, ctype, data = request(server, "POST", "/api/export",
                                  {"calib": calib.to_dict(), "format": "npz", "save_as": "m.npz"})
    assert status == 200
    dm = load_map(workdir / "m.npz")
    assert (workdir / "m.npz").read_bytes() == data
    u, v = 421, 166
    x, y, st = trace.ground_from_pixel(calib, u, v)
    assert dm.x_mm[v, u] == pytest.approx(float(x), abs=1e-3) and dm.calibration() == calib
    status, ctype, data = request(server, "POST", "/api/export", {"calib": calib.to_dict(), "format": "bin"})
    assert status == 200
    (workdir / "m.bin").write_bytes(data)
    lut = read_lut(workdir / "m.bin")
    assert isinstance(lut, dict)
    status, res = post(server, "/api/export", {"calib": calib.to_dict(), "format": "csv"})
    assert status == 400


def test_jobs_refuse_unknown_kinds_images_and_missing_modules(server):
    state = json.loads(request(server, "GET", "/api/state")[2])
    iid = state["image"]["id"]
    status, res = post(server, "/api/job", {"kind": "rm -rf", "calib": ref_doc(), "image": iid})
    assert status == 400 and "unknown job kind" in res["error"]
    status, res = post(server, "/api/job", {"kind": "autocal", "calib": ref_doc(), "image": "gone"})
    assert status == 400 and "not known" in res["error"]
    assert request(server, "GET", "/api/job?id=nope")[0] == 404
    for kind in ("autocal", "selfcal"):
        if not state["modules"][kind]["available"]:
            status, res = post(server, "/api/job", {"kind": kind, "calib": ref_doc(), "image": iid})
            assert status == 400 and kind in res["error"]


# -- the command ----------------------------------------------------------------

def test_command_defaults_to_localhost_and_reports_bad_files(tmp_path):
    args = build_parser().parse_args(["app"])
    assert args.host == "127.0.0.1" and args.port == 8765 and args.calib is None and args.image is None
    out = subprocess.run([sys.executable, "-m", "catamap", "app", "--calib", str(tmp_path / "none.yaml"),
                          "--port", "0"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "none.yaml" in out.stderr and "no such file" in out.stderr
    bad = tmp_path / "notes.png"
    bad.write_text("not an image")
    out = subprocess.run([sys.executable, "-m", "catamap", "app", "--image", str(bad), "--port", "0"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "notes.png" in out.stderr


def test_command_prints_the_address_and_serves(tmp_path):
    img = tmp_path / "frame.png"
    write_png(img, gradient_image())
    proc = subprocess.Popen([sys.executable, "-m", "catamap", "app", "--image", str(img), "--port", "0",
                             "--workdir", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert "http://127.0.0.1:" in line
        url = line.split("open ", 1)[1].split()[0]
        port = int(url.rsplit(":", 1)[1].strip("/"))
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
        conn.request("GET", "/api/state")
        state = json.loads(conn.getresponse().read())
        assert state["image"]["name"] == "frame.png" and state["workdir"] == str(tmp_path.resolve())
    finally:
        proc.terminate()
        proc.wait(timeout=30)
