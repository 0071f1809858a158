"""Self-calibration from the field image, floor points, rings and drift,
against the renderer's truth."""

import math

import numpy as np
import pytest

from catamap.calibrate import (
    body_plane,
    drift,
    evaluate,
    field_fit,
    floor_points,
    from_features,
    pipeline,
    pose_search,
    rings,
)
from catamap.cli import main
from catamap.detect.lines import detect_line_pixels
from catamap.model import calibration as calib_mod
from catamap.model import project, trace
from catamap.synth.field import field_from_robot, load_field


@pytest.fixture(scope="module")
def knocked_frame():
    from catamap.synth import render
    from catamap.synth.scene import load_scene

    scene = load_scene("knocked")
    true = render.resolve_calibration(scene.calibration) if getattr(scene, "calibration", None) else None
    from catamap.model.presets import knocked_preset

    true = true or knocked_preset()
    img, truth = render.render(true, scene)
    return img, truth, true


def test_line_pixels_lie_on_the_field_lines(knocked_frame):
    img, truth, true = knocked_frame
    lp = detect_line_pixels(img, truth["mask"])
    assert len(lp) > 1000
    x, y, st = trace.ground_from_pixel(true, lp.u_px, lp.v_px)
    X, Y = field_from_robot(truth["pose"], x, y)
    d = load_field(str(truth["field_name"])).distance_to_lines(X, Y)
    r = np.hypot(x, y)
    near = (st == 0) & (r < 4000)
    # sub-pixel centres: the median mapped point is within a few mm of the
    # line centre, and almost none is off the line
    assert np.median(d[near]) < 10.0
    assert np.mean(d[near] < 62.5) > 0.97


def test_ridge_offset_puts_a_wide_line_back_on_its_centre():
    """Physics of a wide line's image: a 125 mm line across the ray at
    1.5 m images with edges at P(r - w/2) and P(r + w/2); the detector finds
    their image midpoint, which maps nearer the robot than r.  The ridge
    offset moves it back to the line's centre."""
    from catamap.detect.lines import LinePixels, ridge_offsets_mm

    c = calib_mod.reference()
    w = 125.0
    phis = np.radians([0.0, 35.0, 100.0, 210.0])
    out = []
    for r in (1000.0, 1500.0, 2500.0):
        xs = np.concatenate([(r - w / 2) * np.cos(phis), (r + w / 2) * np.cos(phis)])
        ys = np.concatenate([(r - w / 2) * np.sin(phis), (r + w / 2) * np.sin(phis)])
        u, v, st = project.pixel_from_ground(c, xs, ys)
        assert (st == 0).all()
        n = phis.size
        mu, mv = 0.5 * (u[:n] + u[n:]), 0.5 * (v[:n] + v[n:])
        nrm = np.c_[u[n:] - u[:n], v[n:] - v[:n]]
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        lp = LinePixels(mu, mv, np.ones(n), np.ones(n), nrm, np.ones(n))
        x, y, _ = trace.ground_from_pixel(c, mu, mv)
        dx, dy = ridge_offsets_mm(c, lp, w)
        before = np.hypot(x, y) - r
        after = np.hypot(x + dx, y + dy) - r
        assert np.all(before < -0.5)                 # the midpoint maps too near
        assert np.all(np.abs(after) < 0.1 * np.abs(before)), (r, before, after)
        out.append(after)
    assert np.max(np.abs(out)) < 0.2


def test_heading_modulo_90_and_pose_search_with_the_true_calibration(knocked_frame):
    img, truth, true = knocked_frame
    field = load_field(str(truth["field_name"]))
    lp = detect_line_pixels(img, truth["mask"])
    h, strength = pose_search.heading_modulo_90(true, lp)
    assert abs(math.remainder(h - truth["pose"][2], math.pi / 2)) < math.radians(1.5)
    cands = pose_search.search_pose(true, lp, field)
    best = cands[0][0]
    equiv = [tuple(truth["pose"])] + pose_search.symmetric_poses(tuple(truth["pose"]), field)
    assert min(math.hypot(best[0] - q[0], best[1] - q[1]) for q in equiv) < 400


