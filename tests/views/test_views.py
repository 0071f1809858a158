"""Bird's-eye view and grid overlay, checked against ground truth.

Test images are painted here from the trace's back-propagation
(``ground_from_pixel`` of supersampled pixels): a pixel is white by the
fraction of its sub-pixels whose ground point lies within 62.5 mm (half a
field line) of a known line or circle.  The views use the forward
projection and cv2 sampling, so these tests check the table, its
interpolation, the frame conventions and the drawing against known ground
positions; each is also run with a wrong calibration to show it can fail.
"""

from __future__ import annotations

import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

from catamap import views
from catamap.model import calibration as calib_mod
from catamap.model import presets as knock
from catamap.model import project, trace
from catamap.synth import render
from catamap.synth.scene import loads_scene
from catamap.util.fit2d import fit_circle

HALF_LINE = 62.5
BG = (40, 110, 40)


def paint(calib, segments=(), circles=(), ss=3):
    """RGB image of white lines (segments x0, y0, x1, y1 and circles cx, cy, r,
    robot frame, mm) 125 mm wide on green, black where the mirror sees no
    ground; also the white coverage (H, W) in [0, 1]."""
    W, H = calib.image_size
    o = (np.arange(ss) + 0.5) / ss - 0.5
    u = np.arange(W)[None, :, None, None] + o[None, None, None, :]
    v = np.arange(H)[:, None, None, None] + o[None, None, :, None]
    x, y, st = trace.ground_from_pixel(calib, u, v)
    d = np.full(x.shape, np.inf)
    for x0, y0, x1, y1 in segments:
        dx, dy = x1 - x0, y1 - y0
        t = np.clip(((x - x0) * dx + (y - y0) * dy) / (dx * dx + dy * dy), 0, 1)
        d = np.minimum(d, np.hypot(x - x0 - t * dx, y - y0 - t * dy))
    for cx, cy, r in circles:
        d = np.minimum(d, np.abs(np.hypot(x - cx, y - cy) - r))
    ok = st == trace.VALID
    cov = ((d <= HALF_LINE) & ok).mean(axis=(2, 3))
    seen = ok.mean(axis=(2, 3))
    img = np.array(BG, float) * (seen - cov)[..., None] + 255.0 * cov[..., None]
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), cov


def whiteness(view):
    """0..1 line weight of a bird's-eye RGBA view (red channel above the green)."""
    r = view[..., 0].astype(float)
    return np.clip((r - BG[0]) / (255.0 - BG[0]), 0, 1) * (view[..., 3] == 255)


@pytest.fixture(scope="module")
def knocked():
    return knock.knocked_preset()


@pytest.fixture(scope="module")
def reference():
    return calib_mod.reference()


LINES_X = (1000.0, -1500.0)      # lines of constant x (mm)
LINES_Y = (1000.0, -2000.0)      # lines of constant y
CIRCLE = (400.0, -600.0, 1500.0)  # off-centre circle


@pytest.fixture(scope="module")
def lines_image(knocked):
    segs = [(x, -6000, x, 6000) for x in LINES_X] + [(-6000, y, 6000, y) for y in LINES_Y]
    return paint(knocked, segments=segs)[0]


@pytest.fixture(scope="module")
def circle_image(knocked):
    return paint(knocked, circles=[CIRCLE, (0.0, 0.0, 1000.0)])


# ---------------------------------------------------------------------------
# Geometry and table
# ---------------------------------------------------------------------------

def test_output_pixel_convention():
    # 600 px side, 10 mm/px: the robot centre is at (299.5, 299.5); 1 m to
    # the front is 100 px up, 1 m to the left is 100 px left
    c, r = views.output_pixel_from_ground([0.0, 1000.0, 0.0], [0.0, 0.0, 1000.0], 600, 10.0)
    np.testing.assert_allclose(c, [299.5, 299.5, 199.5])
    np.testing.assert_allclose(r, [299.5, 199.5, 299.5])
    x, y = views.ground_from_output_pixel(c, r, 600, 10.0)
    np.testing.assert_allclose(x, [0, 1000, 0], atol=1e-9)
    np.testing.assert_allclose(y, [0, 0, 1000], atol=1e-9)
    assert views.output_size(10.0, 6000.0) == 600
    with pytest.raises(ValueError):
        views.output_size(0.0, 6000.0)


