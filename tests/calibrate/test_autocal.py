"""Parameters from features against the true calibration, the full
automatic mode, its command and its report."""

from __future__ import annotations

import base64
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from catamap.calibrate import body_plane, from_features, pipeline, rim_lens
from catamap.detect.features import find_features
from catamap.maps import analysis
from catamap.model import calibration as calib_mod
from catamap.model import presets as knock
from catamap.synth import render

INDEPENDENT = Path(__file__).resolve().parents[3] / "shared" / "data" / "independent"


def test_thin_lens_matches_model_md():
    """MODEL.md: B = 2.54 mm, G/B = 27.6, g = 130 mm for the reference robot."""
    ref = calib_mod.reference()
    r = analysis.rim_in_image(ref)["radius_px"]
    tl = rim_lens.thin_lens(r, ref)
    assert abs(tl["B_mm"] - 2.54) < 0.01
    assert abs(tl["magnification"] - 27.6) < 0.1
    assert abs(tl["g_mm"] - 130.0) < 0.5
    assert abs(tl["mtf_mm"] - (tl["g_mm"] - 15.55)) < 0.01


def test_rim_lens_posts_solve_recovers_the_knock():
    """Exact observations of a knocked robot (its own predicted rim, lens
    reflection and posts' vanishing point) give back its mtf, CCD offset,
    mirror-axis offset and sensor tilt from the reference start."""
    ref = calib_mod.reference()
    true = knock.random_knock(ref, 11)
    # keep what the image cannot give (focal length, distortion) at the base's values
    true = true.with_values({"camera.focal_mm": ref.camera.focal_mm,
                             "lens.radial_correction": list(ref.lens.radial_correction)})
    obs = rim_lens.predict_rim_lens(true, with_vanishing=True)
    vu, vv = obs[5], obs[6]
    # three post lines through the vanishing point
    # (posts between the lens and the mirror, their tops found on it)
    posts = [{"line_px": [vu + 100 * np.cos(a), vv + 100 * np.sin(a), np.cos(a), np.sin(a)], "top_found": True}
             for a in (0.3, 2.4, 4.4)]
    rim = {"center_px": [obs[0], obs[1]], "radius_px": obs[2]}
    lens = {"center_px": [obs[3], obs[4]]}
    start = ref.with_values({"camera.ccd_rotation_deg": [true.camera.ccd_rotation_deg[0], 0.0, 0.0]})
    c, res, _ = rim_lens.solve_rim_lens(start, rim, lens, posts=posts)
    assert np.max(np.abs(res)) < 0.01
    assert abs(c.mirror.apex_height_mm - true.mirror.apex_height_mm) < 0.05
    for k in ("camera.ccd_offset_mm[0]", "camera.ccd_offset_mm[1]"):
        assert abs(c.get(k) - true.get(k)) < 2e-4
    for k in ("mirror.axis_offset_mm[0]", "mirror.axis_offset_mm[1]"):
        assert abs(c.get(k) - true.get(k)) < 0.02
    for k in ("camera.ccd_rotation_deg[1]", "camera.ccd_rotation_deg[2]"):
        assert abs(c.get(k) - true.get(k)) < 0.02
    # one top found is neither kind: no tilt from the posts
    one_top = [dict(p, top_found=i == 0) for i, p in enumerate(posts)]
    assert rim_lens.posts_seen(one_top) is None
    assert rim_lens.tilt_vanishing_point(one_top, lens) is None
    assert rim_lens.tilt_vanishing_point(posts, lens) is not None
    # lines through one point miss it by nothing; one moved 12 px off, by more than 4 px
    assert rim_lens.posts_miss_px(posts, (vu, vv)) < 1e-9
    off = [dict(p) for p in posts]
    x0, y0, dx, dy = off[0]["line_px"]
    off[0]["line_px"] = [x0 - 12.0 * dy, y0 + 12.0 * dx, dx, dy]
    assert rim_lens.posts_miss_px(off, rim_lens.posts_vanishing_point(off)) > 4.0