def test_full_chain_from_the_image_alone_beats_the_resolution(knocked_frame):
    """Features, parameters, line pixels, pose search and the fit, from the
    knocked robot's frame alone; then the map error against the true map."""

    img, truth, true = knocked_frame
    field = load_field(str(truth["field_name"]))
    result = pipeline.calibrate(img, calib_mod.reference(), compute_map=False, field_model=field)
    est = result.calib
    fit = result.field_fit
    # the pose is the true one or its symmetric twin
    equiv = [tuple(truth["pose"])] + pose_search.symmetric_poses(tuple(truth["pose"]), field)
    p = fit.poses[0]
    assert min(math.hypot(p[0] - q[0], p[1] - q[1]) for q in equiv) < 60
    rows = evaluate.map_error_by_distance(est, truth["x_mm"], truth["y_mm"], truth["status"])
    for row in rows:
        assert row["count"] > 100
        # below half the resolution everywhere (issue 7's target; the bench
        # reports it on more frames)
        assert row["median_mm"] < 0.5 * row["resolution_mm_per_px"], row
    # and far better than the automatic mode alone
    auto = evaluate.map_error_by_distance(result.features and from_features.parameters_from_features(
        calib_mod.reference(), result.features)[1], truth["x_mm"], truth["y_mm"], truth["status"])
    assert rows[1]["median_mm"] < 0.5 * auto[1]["median_mm"]
    assert "field_fit" in est.extra


def test_floor_points_check_and_fit(tmp_path, capsys, knocked_frame):
    _, _, true = knocked_frame
    rng = np.random.default_rng(2)
    r = rng.uniform(500, 4500, 40)
    a = rng.uniform(-np.pi, np.pi, 40)
    u, v, st = project.pixel_from_ground(true, r * np.cos(a), r * np.sin(a))
    ok = st == 0
    pts = np.c_[u[ok] + rng.normal(0, 0.2, ok.sum()), v[ok] + rng.normal(0, 0.2, ok.sum()),
                (r * np.cos(a))[ok], (r * np.sin(a))[ok]]
    path = tmp_path / "points.csv"
    path.write_text("u,v,x_mm,y_mm\n" + "\n".join(",".join(f"{x:.3f}" for x in row) for row in pts))
    ref = calib_mod.reference()
    before = floor_points.check_points(ref, floor_points.read_points(path))
    out = floor_points.fit_points(ref, floor_points.read_points(path))
    after = floor_points.check_points(out["calib"], floor_points.read_points(path))
    assert np.median(before["error_mm"]) > 100
    assert np.median(after["error_mm"]) < 15
    # every point within twice the resolution, the chapter's criterion
    assert all(row["within_2_resolution"] == 1.0 for row in after["table"])
    ref.save(tmp_path / "ref.yaml")
    assert main(["check", str(tmp_path / "ref.yaml"), str(path)]) == 0
    assert "median mm" in capsys.readouterr().out
    assert main(["fit-points", str(tmp_path / "ref.yaml"), str(path), "-o", str(tmp_path / "fit.yaml")]) == 0
    assert calib_mod.load(tmp_path / "fit.yaml").ground.tilt_deg != (0.0, 0.0)


def test_points_file_errors(tmp_path):
    from catamap.util.fileio import InputError

    p = tmp_path / "p.csv"
    p.write_text("u,v,x_mm,y_mm\n1,2,3\n")
    with pytest.raises(InputError, match="line 2.*four"):
        floor_points.read_points(p)
    p.write_text("1,2,3,nan\n")
    with pytest.raises(InputError, match="line 1"):
        floor_points.read_points(p)
    p.write_text("# nothing\n")
    with pytest.raises(InputError, match="no points"):
        floor_points.read_points(p)


def test_rings_field_is_circles():
    f = rings.rings_field([1000, 2000])
    assert f.distance_to_lines(1500.0, 0.0) == pytest.approx(500.0)
    assert f.distance_to_lines(0.0, -2000.0) == pytest.approx(0.0, abs=1e-9)