@pytest.mark.parametrize("seed", [None, 3, 11])
def test_project_ground_matches_trace(seed, reference):
    """The faster starting points give the trace's own projection."""
    calib = reference if seed is None else knock.random_knock(reference, seed)
    rng = np.random.default_rng(5)
    x, y = rng.uniform(-7000, 7000, (2, 4000))
    u1, v1, s1 = project.pixel_from_ground(calib, x, y)
    u2, v2, s2 = views.project_ground(calib, x, y)
    assert (s1 == s2).mean() > 0.999
    both = (s1 == 0) & (s2 == 0)
    assert both.sum() > 1000
    assert np.abs(u1 - u2)[both].max() < 1e-6 and np.abs(v1 - v2)[both].max() < 1e-6


def test_table_round_trips_and_validity(knocked):
    """Every valid output pixel's table entry traces back to that pixel's
    ground point; validity is exactly pixel_from_ground status 0."""
    mm = 20.0
    t = views.birdseye_table(knocked, mm, 16000.0)
    n = t.size
    assert t.map_u.dtype == np.float32 and t.map_u.shape == (n, n)
    assert 0.2 < t.valid.mean() < 0.95  # the view reaches past the frame
    rows, cols = np.nonzero(t.valid)
    interior = (t.map_u[rows, cols] > 0) & (t.map_u[rows, cols] < 639) & (t.map_v[rows, cols] > 0) & \
               (t.map_v[rows, cols] < 479)
    rows, cols = rows[interior], cols[interior]
    x, y, st = trace.ground_from_pixel(knocked, t.map_u[rows, cols].astype(float), t.map_v[rows, cols].astype(float))
    xt, yt = t.ground_from_output_pixel(cols, rows)
    assert (st == 0).all()
    err = np.hypot(x - xt, y - yt)
    # the cubic interpolation (~0.01 camera px) times up to several hundred
    # mm/px far out (11 m at the corners): a fraction of an output pixel
    assert err.max() < 0.25 * mm, err.max()
    assert np.median(err) < 0.02 * mm
    ue, ve, _ = project.pixel_from_ground(knocked, xt, yt)
    assert np.abs(ue - t.map_u[rows, cols]).max() < 0.02 and np.abs(ve - t.map_v[rows, cols]).max() < 0.02
    cc, rr = np.meshgrid(np.arange(n), np.arange(n))
    xs, ys = t.ground_from_output_pixel(cc, rr)
    _, _, s = project.pixel_from_ground(knocked, xs, ys)
    assert ((s == 0) == t.valid).mean() > 0.9995
    assert np.all(t.map_u[~t.valid] == views.NO_SOURCE)


def test_coarse_table_close_to_exact(knocked):
    exact = views.birdseye_table(knocked, 10.0, 6000.0, coarse=1)
    coarse = views.birdseye_table(knocked, 10.0, 6000.0, coarse=8)
    assert (exact.valid == coarse.valid).mean() > 0.9999
    both = exact.valid & coarse.valid
    assert np.abs(exact.map_u - coarse.map_u)[both].max() < 0.05
    assert np.abs(exact.map_v - coarse.map_v)[both].max() < 0.05


def test_table_cached_per_calibration(knocked, reference):
    a = views.birdseye_table(knocked)
    assert views.birdseye_table(knocked) is a
    assert views.birdseye_table(calib_mod.loads(knocked.to_yaml())) is a
    b = views.birdseye_table(reference)
    assert b is not a and not np.array_equal(a.map_u, b.map_u)


# ---------------------------------------------------------------------------
# Bird's-eye views against truth
# ---------------------------------------------------------------------------

def line_centre_errors(view, mm, value, axis, r_max=2800.0):
    """Error (output px) of the brightness centroid across a straight line
    x = value (axis "x") or y = value, along the line, where r < r_max."""
    n = view.shape[0]
    w = whiteness(view)
    c0 = n / 2 - 0.5 - value / mm  # row (axis x) or column (axis y) of the line
    lo, hi = int(math.floor(c0 - 15)), int(math.ceil(c0 + 15)) + 1
    errs = []
    for k in range(n):
        if axis == "x":
            prof, valid = w[lo:hi, k], view[lo:hi, k, 3] == 255
            along = (n / 2 - 0.5 - k) * mm
        else:
            prof, valid = w[k, lo:hi], view[k, lo:hi, 3] == 255
            along = (n / 2 - 0.5 - k) * mm
        if not valid.all() or math.hypot(value, along) > r_max or prof.sum() < 3:
            continue
        idx = np.arange(lo, hi)
        errs.append((prof * idx).sum() / prof.sum() - c0)
    return np.array(errs)