def test_rim_lens_solve_recovers_the_knock_from_posts_seen_in_the_mirror():
    """Posts beyond the rim, seen only in the mirror (no top on it), meet
    where their reflections do; that point, with the rim and the lens
    centre, gives the sensor tilt and the mirror-axis offset apart. The
    direct posts' model read from the same lines would not."""
    ref = calib_mod.reference()
    true = knock.random_knock(ref, 11)
    true = true.with_values({"camera.focal_mm": ref.camera.focal_mm,
                             "lens.radial_correction": list(ref.lens.radial_correction)})
    azimuths = (10.0, 130.0, 250.0)
    obs = rim_lens.predict_rim_lens(true, with_vanishing=True, mirror_posts_deg=azimuths)
    direct = rim_lens.predict_rim_lens(true, with_vanishing=True)
    assert np.hypot(*(obs[5:7] - direct[5:7])) > 3.0
    rim = {"center_px": [obs[0], obs[1]], "radius_px": obs[2]}
    lens = {"center_px": [obs[3], obs[4]]}
    # each post's line: through the meeting point and the image of a point of the post
    rho = rim_lens.MIRROR_POST_RADIUS_RIMS * true.mirror.rim_radius_mm
    mcx, mcz = true.mirror.axis_offset_mm
    a = np.radians(azimuths)
    pts = np.c_[mcx + rho * np.sin(a), np.full(3, true.mirror.apex_height_mm - 60.0), mcz + rho * np.cos(a)]
    u, v, st = rim_lens.pixel_from_scene_point(true, pts)
    assert (st == 0).all()
    posts = [{"line_px": [uu, vv, *((np.r_[uu, vv] - obs[5:7]) / np.hypot(uu - obs[5], vv - obs[6]))],
              "top_found": False} for uu, vv in zip(u, v)]
    assert rim_lens.posts_seen(posts) == "mirror"
    start = ref.with_values({"camera.ccd_rotation_deg": [true.camera.ccd_rotation_deg[0], 0.0, 0.0]})
    got = rim_lens.mirror_post_azimuths(start, posts)
    assert max(abs((g - t + 180) % 360 - 180) for g, t in zip(got, azimuths)) < 5.0
    c, res, _ = rim_lens.solve_rim_lens(start, rim, lens, posts=posts)
    assert np.max(np.abs(res)) < 0.01
    for k in rim_lens.TILT_KEYS:
        assert abs(c.get(k) - true.get(k)) < 0.05
    for k in ("mirror.axis_offset_mm[0]", "mirror.axis_offset_mm[1]"):
        assert abs(c.get(k) - true.get(k)) < 0.1
    # read as posts seen directly, the same lines give another tilt
    wrong, _, _ = rim_lens.solve_rim_lens(start, rim, lens, posts=[dict(p, top_found=True) for p in posts])
    assert max(abs(wrong.get(k) - true.get(k)) for k in rim_lens.TILT_KEYS) > 0.2


def test_posts_seen_in_the_mirror_meet_on_the_lens_centre_of_a_centred_robot():
    """Physics: with the pinhole on the mirror axis and the sensor square to
    it, a line parallel to the axis reflects within its plane through the
    axis, so every post's reflection is a radial line through the axis's
    image, which is also where the lens sees itself."""
    ref = calib_mod.reference()
    meet = rim_lens.mirror_posts_meet(ref, (0.0, 120.0, 240.0))
    pred = rim_lens.predict_rim_lens(ref, with_vanishing=True)
    assert np.hypot(meet[0] - pred[5], meet[1] - pred[6]) < 0.01
    assert np.hypot(meet[0] - pred[3], meet[1] - pred[4]) < 0.05


@pytest.mark.skipif(not INDEPENDENT.is_dir(), reason="../shared/data/independent is absent")
def test_the_other_renderers_posts_are_seen_in_the_mirror_and_meet_where_their_reflections_do():
    """Its posts stand 62 mm from the axis, beyond the 35 mm rim: their
    images run to the body with no top on the mirror, and meet (0.7 px at
    most, measured) where the reflections of lines parallel to the axis do
    through each frame's truth, not where directly seen posts would (2.6 to
    18 px away on five of the six frames)."""
    for i in range(6):
        img = cv2.cvtColor(cv2.imread(str(INDEPENDENT / f"synth{i}.png")), cv2.COLOR_BGR2RGB)
        true = calib_mod.load(str(INDEPENDENT / f"synth{i}.yaml"))
        f = find_features(img, calib_mod.reference())
        assert len(f.posts) == 3 and rim_lens.posts_seen(f.posts) == "mirror"
        assert f.to_dict()["posts_seen"] == "mirror"
        vp = rim_lens.tilt_vanishing_point(f.posts, f.lens_seen())
        meet = rim_lens.mirror_posts_meet(true, rim_lens.mirror_post_azimuths(true, f.posts))
        assert np.hypot(vp[0] - meet[0], vp[1] - meet[1]) < 1.0
        direct = rim_lens.predict_rim_lens(true, with_vanishing=True)[5:7]
        if np.hypot(*(direct - meet)) > 2.0:
            assert np.hypot(vp[0] - direct[0], vp[1] - direct[1]) > 2.0