def test_two_frames_from_different_poses_are_fitted_jointly(tmp_path, capsys, knocked_frame, monkeypatch):
    from catamap.synth import render
    from catamap.synth.scene import load_scene
    from catamap.util.fileio import write_png

    img, truth, true = knocked_frame
    scene2 = load_scene("knocked").replace(**{"pose.x_mm": 2500.0, "pose.y_mm": 1500.0,
                                              "pose.heading_deg": 120.0})
    img2, _ = render.render(true, scene2)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    write_png(a, img)
    write_png(b, img2)
    out = tmp_path / "joint.yaml"
    seen = []
    real_refine = pipeline.refine
    monkeypatch.setattr(pipeline, "refine", lambda *a, **k: seen.append(real_refine(*a, **k)) or seen[-1])
    assert main(["calibrate", str(a), str(b), "--field", "msl2023", "-o", str(out)]) == 0
    est = calib_mod.load(out)
    rows = evaluate.map_error_by_distance(est, truth["x_mm"], truth["y_mm"], truth["status"])
    for row in rows:
        assert row["median_mm"] < row["resolution_mm_per_px"], row
    assert len(seen[-1].fit.poses) == 2
    # one frame alone without --field cannot be several
    assert main(["calibrate", str(a), str(b), "-o", str(tmp_path / "x.yaml")]) == 2
    assert "give --field" in capsys.readouterr().err


RING_MAT = """field: 1
name: ring-mat
length_mm: 12000
width_mm: 12000
line_width_mm: 125
border_mm: 500
circles:
  - {center_mm: [0, 0], outer_radius_mm: 1062.5}
  - {center_mm: [0, 0], outer_radius_mm: 1562.5}
  - {center_mm: [0, 0], outer_radius_mm: 2062.5}
  - {center_mm: [0, 0], outer_radius_mm: 3062.5}
  - {center_mm: [0, 0], outer_radius_mm: 4062.5}
"""