@pytest.mark.parametrize("method", ["inverse", "splat"])
def test_lines_at_their_true_ground_position(method, knocked, reference, lines_image):
    mm = 10.0
    view = views.birdseye(lines_image, knocked, mm, 6000.0, method=method)
    worst = 0.0
    for axis, values in (("x", LINES_X), ("y", LINES_Y)):
        for value in values:
            e = line_centre_errors(view, mm, value, axis)
            assert e.size > 250, (axis, value, e.size)
            worst = max(worst, np.abs(e).max())
    assert worst < 1.0, worst  # within one output pixel everywhere
    # the same image seen through the uncorrected calibration is off: the
    # true line rows are no longer white
    wrong = views.birdseye(lines_image, reference, mm, 6000.0, method=method)
    for value in LINES_X:
        row = int(round(view.shape[0] / 2 - 0.5 - value / mm))
        cols = np.abs(np.arange(view.shape[1]) - 299.5) < 150
        assert whiteness(view)[row, cols].mean() > 0.9
        assert whiteness(wrong)[row, cols].mean() < 0.6


@pytest.mark.parametrize("method", ["inverse", "splat"])
def test_circle_comes_out_round(method, knocked, circle_image):
    mm = 10.0
    view = views.birdseye(circle_image[0], knocked, mm, 6000.0, method=method)
    w = whiteness(view)
    rows, cols = np.nonzero(w > 0.5)
    x, y = views.ground_from_output_pixel(cols, rows, view.shape[0], mm)
    near = np.abs(np.hypot(x - CIRCLE[0], y - CIRCLE[1]) - CIRCLE[2]) < 150
    cx, cy, r = fit_circle(x[near], y[near])
    assert near.sum() > 2000
    assert abs(r - CIRCLE[2]) < mm, r
    assert math.hypot(cx - CIRCLE[0], cy - CIRCLE[1]) < mm
    # and round: the spread of the distance to the centre is the line's
    rr = np.hypot(x[near] - cx, y[near] - cy)
    assert np.std(rr) < 0.5 * 125


def test_pixel_point_round_trip(knocked):
    """A bright camera pixel shows up at its own ground point."""
    for u0, v0 in ((400.0, 150.0), (250.0, 300.0), (520.0, 260.0)):
        img = np.zeros((480, 640, 3), np.uint8)
        img[int(v0) - 1:int(v0) + 2, int(u0) - 1:int(u0) + 2] = 255
        mm = 5.0
        view = views.birdseye(img, knocked, mm, 8000.0)
        w = view[..., 0].astype(float)
        rows, cols = np.nonzero(w > 0)
        wc = w[rows, cols]
        x, y = views.ground_from_output_pixel((cols * wc).sum() / wc.sum(), (rows * wc).sum() / wc.sum(),
                                              view.shape[0], mm)
        xt, yt, st = trace.ground_from_pixel(knocked, u0, v0)
        assert st == 0
        # the blob's centroid is at the pixel's ground point to within the
        # blob's own asymmetry after the projection (a fraction of its size)
        res = np.hypot(*[a - b for a, b in zip(trace.ground_from_pixel(knocked, u0 + 1, v0)[:2], (xt, yt))])
        assert math.hypot(x - xt, y - yt) < max(mm, 0.3 * res), (u0, v0)
        # and the table entry of that output pixel is the camera pixel
        t = views.birdseye_table(knocked, mm, 8000.0)
        c, r = t.output_pixel_from_ground(xt, yt)
        ci, ri = int(round(float(c))), int(round(float(r)))
        assert abs(t.map_u[ri, ci] - u0) < 1.0 and abs(t.map_v[ri, ci] - v0) < 1.0


def test_orientation_front_top_left_left(reference):
    """A mark at the robot's front-left: in the camera image it is at the top
    right (the mirror reverses the image, MODEL.md), in the bird's-eye view at
    the top left."""
    img, _ = paint(reference, circles=[(1500.0, 1000.0, 40.0)], ss=2)
    w = img[..., 0].astype(float) - BG[0]
    rows, cols = np.nonzero(w > 100)
    assert cols.mean() > 319.5 + 30 and rows.mean() < 239.5 - 30
    view = views.birdseye(img, reference)
    r, c = np.nonzero(whiteness(view) > 0.5)
    assert abs(r.mean() - (299.5 - 150)) < 1.5 and abs(c.mean() - (299.5 - 100)) < 1.5


def test_no_source_is_transparent_never_stale(knocked):
    white = np.full((480, 640, 3), 255, np.uint8)
    t = views.birdseye_table(knocked, 20.0, 16000.0)
    buf = np.full((t.size, t.size, 4), 77, np.uint8)  # stale contents
    view = views.birdseye(white, knocked, table=t, out=buf)
    assert np.all(view[~t.valid] == 0)
    assert np.all(view[t.valid] == 255)  # no blending with the border
    splat = views.birdseye(white, knocked, 20.0, 16000.0, method="splat")
    assert np.all(splat[splat[..., 3] == 0, :3] == 0)
    # the splat fills the same region as the table, up to a thin rim
    assert ((splat[..., 3] == 255) == t.valid).mean() > 0.98
    # masked camera pixels become transparent
    mask = np.ones((480, 640), np.uint8)
    mask[:, 320:] = 0
    m = views.birdseye(white, knocked, table=t, mask=mask)
    assert 0.3 < (m[..., 3] == 255).sum() / t.valid.sum() < 0.7