@pytest.fixture(scope="module")
def knocked_frame():
    ref = calib_mod.reference()
    c = knock.random_knock(ref, 7)
    img, truth = render.render(c, "knocked", noise_scale=2.0)
    return c, img, truth


def test_alpha_and_robot_centre_from_the_true_outline(knocked_frame):
    """The renderer's true body outline, traced with the true calibration but
    alpha and the robot offset zeroed, gives back alpha and (ox, oy)."""
    c, img, truth = knocked_frame
    outline = truth["body_outline_px"]
    start = c.with_values({"camera.ccd_rotation_deg": [0.0, c.camera.ccd_rotation_deg[1], c.camera.ccd_rotation_deg[2]],
                           "robot.center_offset_mm": [0.0, 0.0]})
    top = c.ground.mirror_height_mm - c.mirror.apex_height_mm - truth["robot_top_height_mm"]
    a, err = body_plane.alpha_from_body(start, outline, top_below_pinhole_mm=top)
    assert abs(a - c.camera.ccd_rotation_deg[0]) < 0.05
    s2 = start.with_values({"camera.ccd_rotation_deg": [a, c.camera.ccd_rotation_deg[1], c.camera.ccd_rotation_deg[2]]})
    bp = body_plane.body_on_plane(s2, outline, top_below_pinhole_mm=top)
    assert abs(bp["cx"] - c.robot.center_offset_mm[0]) < 0.5
    assert abs(bp["cy"] - c.robot.center_offset_mm[1]) < 0.5
    assert abs(bp["radius_mm"] - 250.0) < 0.5


def test_front_direction_on_the_true_plane(knocked_frame):
    """The notch's bottom edge, traced onto the robot-top plane with the true
    calibration, points along the robot's +x axis: the front measurement
    that alpha comes from (the half-crossings' midpoint it used before was
    0.5 to 1.4 degrees off on knocked robots)."""
    c, img, truth = knocked_frame
    feats = find_features(img, calib_mod.reference())
    top = c.ground.mirror_height_mm - c.mirror.apex_height_mm - truth["robot_top_height_mm"]
    bp = body_plane.body_on_plane(c, feats.body["outline_px"], top_below_pinhole_mm=top)
    assert abs((bp["front_deg"] + 180.0) % 360.0 - 180.0) < 0.35
    assert abs(bp["front_mm"] - 160.0) < 2.0      # the knocked scene's notch: 250 - 90 mm


def test_full_automatic_mode_on_a_knocked_robot(knocked_frame):
    c, img, truth = knocked_frame
    res = pipeline.calibrate(img, calib_mod.reference(), compute_map=True)
    d = from_features.features_dict(res.features, res.parameters)
    assert np.hypot(*(np.array(d["lens"]["center_px"]) - truth["lens_center_px"])) < 0.5
    assert abs((d["body"]["heading_deg"] - truth["heading_deg"] + 180) % 360 - 180) < 0.5
    got = np.sort([p["angle_deg"] for p in d["posts"]])
    assert np.max(np.abs((got - np.sort(truth["post_angles_deg"]) + 180) % 360 - 180)) < 0.5
    # parameters the image gives, against the truth
    assert abs(res.calib.camera.ccd_offset_mm[0] - c.camera.ccd_offset_mm[0]) < 0.01
    assert abs(res.calib.camera.ccd_offset_mm[1] - c.camera.ccd_offset_mm[1]) < 0.01
    assert abs(res.calib.camera.ccd_rotation_deg[0] - c.camera.ccd_rotation_deg[0]) < 1.0
    # every key the image gives says which feature gave it
    keys = {"mirror.apex_height_mm", "camera.ccd_offset_mm[0]", "robot.center_offset_mm[0]"}
    assert keys <= set(res.parameters.values)
    # the map: ground distances against the true map, within 2 m (the focal
    # length and hmf are not in the image, so a few per cent remain)
    dm = res.dmap
    ok = (dm.status == 0) & (truth["status"] == 0)
    rt = np.hypot(truth["x_mm"], truth["y_mm"])
    sel = ok & (rt > 800) & (rt < 2000)
    err = np.hypot(dm.x_mm - truth["x_mm"], dm.y_mm - truth["y_mm"])[sel] / rt[sel]
    assert np.median(err) < 0.08
    # the mask removes the masked labels
    assert (res.mask[truth["mask"] == 0] == 0).mean() > 0.97


