"""Features against truth: rendered robots (the renderer's ground truth),
the real frames of ../shared/data/real, and frames with no mirror."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from catamap.detect.errors import NoMirrorError
from catamap.detect.features import find_features
from catamap.detect.mask import mask_from_features
from catamap.detect.planes import planes
from catamap.detect.posts import _line_inliers, post_angles_about
from catamap.detect.rim import find_rim
from catamap.model import calibration as calib_mod
from catamap.model import presets as knock
from catamap.synth import render
from catamap.util.fit2d import fit_ellipse

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"


def _angle_diff(a, b):
    return (np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0


@pytest.fixture(scope="module")
def rendered():
    """The reference robot at default noise, a random knock at double noise."""
    ref = calib_mod.reference()
    out = {}
    out["reference"] = render.render(ref, "reference")
    out["knock7x2"] = render.render(knock.random_knock(ref, 7), "knocked", noise_scale=2.0)
    return out


@pytest.mark.parametrize("name", ["reference", "knock7x2"])
def test_rim_posts_mask_on_rendered_robots(rendered, name):
    img, truth = rendered[name]
    f = find_features(img, calib_mod.reference())
    d = f.to_dict()
    rim = d["rim"]
    assert np.hypot(*(np.array(rim["center_px"]) - truth["rim_center_px"])) < 0.3
    assert abs(rim["radius_px"] - truth["rim_radius_px"]) < 0.3
    # the reference robot's rim is cut off at the top and bottom of the frame
    assert 0.5 < rim["visible_fraction"] < 0.9
    # post angles about the true lens centre (the calibration's is tested in test_autocal)
    posts = post_angles_about(d["posts"], truth["lens_center_px"])
    assert len(posts) == 3
    got = np.sort([p["angle_deg"] for p in posts])
    assert np.max(np.abs(_angle_diff(got, np.sort(truth["post_angles_deg"])))) < 0.5
    m = mask_from_features(d["image_size_px"], d)
    tm = truth["mask"]
    iou = ((m == 1) & (tm == 1)).sum() / ((m == 1) | (tm == 1)).sum()
    assert iou >= 0.98


def test_rim_without_a_calibration(rendered):
    """The first guess from the image alone (dark mount, bright mirror)."""
    img, truth = rendered["knock7x2"]
    rim = find_rim(planes(img), None, planes_enc=planes(img, gamma=1.0))
    assert np.hypot(*(np.array(rim["center_px"]) - truth["rim_center_px"])) < 0.3
    assert abs(rim["radius_px"] - truth["rim_radius_px"]) < 0.3


def test_rim_of_a_mirror_that_does_not_fill_the_frame():
    """A shorter focal length: the mirror is a disc in a mostly dark frame
    (the median pixel is the mount's), so the mount and the mirror are split
    by Otsu's threshold; the rim is found from the image alone, whether it
    is given as an image or as planes."""
    small = calib_mod.reference().with_values({"camera.focal_mm": 0.7 * calib_mod.reference().camera.focal_mm})
    img, truth = render.render(small, "reference")
    for rim in (find_rim(img), find_rim(planes(img), None, planes_enc=planes(img, gamma=1.0))):
        assert np.hypot(*(np.array(rim["center_px"]) - truth["rim_center_px"])) < 0.5
        assert abs(rim["radius_px"] - truth["rim_radius_px"]) < 0.5


def test_lens_reflection_is_where_the_lens_axis_is_seen(rendered):
    """The white lens's reflection is centred on the pixel whose reflected ray
    comes back along the lens axis (rim_lens.lens_image of the true
    calibration): the physics the parameter solve relies on."""
    from catamap.calibrate import rim_lens

    img, truth = rendered["knock7x2"]
    f = find_features(img, calib_mod.reference())
    true_c = calib_mod.loads(truth["calibration_yaml"])
    assert np.hypot(*(np.array(f.lens["center_px"]) - rim_lens.lens_image(true_c))) < 0.3
    assert f.lens["visible"]


def test_lens_when_a_field_line_runs_up_to_the_body():
    """A robot standing on the halfway line: the white line meets the body's
    edge within the lens search window, with an edge as strong as the
    lens's.  The lens is still found (the first pass keeps the better of the
    strongest and the first strong edge per ray)."""
    img, truth = render.render(knock.random_knock(calib_mod.reference(), 10), "reference")
    f = find_features(img, calib_mod.reference())
    assert np.hypot(*(np.array(f.lens["center_px"]) - truth["lens_center_px"])) < 0.3
    assert abs(_angle_diff(f.body["heading_deg"], truth["heading_deg"])) < 2.0


@pytest.mark.parametrize("seed", [9, 12])
def test_rim_of_a_strong_knock_beyond_the_calibration_window(seed):
    """Knocks within MODEL.md's ranges that move the rim's image farther
    than the calibration guess's first window (radius 326 and 244 px against
    the reference's 273): the image's own guess takes over."""
    img, truth = render.render(knock.random_knock(calib_mod.reference(), seed), "knocked")
    rim = find_features(img, calib_mod.reference(), posts=False, body=False).rim
    assert np.hypot(*(np.array(rim["center_px"]) - truth["rim_center_px"])) < 0.3
    assert abs(rim["radius_px"] - truth["rim_radius_px"]) < 0.3


def test_a_post_line_drops_the_section_that_something_else_crosses():
    """A post seen in the mirror ends inside the rim; the section beyond its
    end, where a field line crosses, gives a centre point 4.6 px off the
    post (independent frame 5). That point is dropped; clean ones are kept."""
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 120.0, 26)
    u, v = 50.0 + 0.8 * t, 40.0 + 0.6 * t
    n = rng.normal(0.0, 0.1, t.size)
    u, v = u - 0.6 * n, v + 0.8 * n
    assert _line_inliers(u, v).all()
    v2 = v.copy()
    u2 = u.copy()
    u2[-1], v2[-1] = u[-1] + 0.6 * 4.6, v[-1] - 0.8 * 4.6
    keep = _line_inliers(u2, v2)
    assert not keep[-1] and keep[:-1].all()


def test_post_cut_by_the_frame_is_found():
    """A CCD offset puts the lens 35 px below the image centre: the bottom
    post leaves the frame before half its length and is judged on its
    in-frame radii beyond its top."""
    img, truth = render.render(knock.random_knock(calib_mod.reference(), 16), "knocked")
    f = find_features(img, calib_mod.reference())
    posts = post_angles_about(f.to_dict()["posts"], truth["lens_center_px"])
    got = np.sort([p["angle_deg"] for p in posts])
    assert got.size == 3
    assert np.max(np.abs(_angle_diff(got, np.sort(truth["post_angles_deg"])))) < 0.5


def test_gamma_is_undone_before_edges():
    """A blurred step rendered in linear light and gamma-encoded: the edge
    found in linear values is at the true edge; in encoded values it moves
    towards the dark side (why planes() linearises)."""
    import cv2

    H, W = 480, 640
    vv, uu = np.mgrid[0:H, 0:W].astype(float)
    r = np.hypot(uu - 321.3, vv - 238.7)
    lin = np.clip(0.5 - (r - 200.0) / 1.0, 0, 1) * 0.8 + 0.002  # antialiased disc, linear light
    lin = cv2.GaussianBlur(lin, (0, 0), 1.5)
    enc = np.round(255 * lin ** (1 / 2.2)).astype(np.uint8)
    img = np.dstack([enc] * 3)
    good = find_rim(planes(img), (321, 239, 201), planes_enc=planes(img, gamma=1.0))
    bad = find_rim(planes(img, gamma=1.0), (321, 239, 201))
    assert abs(good["radius_px"] - 200.0) < 0.05
    assert bad["radius_px"] - 200.0 > 0.1


@pytest.mark.parametrize("guess", [None, (321, 239, 230)])
def test_a_bright_ring_just_inside_the_rim_is_not_the_rim(guess):
    """A dim mirror edge (a grey band 8 px wide) between a bright ring of the
    scene and the dark mount (boards_stress seed 1000, case 3): in linear
    light the ring's edge is the stronger, but the rim is the edge beyond
    which the ray turns dark. A ring 8 px inside took the rim before."""
    import cv2

    H, W = 480, 640
    vv, uu = np.mgrid[0:H, 0:W].astype(float)
    r = np.hypot(uu - 321.3, vv - 238.7)
    lin = np.where(r < 232.0, 0.15, np.where(r < 236.0, 0.9, np.where(r < 244.0, 0.12, 0.004)))
    lin = cv2.GaussianBlur(lin, (0, 0), 0.8)
    enc = np.round(255 * lin ** (1 / 2.2)).astype(np.uint8)
    img = np.dstack([enc] * 3)
    rim = find_rim(img, guess)
    assert abs(rim["radius_px"] - 244.0) < 0.2, rim["radius_px"]
    assert np.hypot(rim["center_px"][0] - 321.3, rim["center_px"][1] - 238.7) < 0.2


def test_no_mirror_is_an_error():
    rng = np.random.default_rng(0)
    H, W = 480, 640
    chess = (np.kron(np.indices((12, 16)).sum(0) % 2, np.ones((40, 40))) * 255).astype(np.uint8)
    for img in (np.full((H, W, 3), 128, np.uint8), np.dstack([chess] * 3),
                rng.integers(0, 256, (H, W, 3)).astype(np.uint8)):
        for c in (None, calib_mod.reference()):
            with pytest.raises(NoMirrorError, match="no mirror"):
                find_features(img, c)


def _real(name):
    p = REAL / name
    if not p.exists():
        pytest.skip(f"real images not found at {REAL} (the shared data folder beside the repo)")
    from catamap.util.fileio import read_image

    return read_image(p)


def test_nubot_rim_agrees_with_the_team_roi():
    img = _real("nubot-robot1-field-a.png")
    f = find_features(img)
    cu, cv = f.rim["center_px"]
    r = f.rim["radius_px"]
    # the team's hand-set ROI: centre col 249, row 235, radius 239 (within a few px)
    assert np.hypot(cu - 249, cv - 235) < 5.0 and abs(r - 239) < 2.0
    # the data README's measurement of this frame: (250, 231), radius about 239.5
    assert np.hypot(cu - 250, cv - 231) < 1.5 and abs(r - 239.5) < 1.5
    # the team's inner-hole radius is 47 px: the dark hole is found as the lens
    assert abs(f.lens["radius_px"] - 47) < 4 and not f.lens["visible"]
    # the rim centre is not the team's calibrated optical centre (242.96, 241.07)
    assert np.hypot(cu - 242.96, cv - 241.07) > 8


def test_nubot_frame_b_rim():
    """Frame b is framed differently: its rim is 10 px from the ROI's centre
    (the ROI was set on another frame); it must still be a 239 px circle
    fitted to 95 % of its visible edge."""
    img = _real("nubot-robot1-field-b.png")
    f = find_features(img)
    assert abs(f.rim["radius_px"] - 239) < 2.0
    assert f.rim["support_fraction"] > 0.9 and f.rim["rms_px"] < 1.2
    # its left edge touches the frame's left border (u = 2 in the image)
    assert abs(f.rim["center_px"][0] - f.rim["radius_px"] - 2) < 3


def test_carpet_posts_and_body():
    img = _real("cnc-carpet-rings.png")
    f = find_features(img)
    # the three support posts, by eye at about 30, 150 and 270 degrees
    ang = np.sort([p["angle_deg"] for p in f.posts])
    assert len(ang) == 3
    assert np.max(np.abs(_angle_diff(ang, [30, 150, 270]))) < 3.0
    # the rim is mostly outside this frame: only the corners show it
    assert f.rim["visible_fraction"] < 0.35 and 270 < f.rim["radius_px"] < 300
    # the robot's top: the dark square at the centre (about 40 px half-size)
    assert f.body is not None
    assert np.hypot(f.body["center_px"][0] - 231, f.body["center_px"][1] - 229) < 8
    assert 25 < f.body["radius_px"] < 55


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "catamap", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True)


def test_features_command_writes_json_overlay_mask(tmp_path, rendered):
    from catamap.util.fileio import read_image, write_png

    img, truth = rendered["reference"]
    write_png(tmp_path / "frame.png", img)
    calib_mod.reference().save(tmp_path / "ref.yaml")
    r = _cli("features", "frame.png", "--calib", "ref.yaml", "-o", "f.json", "--overlay", "ov.png",
             "--mask", "m.png", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp_path / "f.json").read_text())
    assert d["image_size_px"] == [640, 480]
    for key in ("rim", "lens", "body", "posts"):
        assert key in d
    assert abs(d["body"]["heading_deg"] - 90.0) < 0.5
    assert len(d["body"]["outline_px"]) > 100 and len(d["posts"]) == 3
    m = read_image(tmp_path / "m.png", grey=True)
    assert set(np.unique(m)) <= {0, 255}
    assert read_image(tmp_path / "ov.png").shape == (480, 640, 3)


def test_features_command_bad_input_writes_nothing(tmp_path):
    from catamap.util.fileio import write_png

    write_png(tmp_path / "blank.png", np.full((480, 640, 3), 90, np.uint8))
    (tmp_path / "cut.png").write_bytes((tmp_path / "blank.png").read_bytes()[:200])
    write_png(tmp_path / "small.png", np.full((100, 120, 3), 90, np.uint8))
    calib_mod.reference().save(tmp_path / "ref.yaml")
    for name, extra, msg in (("blank.png", [], "no mirror"), ("cut.png", [], "truncated"),
                             ("small.png", ["--calib", "ref.yaml"], "expects 640 x 480")):
        r = _cli("features", name, *extra, "-o", "f.json", "--mask", "m.png", cwd=tmp_path)
        assert r.returncode != 0 and msg in r.stderr, (name, r.stderr)
        assert not (tmp_path / "f.json").exists() and not (tmp_path / "m.png").exists()


def test_rim_ellipse_angle_convention():
    """An ellipse drawn with its long axis at 30 degrees (image convention,
    counter-clockwise as displayed) is reported at 30 degrees."""
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    a, b, th = 250.0, 240.0, np.radians(30.0)
    x, y = a * np.cos(t), b * np.sin(t)
    u = 320 + x * np.cos(th) - y * np.sin(th)
    v = 240 - (x * np.sin(th) + y * np.cos(th))   # v down
    e = fit_ellipse(u, v)
    assert abs(e["angle_deg"] - 30.0) < 0.1
    assert abs(e["semi_axes_px"][0] - a) < 0.1 and abs(e["semi_axes_px"][1] - b) < 0.1