def test_grey_and_rgba_inputs(knocked, lines_image):
    grey = cv2.cvtColor(lines_image, cv2.COLOR_RGB2GRAY)
    g = views.birdseye(grey, knocked)
    a = views.birdseye(cv2.cvtColor(lines_image, cv2.COLOR_RGB2RGBA), knocked)
    rgb = views.birdseye(lines_image, knocked)
    assert g.shape == a.shape == rgb.shape
    assert np.array_equal(a, rgb)
    with pytest.raises(ValueError):
        views.birdseye(lines_image[:100], knocked)
    with pytest.raises(ValueError):  # a table of another calibration
        views.birdseye(lines_image, knocked, table=views.birdseye_table(calib_mod.reference()))


def test_scale_bar_and_robot_drawn():
    view = np.zeros((600, 600, 4), np.uint8)
    views.draw_scale_bar_and_robot(view, 10.0, robot_radius_mm=250.0)
    # robot outline: a circle of 25 px about the centre
    rows, cols = np.nonzero(view[..., 0] > 128)
    d = np.hypot(cols - 299.5, rows - 299.5)
    ring = d < 60
    assert np.abs(d[ring & (rows > 300)] - 25).max() < 1.5
    # scale bar: 1 m = 100 px along the bottom
    bar = view[580:590, :, 0].max(axis=0) > 128
    assert abs(bar.sum() - 100) <= 3


# ---------------------------------------------------------------------------
# Grid overlay against truth
# ---------------------------------------------------------------------------

def drawn_mask(calib, **kw):
    blank = np.zeros((480, 640, 3), np.uint8)
    out = views.grid_overlay(blank, calib, labels=False, **kw)
    return out.max(axis=2) > 64


def test_grid_circle_passes_over_rendered_circle(knocked, reference, circle_image):
    _, cov = circle_image
    drawn = drawn_mask(knocked, spacing_mm=0, circles_mm=(1000.0,))
    assert drawn.sum() > 1000
    on = cov[drawn] > 0.25
    assert on.mean() > 0.98, on.mean()
    # the curve's own points lie within the white ring (sub-pixel)
    (cur,) = views.grid_curves(knocked, spacing_mm=0, circles_mm=(1000.0,))
    ok = np.isfinite(cur.u)
    u = np.clip(cur.u[ok], 0, 639)
    vv = np.clip(cur.v[ok], 0, 479)
    inside = (cur.u[ok] > 0) & (cur.u[ok] < 639) & (cur.v[ok] > 0) & (cur.v[ok] < 479)
    sampled = cv2.remap(cov.astype(np.float32), u[inside].astype(np.float32)[None],
                        vv[inside].astype(np.float32)[None], cv2.INTER_LINEAR)[0]
    assert (sampled > 0.5).mean() > 0.99
    # the uncorrected calibration draws it elsewhere
    wrong = drawn_mask(reference, spacing_mm=0, circles_mm=(1000.0,))
    assert (cov[wrong] > 0.25).mean() < 0.8


def test_grid_lines_pass_over_rendered_lines(knocked, lines_image):
    cov = (lines_image[..., 0].astype(float) - BG[0]) / (255 - BG[0])
    curves = views.grid_curves(knocked, spacing_mm=500.0, circles_mm=())
    wanted = {("x", v) for v in LINES_X} | {("y", v) for v in LINES_Y}
    seen = 0
    for cur in curves:
        ok = np.isfinite(cur.u) & (cur.u > 0) & (cur.u < 639) & (cur.v > 0) & (cur.v < 479)
        if not ok.any():
            continue
        s = cv2.remap(cov.astype(np.float32), cur.u[ok].astype(np.float32)[None],
                      cur.v[ok].astype(np.float32)[None], cv2.INTER_LINEAR)[0]
        if (cur.kind, cur.value_mm) in wanted:
            seen += 1
            assert (s > 0.5).mean() > 0.97, (cur.kind, cur.value_mm)
        elif cur.kind == "x" and all(abs(cur.value_mm - v) > 200 for v in LINES_X):
            # a grid line far from every painted line of its family crosses
            # the painted lines only where it meets the other family
            assert (s > 0.5).mean() < 0.2
    assert seen == 4