def test_report_is_self_contained_html(tmp_path):
    from catamap.report.html import Report

    rep = Report("a <b> & c")
    rep.section("s").paragraph("x < y").table(["k", "v"], [["a", 1.5], ["b", 2]])
    img = np.zeros((8, 10, 3), np.uint8)
    img[2:4, 3:6] = (255, 0, 0)
    rep.image(img, "red")
    html = rep.to_html()
    assert "a &lt;b&gt; &amp; c" in html and "x &lt; y" in html
    m = re.search(r'src="data:image/png;base64,([^"]+)"', html)
    import cv2

    dec = cv2.imdecode(np.frombuffer(base64.b64decode(m.group(1)), np.uint8), cv2.IMREAD_COLOR)
    assert dec.shape == (8, 10, 3) and tuple(dec[3, 4]) == (0, 0, 255)  # BGR
    rep.write(tmp_path / "r.html")
    assert (tmp_path / "r.html").read_text().startswith("<!DOCTYPE html>")


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "catamap", *map(str, args)], cwd=cwd, capture_output=True, text=True)


def test_calibrate_command(tmp_path, knocked_frame):
    from catamap.maps.distance_map import load_map
    from catamap.util.fileio import write_png

    c, img, truth = knocked_frame
    write_png(tmp_path / "frame.png", img)
    r = _cli("calibrate", "frame.png", "-o", "out.yaml", "--map", "map.npz", "--report", "rep.html",
             "--features", "f.json", "--mask", "m.png", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = calib_mod.load(tmp_path / "out.yaml")
    assert abs(out.camera.ccd_offset_mm[0] - c.camera.ccd_offset_mm[0]) < 0.01
    assert "autocal" in out.extra and "mirror.apex_height_mm" in out.extra["autocal"]["keys"]
    # keys the image cannot give are the base's
    assert out.ground.mirror_height_mm == 680.0 and out.camera.focal_mm == 4.56
    dm = load_map(tmp_path / "map.npz")
    assert dm.shape == (480, 640) and (dm.status == 3).any()
    html = (tmp_path / "rep.html").read_text()
    assert html.count("data:image/png;base64,") >= 2 and "mirror.apex_height_mm" in html
    # what the robot top's assumed depth does, in the report
    assert "Robot top: 250.0 mm below the pinhole (assumed" in html and "100 mm of depth moves the centre" in html


def test_calibrate_bad_input_writes_nothing(tmp_path):
    from catamap.util.fileio import write_png

    write_png(tmp_path / "blank.png", np.full((480, 640, 3), 90, np.uint8))
    write_png(tmp_path / "small.png", np.full((464, 482, 3), 90, np.uint8))
    (tmp_path / "cut.png").write_bytes((tmp_path / "blank.png").read_bytes()[:300])
    calib_mod.reference().save(tmp_path / "ref.yaml")
    # with no base a frame of any size is taken (its start comes from the frame); with a base it must match
    for name, base, msg in (("blank.png", (), "no mirror"), ("small.png", (), "no mirror"),
                            ("small.png", ("--base", "ref.yaml"), "expects 640 x 480"), ("cut.png", (), "truncated")):
        r = _cli("calibrate", name, *base, "-o", "out.yaml", "--map", "map.npz", "--report", "r.html", cwd=tmp_path)
        assert r.returncode == 2 and msg in r.stderr, (name, r.stderr)
        assert not any((tmp_path / f).exists() for f in ("out.yaml", "map.npz", "r.html"))


@pytest.mark.skipif(not INDEPENDENT.is_dir(), reason="../shared/data/independent is absent")
def test_a_top_on_the_mirror_axis_does_not_give_the_centre_and_the_users_centre_does(tmp_path, capsys):
    """The other renderer's top is centred on the mirror axis whatever the
    robot centre (frame 5's is 16 mm off it): read from the body, the map is
    15 mm off at 1 m, so the run is doubtful and says why; with the centre
    measured and given, the map is within half the resolution at 1 m and the
    run is good."""
    from catamap.calibrate.evaluate import map_error_by_distance
    from catamap.cli import main
    from catamap.maps.distance_map import compute_map

    true = calib_mod.load(str(INDEPENDENT / "synth5.yaml"))
    frame = str(INDEPENDENT / "synth5.png")
    assert main(["calibrate", frame, "--field", "msl2008", "-o", str(tmp_path / "read.yaml")]) == 3
    assert "centred on the mirror axis" in capsys.readouterr().err
    given = [str(x) for x in true.robot.center_offset_mm]
    assert main(["calibrate", frame, "--field", "msl2008", "-o", str(tmp_path / "given.yaml"),
                 "--center-offset-mm", *given]) == 0
    got = calib_mod.load(str(tmp_path / "given.yaml"))
    assert got.robot.center_offset_mm == pytest.approx(true.robot.center_offset_mm, abs=1e-9)
    assert got.extra["verdict"]["evidence"]["centre"]["source"] == "user"
    assert got.extra["autocal"]["keys"]["robot.center_offset_mm[1]"]["from"] == "user"
    t = compute_map(true)
    at_1m = map_error_by_distance(got, t.x_mm, t.y_mm, t.status, radii_mm=(1000,))[0]
    assert at_1m["median_mm"] < 0.5 * at_1m["resolution_mm_per_px"]


def test_the_body_radius_gives_the_tops_depth_and_with_it_the_centre(tmp_path, capsys):
    """A knocked robot whose top lies 130 mm below the pinhole, not the
    assumed 250: read on the assumed plane its centre comes out more than
    4 mm off, and FEATURES.json says the depth was assumed and what 100 mm
    of it does; with --body-radius-mm (the top's 250 mm) the depth is read
    from the body, within 5 mm, and the centre within a millimetre.  The
    two ways of giving the depth together are refused."""
    import json

    from catamap.cli import main
    from catamap.model import trace
    from catamap.synth.scene import load_scene
    from catamap.util.fileio import write_png

    c = knock.knocked_preset()
    R, O = trace.robot_from_camera(c)
    scene = load_scene("knocked")
    img, _ = render.render(c, scene.replace(robot=dict(scene.robot, top_height_mm=float(-(R @ O)[2]) - 130.0)))
    write_png(tmp_path / "frame.png", img)
    c.save(tmp_path / "base.yaml")
    for name, extra in (("assumed", ()), ("radius", ("--body-radius-mm", "250"))):
        assert main(["calibrate", str(tmp_path / "frame.png"), "--base", str(tmp_path / "base.yaml"),
                     "-o", str(tmp_path / f"{name}.yaml"), "--features", str(tmp_path / f"{name}.json"),
                     *extra]) in (0, 3)
    top = {n: json.loads((tmp_path / f"{n}.json").read_text())["body"]["robot_top"] for n in ("assumed", "radius")}
    err = {n: np.hypot(*np.subtract(calib_mod.load(str(tmp_path / f"{n}.yaml")).robot.center_offset_mm,
                                    c.robot.center_offset_mm)) for n in top}
    assert top["assumed"]["assumed"] and top["assumed"]["top_below_pinhole_mm"] == 250.0 and err["assumed"] > 4.0
    assert top["assumed"]["centre_mm_per_100mm"] > 2.0
    assert not top["radius"]["assumed"] and "body radius 250" in top["radius"]["source"]
    assert abs(top["radius"]["top_below_pinhole_mm"] - 130.0) < 5.0 and err["radius"] < 1.0, (top, err)
    assert main(["features", str(tmp_path / "frame.png"), "--calib", str(tmp_path / "base.yaml"),
                 "-o", str(tmp_path / "f.json"), "--body-radius-mm", "250"]) in (0, None)
    feats_top = json.loads((tmp_path / "f.json").read_text())["body"]["robot_top"]
    assert feats_top["top_below_pinhole_mm"] == pytest.approx(top["radius"]["top_below_pinhole_mm"], abs=1e-6)
    capsys.readouterr()
    for cmd in (["calibrate", str(tmp_path / "frame.png"), "-o", str(tmp_path / "both.yaml")],
                ["features", str(tmp_path / "frame.png"), "--calib", str(tmp_path / "base.yaml"),
                 "-o", str(tmp_path / "both.yaml")]):
        assert main(cmd + ["--top-below-pinhole-mm", "130", "--body-radius-mm", "250"]) == 2
        assert "one way" in capsys.readouterr().err and not (tmp_path / "both.yaml").exists()