def test_ring_mat_calibration(tmp_path, capsys, knocked_frame):
    """A mat of rings at 1, 1.5, 2, 3, 4 m (centre lines) rendered around
    the knocked robot, 80 mm off its centre: `catamap rings` from the
    reference calibration."""
    from catamap.synth import render
    from catamap.synth.scene import load_scene
    from catamap.util.fileio import write_png

    _, _, true = knocked_frame
    (tmp_path / "mat.yaml").write_text(RING_MAT)
    scene = load_scene("knocked").replace(field=str(tmp_path / "mat.yaml"),
                                                 **{"pose.x_mm": 80.0, "pose.y_mm": -40.0})
    img, truth = render.render(true, scene)
    write_png(tmp_path / "mat.png", img)
    calib_mod.reference().save(tmp_path / "ref.yaml")
    out = tmp_path / "rings.yaml"
    assert main(["rings", str(tmp_path / "mat.png"), str(tmp_path / "ref.yaml"),
                 "--radii-mm", "1000,1500,2000,3000,4000", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "from the rings' centre" in text
    est = calib_mod.load(out)
    before = evaluate.map_error_by_distance(calib_mod.reference(), truth["x_mm"], truth["y_mm"], truth["status"])
    after = evaluate.map_error_by_distance(est, truth["x_mm"], truth["y_mm"], truth["status"])
    for b, a in zip(before, after):
        assert a["median_mm"] < 0.25 * b["median_mm"], (b, a)
        assert a["median_mm"] < 1.5 * a["resolution_mm_per_px"], a


def test_drift_tells_a_knock_from_a_held_calibration(knocked_frame):
    from catamap.detect.features import find_features

    img, truth, true = knocked_frame
    field = load_field(str(truth["field_name"]))
    feats = find_features(img, true)
    mask = pipeline.ground_mask(feats, true)
    held = drift.drift(true, [img], [mask], field)
    assert not held["moved"]
    assert held["map_shift_mm"][1000] < 10
    # the same frame against the calibration it had before the knock
    before = calib_mod.reference().with_values({"camera.ccd_rotation_deg[0]": true.get("camera.ccd_rotation_deg[0]")})
    moved = drift.drift(before, [img], [pipeline.ground_mask(find_features(img, before), before)], field)
    assert moved["moved"]
    assert moved["residual_before_px"][0] > 2 * moved["residual_after_px"][0]
    assert moved["map_shift_mm"][1000] > 50


def test_field_fit_with_a_calibrated_lens(tmp_path, knocked_frame):
    """The lens calibrated first (its focal length and radial correction in
    the base, here off by the lens calibration's worst measured errors): the
    field fit holds them, and the map meets half the resolution in median
    and 95th percentile.  The front is given (its true image angle), so that
    the test measures the lens hold, not the front detector's spread of a few
    tenths of a degree (bench/selfcal_stress.py measures that)."""

    img, truth, true = knocked_frame
    field = load_field(str(truth["field_name"]))
    k = list(true.lens.radial_correction)
    k[3] += 6.5e-5 / 0.5 ** 3
    base = calib_mod.reference().with_values({"camera.focal_mm": true.camera.focal_mm * 1.0012,
                                              "lens.radial_correction": k})
    res = pipeline.calibrate(img, base, compute_map=False,
                             options=pipeline.Options(fields=(field,), hold_lens=True,
                                                      front_deg=float(truth["heading_deg"])))
    assert res.calib.camera.focal_mm == base.camera.focal_mm
    assert list(res.calib.lens.radial_correction) == k
    held = {h["key"] for h in res.field_fit.held}
    assert set(field_fit.LENS_KEYS) <= held
    for row in evaluate.map_error_by_distance(res.calib, truth["x_mm"], truth["y_mm"], truth["status"]):
        assert row["median_mm"] < 0.5 * row["resolution_mm_per_px"], row
        assert row["p95_mm"] < 0.5 * row["resolution_mm_per_px"], row
    # the flag needs the field and the base it holds
    from catamap.util.fileio import write_png

    write_png(tmp_path / "f.png", img)
    out = tmp_path / "never.yaml"
    assert main(["calibrate", str(tmp_path / "f.png"), "--lens-calibrated", "-o", str(out)]) != 0
    assert not out.exists()


def test_field_fit_uses_the_given_robot_top_plane(knocked_frame):
    """A robot whose top is 200 mm below the pinhole (not the default 250):
    the spin and centre re-derived after the field fit use the plane the
    caller gave, as the automatic mode did."""
    from catamap.synth import render
    from catamap.synth.scene import load_scene

    _, _, true = knocked_frame
    scene = load_scene("knocked").replace(**{"robot.top_height_mm": 370.0})
    img, truth = render.render(true, scene)
    top = true.ground.mirror_height_mm - true.mirror.apex_height_mm - truth["robot_top_height_mm"]
    field = load_field(str(truth["field_name"]))
    errs = {}
    for t in (top, body_plane.TOP_BELOW_PINHOLE_MM):
        res = pipeline.calibrate(img, calib_mod.reference(), compute_map=False, field_model=field,
                                top_below_pinhole_mm=t)
        # the robot centre comes from the outline on that plane: a wrong
        # height scales its offset from the mirror axis
        errs[t] = (math.hypot(*(np.subtract(res.calib.robot.center_offset_mm, true.robot.center_offset_mm))),
                   evaluate.map_error_by_distance(res.calib, truth["x_mm"], truth["y_mm"], truth["status"])[0])
    centre_err, row = errs[top]
    assert centre_err < 1.0, errs
    assert row["median_mm"] < 0.5 * row["resolution_mm_per_px"], row
    assert centre_err < errs[body_plane.TOP_BELOW_PINHOLE_MM][0], errs


def test_field_fit_jacobian_is_least_squares_own(knocked_frame):
    # FieldProblem.jacobian batches the columns; it must give scipy's
    # '2-point' differences with the same relative step
    from scipy.optimize._numdiff import approx_derivative

    img, truth, true = knocked_frame
    field = load_field(str(truth["field_name"]))
    d = detect_line_pixels(img, truth["mask"])
    u, v = d.u_px[:600], d.v_px[:600]
    fr = field_fit.Frame(u_px=u, v_px=v, res_mm_per_px=np.full(u.size, 10.0),
                         pose0=np.asarray(truth["pose"], float),
                         rim=(320.0, 240.0, 230.0), lens=(320.0, 240.0))
    rng = np.random.default_rng(3)
    z = np.concatenate([rng.normal(0, 0.3, len(field_fit.FIT_PARAMS)), [0.01, -0.02, 0.005]])
    z[2] = 0.0   # a zero entry takes scipy's absolute step
    for exact in (False, True):
        probs = []
        for _ in range(2):   # fresh problems: no cache shared
            p = field_fit.FieldProblem(true, [fr], field, field_fit.FIT_PARAMS)
            p.c_px, p.max_range_mm, p.exact = 2.5, 7000.0, exact
            p.fix_far(z)
            probs.append(p)
        free = np.ones(z.size, bool)
        free[4] = False
        J = probs[0].jacobian(z, free)
        zf = z[free]

        def fun(x, p=probs[1], free=free):
            zz = z.copy()
            zz[free] = x
            return p.residuals(zz)

        J0 = approx_derivative(fun, zf, rel_step=field_fit.DIFF_STEP, method="2-point", f0=fun(zf))
        assert J.shape == J0.shape == (fun(zf).size, free.sum())
        assert np.abs(J0).max() > 1.0
        np.testing.assert_allclose(J, J0, rtol=0, atol=1e-6 * np.abs(J0).max())
        many = probs[1].residuals_many([z, z + 0.01, z])
        np.testing.assert_allclose(many[1], probs[0].residuals(z + 0.01), rtol=0, atol=1e-9)
        assert np.array_equal(many[0], many[2])


def test_valley_starts_move_the_focal_length_and_keep_the_rim(knocked_frame, monkeypatch):
    from catamap.detect.features import find_features
    from catamap.maps.analysis import rim_in_image

    img, truth, true = knocked_frame
    ref = calib_mod.reference()
    feats = find_features(img, ref)
    _, start = from_features.parameters_from_features(ref, feats)
    calls = []
    real = pipeline.parameters_from_features
    monkeypatch.setattr(pipeline, "parameters_from_features", lambda *a, **k: calls.append(1) or real(*a, **k))
    gen = pipeline.valley_starts(start, feats)
    assert calls == []          # made only when the fit asks for one
    starts = list(gen)
    steps = pipeline.VALLEY_FOCAL_STEPS_MM
    assert len(starts) == len(calls) == len(steps) >= 2
    for s, c in zip(steps, starts):
        assert c.camera.focal_mm == pytest.approx(start.camera.focal_mm + s)
        # along the valley the rim leaves: the mirror higher with a longer focal length, the rim's image kept
        assert np.sign(c.mirror.apex_height_mm - start.mirror.apex_height_mm) == np.sign(s)
        assert rim_in_image(c)["radius_px"] == pytest.approx(feats.rim["radius_px"], abs=1.0)


def test_a_focal_length_at_the_knock_range_edge_is_found_along_the_valley():
    # a render of bench/selfcal_stress.py (seed 4242, render33) whose start, the
    # reference's focal length, led the fit into another basin (33 mm off at 1 m, exit 0)
    from catamap.synth import render
    from catamap.synth.scene import load_scene

    ref = calib_mod.reference()
    true = ref.with_values({
        "camera.focal_mm": 4.8628, "camera.ccd_offset_mm": [-0.1238, 0.0284],
        "camera.ccd_rotation_deg": [-1.7536, 0.8820, 1.2909], "lens.radial_correction": [0.0, 0.0, 0.000877, 0.000125],
        "mirror.apex_height_mm": 106.9085, "mirror.axis_offset_mm": [0.4022, 0.8406],
        "ground.mirror_height_mm": 648.608, "ground.tilt_deg": [-0.1046, 0.3910],
        "robot.center_offset_mm": [-17.286, -15.371]})
    scene = load_scene("knocked").replace(field="msl2008", seed=2467,
                                          pose={"x_mm": -2619.8, "y_mm": 854.9, "heading_deg": 72.14})
    img, truth = render.render(true, scene)
    res = pipeline.calibrate(img, ref, compute_map=False, field_model=load_field("msl2008"))
    rows = evaluate.map_error_by_distance(res.calib, truth["x_mm"], truth["y_mm"], truth["status"],
                                          radii_mm=(1000.0, 2000.0))
    assert res.calib.camera.focal_mm == pytest.approx(4.8628, abs=0.05)
    # the right basin: within the resolution (the other was three times it); what is left within it
    # is the front's reading, a new draw of its noise on every render of the top
    for r in rows:
        assert r["median_mm"] < r["resolution_mm_per_px"], r


def test_a_converged_fit_with_a_loose_residual_tries_the_valley_too():
    # a render of bench/selfcal_stress.py (seed 77, render09): the first pose candidate was right and its
    # fit "converged" (median 0.40 px, under CONVERGED_MEDIAN_PX) in the basin beside the true one
    # (focal length 4.37 mm against 4.66; 12 / 64 / 170 mm off at 1 / 2 / 3 m, exit 0)
    from catamap.synth import render
    from catamap.synth.scene import load_scene

    ref = calib_mod.reference()
    true = ref.with_values({
        "camera.focal_mm": 4.664636, "camera.ccd_offset_mm": [-0.026558, 0.070033],
        "camera.ccd_rotation_deg": [3.336145, 0.993100, -1.800930],
        "lens.radial_correction": [0.0, 0.0, 0.001836, 0.001821],
        "mirror.apex_height_mm": 122.288981, "mirror.axis_offset_mm": [-0.731474, 0.773063],
        "ground.mirror_height_mm": 665.120746, "ground.tilt_deg": [0.394328, 0.776844],
        "robot.center_offset_mm": [11.516465, 4.214110]})
    scene = load_scene("knocked").replace(field="msl2008", seed=233, jpeg_quality=70,
                                          pose={"x_mm": 1591.99, "y_mm": -272.14, "heading_deg": 239.329})
    img, truth = render.render(true, scene)
    res = pipeline.calibrate(img, ref, compute_map=False, field_model=load_field("msl2008"))
    rows = evaluate.map_error_by_distance(res.calib, truth["x_mm"], truth["y_mm"], truth["status"],
                                          radii_mm=(1000.0, 2000.0, 3000.0))
    assert res.calib.camera.focal_mm == pytest.approx(4.6646, abs=0.05)
    for r in rows:
        assert r["median_mm"] < 0.5 * r["resolution_mm_per_px"], r


def test_posts_seen_in_the_mirror_give_the_sensor_tilt():
    # a render of bench/selfcal_stress.py --posts-in-mirror (seed 13, render09): posts beyond the rim, as
    # the other renderer's and the real CNC robot's; read with no tilt from them, 9.6 mm off at 1 m
    # against a resolution of about 12 mm, the sensor tilt 0.6 to 0.8 degree off
    from catamap.synth import render
    from catamap.synth.scene import load_scene

    ref = calib_mod.reference()
    true = ref.with_values({
        "camera.focal_mm": 4.585092, "camera.ccd_offset_mm": [-0.041982, 0.134479],
        "camera.ccd_rotation_deg": [3.164054, -1.378317, -1.996732],
        "lens.radial_correction": [0.0, 0.0, 0.000516, 0.002537],
        "mirror.apex_height_mm": 99.86414, "mirror.axis_offset_mm": [-0.648722, 0.722286],
        "ground.mirror_height_mm": 718.289997, "ground.tilt_deg": [0.955141, 0.942589],
        "robot.center_offset_mm": [-7.08887, 1.312102]})
    scene = load_scene("knocked").replace(
        field="msl2008", seed=4816, jpeg_quality=70, pose={"x_mm": 4282.61, "y_mm": 1347.37, "heading_deg": 208.7497},
        **{"posts.distance_mm": 46.3074, "posts.width_mm": 5.2181})
    img, truth = render.render(true, scene)
    res = pipeline.calibrate(img, ref, compute_map=False, field_model=load_field("msl2008"))
    for k in ("camera.ccd_rotation_deg[1]", "camera.ccd_rotation_deg[2]"):
        assert abs(res.calib.get(k) - true.get(k)) < 0.3, k
    rows = evaluate.map_error_by_distance(res.calib, truth["x_mm"], truth["y_mm"], truth["status"],
                                          radii_mm=(1000.0, 2000.0, 3000.0))
    for r in rows:
        assert r["median_mm"] < 0.5 * r["resolution_mm_per_px"], r