def test_grid_breaks_where_unseen(knocked):
    """Curves break where the mirror does not see the ground (status 1), and
    points seen outside the frame keep the curve running to the edge."""
    # 5 degrees of ground tilt put part of a 9 m circle above the horizon
    tilted = knocked.with_values({"ground.tilt_deg": [5.0, 0.0]})
    curves = views.grid_curves(tilted, spacing_mm=1000.0, circles_mm=(9000.0,), extent_mm=20000.0)
    far = [c for c in curves if c.kind == "circle"][0]
    _, _, st = project.pixel_from_ground(tilted, 9000 * np.cos(np.linspace(0, 2 * np.pi, 200)),
                                       9000 * np.sin(np.linspace(0, 2 * np.pi, 200)))
    assert 0.1 < (st == 1).mean() < 0.5
    assert 0.1 < np.isnan(far.u).mean() < 0.5
    assert len(far.runs()) in (1, 2)  # one unseen arc (two runs if it wraps)
    curves = views.grid_curves(knocked, spacing_mm=1000.0, circles_mm=(), extent_mm=20000.0)
    x0 = [c for c in curves if c.kind == "y" and c.value_mm == 0.0][0]  # runs front to back
    runs = x0.runs()
    assert len(runs) >= 1
    pts = np.vstack(runs)
    off = (pts[:, 0] < -0.5) | (pts[:, 0] > 639.5) | (pts[:, 1] < -0.5) | (pts[:, 1] > 479.5)
    assert off.any() and (~off).any()  # one unbroken run, in and out of the frame


def test_grid_field_lines_for_a_pose(knocked):
    from catamap.synth.field import load_field, robot_from_field

    field = load_field("cambada-lab")
    pose = (300.0, -200.0, math.radians(30.0))
    # paint the field's centre-lines in the robot frame
    segs = []
    for X0, Y0, X1, Y1 in field.segments:
        (x0, x1), (y0, y1) = robot_from_field(pose, [X0, X1], [Y0, Y1])
        segs.append((x0, y0, x1, y1))
    circles = []
    full = [a for a in field.arcs if abs(a[4] - a[3] - 2 * math.pi) < 1e-9]
    for cx, cy, r, _a0, _a1 in full:
        x, y = robot_from_field(pose, cx, cy)
        circles.append((float(x), float(y), r))
    img, cov = paint(knocked, segments=segs, circles=circles, ss=2)
    curves = [c for c in views.grid_curves(knocked, spacing_mm=0, circles_mm=(), field=field, pose=pose)
              if c.kind == "field"]
    assert curves
    u = np.concatenate([c.u for c in curves])
    v = np.concatenate([c.v for c in curves])
    # only the field's own segments and full circles were painted; arcs that
    # are not full circles may be unpainted, so check the painted ones
    n_seg = len(segs)
    us = np.concatenate([c.u for c in curves[:n_seg]])
    vs = np.concatenate([c.v for c in curves[:n_seg]])
    ok = np.isfinite(us) & (us > 1) & (us < 638) & (vs > 1) & (vs < 478)
    assert ok.sum() > 200
    s = cv2.remap(cov.astype(np.float32), us[ok].astype(np.float32)[None], vs[ok].astype(np.float32)[None],
                  cv2.INTER_LINEAR)[0]
    assert (s > 0.5).mean() > 0.97
    out = views.grid_overlay(img, knocked, spacing_mm=0, circles_mm=(), field=field, pose=pose)
    assert (out != img).any() and np.isfinite(u).any() and np.isfinite(v).any()


# ---------------------------------------------------------------------------
# Commands
# ---------------------------------------------------------------------------

def run(*args):
    from catamap.cli import main

    return main([str(a) for a in args])


@pytest.fixture(scope="module")
def knocked_file(tmp_path_factory, knocked):
    p = tmp_path_factory.mktemp("calib") / "knocked.yaml"
    knocked.save(p)
    return p


def test_cli_birdseye_image_folder_video(tmp_path, knocked, knocked_file, lines_image):
    from catamap.util.fileio import write_png

    src = tmp_path / "cam.png"
    write_png(src, lines_image)
    out = tmp_path / "be.png"
    assert run("birdseye", src, knocked_file, "-o", out, "--mm-per-px", 20, "--extent-mm", 8000) == 0
    png = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert png.shape == (400, 400, 4)
    lib = views.birdseye(lines_image, knocked, 20.0, 8000.0)
    # identical away from the drawn scale bar and robot outline
    far = np.zeros((400, 400), bool)
    far[:300, 250:] = True
    assert np.array_equal(cv2.cvtColor(png, cv2.COLOR_BGRA2RGBA)[far], lib[far])
    # a folder of images -> a folder of PNGs
    d = tmp_path / "frames"
    d.mkdir()
    for i in range(3):
        write_png(d / f"f{i}.png", np.roll(lines_image, 4 * i, axis=1))
    od = tmp_path / "views"
    assert run("birdseye", d, "reference", "-o", od, "--method", "splat", "--mm-per-px", 25) == 0
    assert sorted(p.name for p in od.iterdir()) == ["f0.png", "f1.png", "f2.png"]
    # a video -> a video of the same frame count
    vid = tmp_path / "in.avi"
    vw = cv2.VideoWriter(str(vid), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    for i in range(4):
        vw.write(cv2.cvtColor(np.roll(lines_image, 4 * i, axis=1), cv2.COLOR_RGB2BGR))
    vw.release()
    ov = tmp_path / "out.avi"
    assert run("birdseye", vid, knocked_file, "-o", ov, "--mm-per-px", 20) == 0
    cap = cv2.VideoCapture(str(ov))
    frames = 0
    while True:
        ok, f = cap.read()
        if not ok:
            break
        assert f.shape == (300, 300, 3)
        frames += 1
    assert frames == 4


def test_cli_errors_write_nothing(tmp_path, knocked_file, lines_image, capsys):
    from catamap.util.fileio import write_png

    small = tmp_path / "small.png"
    write_png(small, lines_image[:200, :300])
    out = tmp_path / "x.png"
    assert run("birdseye", small, knocked_file, "-o", out) == 2
    assert "640 x 480" in capsys.readouterr().err
    assert run("birdseye", tmp_path / "missing.png", "reference", "-o", out) == 2
    assert run("birdseye", small, "reference", "-o", out, "--mm-per-px", 0) == 2
    # a folder with one bad frame: no output folder at all
    d = tmp_path / "frames"
    d.mkdir()
    write_png(d / "a.png", lines_image)
    write_png(d / "b.png", lines_image[:100])
    assert run("birdseye", d, "reference", "-o", tmp_path / "od") == 2
    assert not (tmp_path / "od").exists()
    assert run("grid", small, "reference", "-o", out) == 2
    good = tmp_path / "good.png"
    write_png(good, lines_image)
    assert run("grid", good, "reference", "-o", out, "--pose", "0,0,0") == 2
    assert "--field" in capsys.readouterr().err
    assert run("grid", good, "reference", "-o", out, "--circles-mm", "1000,x") == 2
    assert run("grid", good, "reference", "-o", out, "--field", "no-such-field", "--pose", "0,0,0") == 2
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_cli_grid(tmp_path, knocked, knocked_file, lines_image):
    from catamap.util.fileio import write_png

    src = tmp_path / "cam.png"
    write_png(src, lines_image)
    out = tmp_path / "grid.png"
    assert run("grid", src, knocked_file, "-o", out, "--spacing-mm", 1000, "--circles-mm", "1500",
               "--field", "cambada-lab", "--pose", "100,0,45", "--thickness", 2) == 0
    img = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
    lib = views.grid_overlay(lines_image, knocked, spacing_mm=1000, circles_mm=(1500,),
                             field=__import__("catamap.synth.field", fromlist=["load_field"]).load_field("cambada-lab"),
                             pose=(100.0, 0.0, math.radians(45)), thickness=2)
    assert np.array_equal(img, lib)


def test_cli_help_lists_options():
    out = subprocess.run([sys.executable, "-m", "catamap", "birdseye", "--help"], capture_output=True, text=True)
    assert "--mm-per-px" in out.stdout and "--method" in out.stdout
    out = subprocess.run([sys.executable, "-m", "catamap", "grid", "--help"], capture_output=True, text=True)
    assert "--spacing-mm" in out.stdout and "--pose" in out.stdout


def test_grid_curves_smooth_and_exact(knocked):
    """The drawn curve (40 mm projections refined by a spline) stays within
    0.05 px of a dense (2 mm) forward projection of the same ground line."""
    for kind_value, circles, spacing in ((("circle", 1000.0), (1000.0,), 0), (("x", 500.0), (), 500.0),
                                         (("y", 0.0), (), 500.0)):
        coarse = [c for c in views.grid_curves(knocked, spacing_mm=spacing, circles_mm=circles)
                  if (c.kind, c.value_mm) == kind_value][0]
        dense = [c for c in views.grid_curves(knocked, spacing_mm=spacing, circles_mm=circles, step_mm=2.0)
                 if (c.kind, c.value_mm) == kind_value][0]
        pts = np.vstack(coarse.smooth_runs(4))
        ref = np.vstack(dense.runs())
        from scipy.spatial import cKDTree

        d, _ = cKDTree(ref).query(pts)
        # dense points are ~0.1-0.5 px apart: the distance to the nearest one
        # bounds the distance to the curve by half that spacing
        gap = np.median(np.hypot(*np.diff(ref, axis=0).T))
        assert d.max() < 0.05 + 0.5 * gap, (kind_value, d.max(), gap)


# ---------------------------------------------------------------------------
# On the renderer's images, against its truth
# ---------------------------------------------------------------------------

RINGS_FIELD = """field: 1
name: rings
length_mm: 9000
width_mm: 9000
line_width_mm: 125
border_mm: 1000
circles:
  - {center_mm: [0, 0], outer_radius_mm: 1062.5}   # centre-line radius 1 m
  - {center_mm: [0, 0], outer_radius_mm: 2062.5}   # 2 m
"""


@pytest.fixture(scope="module")
def rendered_knocked():
    image, truth = render.render("knocked", "knocked")
    return image, truth


@pytest.fixture(scope="module")
def rendered_rings(tmp_path_factory):
    d = tmp_path_factory.mktemp("rings")
    (d / "rings.yaml").write_text(RINGS_FIELD)
    scene = loads_scene(f"scene: 1\nname: rings\ncalibration: knocked\nfield: {d / 'rings.yaml'}\n"
                        "pose: {x_mm: 0, y_mm: 0, heading_deg: 0}\nseed: 3\n", "<rings scene>")
    return render.render("knocked", scene)


def luminance(rgb):
    return np.asarray(rgb)[..., :3].astype(np.float32).mean(axis=-1)


def line_offsets_px(view, mm, points, r_max):
    """Across-line offset (output px) of the brightness centroid from each
    truth line-centre point (robot frame) whose neighbourhood is a straight
    piece of line, fully in view: the centroid of the baseline-subtracted
    brightness along the line's normal, +-14 px."""
    from scipy.spatial import cKDTree

    lum = luminance(view)
    alpha = view[..., 3]
    tree = cKDTree(points)
    s = np.arange(-20, 20.5, 0.5)
    offs, radii = [], []
    for p in points:
        r = math.hypot(*p)
        if r > r_max:
            continue
        nb = points[tree.query_ball_point(p, 150.0)]
        if len(nb) < 5:
            continue
        q = nb - nb.mean(axis=0)
        ev, evec = np.linalg.eigh(q.T @ q)
        if ev[0] > 0.02 * ev[1]:  # a crossing or a tight bend: no single normal
            continue
        n = np.array([-evec[1, 1], evec[0, 1]])
        g = p[None] + (s * mm)[:, None] * n[None]
        col, row = views.output_pixel_from_ground(g[:, 0], g[:, 1], view.shape[0], mm)
        col, row = col.astype(np.float32)[None], row.astype(np.float32)[None]
        a = cv2.remap(alpha, col, row, cv2.INTER_NEAREST, borderValue=0)[0]
        if (a < 255).any():  # masked (posts, body) or out of view
            continue
        w = cv2.remap(lum, col, row, cv2.INTER_LINEAR)[0]
        wt = np.clip(w - np.median(np.r_[w[:10], w[-10:]]), 0, None)
        wt[np.abs(s) > 14] = 0
        if wt.sum() > 0:
            offs.append((wt * s).sum() / wt.sum())
            radii.append(r)
    return np.array(offs), np.array(radii)


def test_rendered_line_centres_within_one_output_pixel(rendered_knocked, knocked, reference):
    image, truth = rendered_knocked
    assert calib_mod.loads(truth["calibration_yaml"]) == knocked
    mm = 10.0
    view = views.birdseye(image, knocked, mm, 6000.0, mask=truth["mask"])
    pts = np.asarray(truth["line_points_robot_mm"], float)
    offs, radii = line_offsets_px(view, mm, pts, r_max=2500.0)
    assert offs.size > 150
    assert np.abs(offs).max() < 1.0, np.abs(offs).max()
    # every visible truth point within 3 m shows line colour within 1 px
    lum = luminance(view)
    carpet = np.median(lum[view[..., 3] == 255])
    near = np.hypot(pts[:, 0], pts[:, 1]) < 3000.0
    c, r = views.output_pixel_from_ground(pts[near, 0], pts[near, 1], view.shape[0], mm)
    ci, ri = np.rint(c).astype(int), np.rint(r).astype(int)
    shown = view[ri, ci, 3] == 255
    best = np.max([lum[ri + dr, ci + dc] for dr in (-1, 0, 1) for dc in (-1, 0, 1)], axis=0)
    assert shown.sum() > 300
    assert (best[shown] > carpet + 60).mean() > 0.99
    # the uncorrected calibration misplaces them by several pixels
    wrong = views.birdseye(image, reference, mm, 6000.0, mask=truth["mask"])
    woffs, _ = line_offsets_px(wrong, mm, pts, r_max=2500.0)
    assert np.percentile(np.abs(woffs), 90) > 3.0


def test_rendered_centre_circle_round(rendered_knocked, knocked):
    from catamap.synth.field import load_field, robot_from_field

    image, truth = rendered_knocked
    field = load_field(str(truth["field_name"]))
    (cx, cy, R, _, _), = [a for a in field.arcs if abs(a[4] - a[3] - 2 * math.pi) < 1e-9 and a[2] > 1500]
    pose = truth["pose"]
    xc, yc = (float(v) for v in robot_from_field(pose, cx, cy))
    mm = 10.0
    view = views.birdseye(image, knocked, mm, 6000.0, mask=truth["mask"])
    lum = luminance(view)
    carpet = np.median(lum[view[..., 3] == 255])
    rows, cols = np.nonzero((lum > carpet + 0.5 * (230 - carpet)) & (view[..., 3] == 255))
    x, y = views.ground_from_output_pixel(cols, rows, view.shape[0], mm)
    near = np.abs(np.hypot(x - xc, y - yc) - R) < 120
    # away from the halfway line that crosses the circle
    X, Y = (np.asarray(a) for a in __import__("catamap.synth.field", fromlist=["field_from_robot"])
            .field_from_robot(pose, x, y))
    near &= np.abs(X) > 300
    assert near.sum() > 1500
    fx, fy, fr = fit_circle(x[near], y[near])
    assert abs(fr - R) < mm, (fr, R)
    assert math.hypot(fx - xc, fy - yc) < mm


def test_grid_1m_circle_over_rendered_1m_ring(rendered_rings, knocked, reference):
    image, truth = rendered_rings
    lum = luminance(image)
    mask = truth["mask"]

    def on_ring(calib):
        (cur,) = views.grid_curves(calib, spacing_mm=0, circles_mm=(1000.0,))
        ok = np.isfinite(cur.u) & (cur.u > 1) & (cur.u < 638) & (cur.v > 1) & (cur.v < 478)
        u, v = cur.u[ok], cur.v[ok]
        ok2 = mask[np.rint(v).astype(int), np.rint(u).astype(int)] == 1  # posts hide the ring
        s = cv2.remap(lum, u[ok2].astype(np.float32)[None], v[ok2].astype(np.float32)[None], cv2.INTER_LINEAR)[0]
        carpet = np.median(lum[mask == 1])
        return (s > carpet + 0.5 * (225 - carpet)).mean(), ok2.sum()

    frac, n = on_ring(knocked)
    assert n > 120 and frac > 0.98, frac  # 157 points every 40 mm, a few behind posts
    # the drawn pixels too (the overlay itself, not only its points)
    drawn = drawn_mask(knocked, spacing_mm=0, circles_mm=(1000.0,)) & (mask == 1)
    carpet = np.median(lum[mask == 1])
    assert (lum[drawn] > carpet + 0.3 * (225 - carpet)).mean() > 0.95
    wrong, _ = on_ring(reference)
    assert wrong < 0.7, wrong


def test_warm_started_table_equals_cold(knocked, reference):
    """A table built from the last calibration's node pixels is the table
    built from scratch (a nudged calibration, and a very different one)."""
    nudged = knocked.with_values({"camera.focal_mm": 4.57, "ground.tilt_deg": [1.2, 0.1]})
    for first, second in ((knocked, nudged), (reference, knocked)):
        views.table._LAST_NODES.clear()
        cold = views.table._build_table(second, 20.0, 12000.0, 4)
        views.table._build_table(first, 20.0, 12000.0, 4)
        warm = views.table._build_table(second, 20.0, 12000.0, 4)
        assert np.array_equal(cold.valid, warm.valid)
        assert np.abs(cold.map_u - warm.map_u).max() < 1e-4 and np.abs(cold.map_v - warm.map_v).max() < 1e-4
    # a wrong guess costs time, never a wrong answer
    x, y = np.meshgrid(np.linspace(-5000, 5000, 40), np.linspace(-5000, 5000, 40))
    u1, v1, s1 = project.pixel_from_ground(knocked, x, y)
    u2, v2, s2 = views.project_ground(knocked, x, y, guess=(np.full(x.shape, 5.0), np.full(x.shape, 470.0)))
    assert np.array_equal(s1, s2)
    ok = s1 == 0
    assert np.abs(u1 - u2)[ok].max() < 1e-6 and np.abs(v1 - v2)[ok].max() < 1e-6
