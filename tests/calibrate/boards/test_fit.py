"""The board fit: the optics and the boards' poses recovered from corners
that a known model projects, the labelling found whatever the detector's,
the leave-one-out check, and clear errors."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from catamap.calibrate.boards import basins, fit, pipeline, record, start
from catamap.calibrate.errors import StepError
from catamap.model import calibration as calib_mod
from catamap.model import presets, project_scene
from catamap.model.mounting import turned_about_axis
from catamap.model.sensor import rot_y

COLS, ROWS, SQUARE = 6, 7, 30.0
GRID = np.array([[i * SQUARE, j * SQUARE] for j in range(ROWS) for i in range(COLS)])


def _poses(calib, n, rng):
    """Boards held around the robot, below and about the mirror, facing it."""
    out = []
    while len(out) < n:
        az, dist, h = rng.uniform(0, 2 * np.pi), rng.uniform(250, 550), rng.uniform(-250, 40)
        c = np.array([dist * np.cos(az), h, dist * np.sin(az)])
        nrm = np.array([0.0, 110.0, 0.0]) - c
        nrm = nrm / np.linalg.norm(nrm) + rng.normal(0, 0.25, 3)
        nrm /= np.linalg.norm(nrm)
        a = np.cross(nrm, [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(nrm, a)
        ang = rng.uniform(0, 2 * np.pi)
        e1 = np.cos(ang) * a + np.sin(ang) * b
        R = np.column_stack([e1, np.cross(nrm, e1), nrm])
        t = c - R @ np.array([GRID[:, 0].mean(), GRID[:, 1].mean(), 0.0])
        u, v, st = project_scene.pixel_from_scene_point(calib, start.board_points(GRID) @ R.T + t)
        if (st == 0).all():
            out.append((R, t, np.column_stack([u, v])))
    return out


def _detections(calib, n, noise_px, seed):
    rng = np.random.default_rng(seed)
    dets = []
    for k, (_, _, uv) in enumerate(_poses(calib, n, rng)):
        dets.append(SimpleNamespace(file=f"board_{k}", corners_px=uv + rng.normal(0, noise_px, uv.shape),
                                    board_mm=GRID.copy(), image_size=(640, 480), reason="found"))
    return dets


@pytest.fixture(scope="module")
def truth():
    return presets.random_knock(calib_mod.reference(), np.random.default_rng(11))


def test_exact_corners_give_back_the_optics(truth):
    # the gauge (the turn about the axis) is the truth's: its sensor spin
    base = calib_mod.reference().with_values({"camera.ccd_rotation_deg[0]": truth.camera.ccd_rotation_deg[0]})
    dets = _detections(truth, 10, 0.0, seed=1)
    res = basins.fit_boards(fit.make_setup(base), dets)
    assert res.mean_error_px < 1e-3
    got = {p["name"]: p["value"] for p in res.parameters}
    # the focal length and the mirror's height share a shallow valley; the rest is exact
    tol = {"camera.focal_mm": 0.01, "camera.ccd_offset_mm[0]": 1e-4, "camera.ccd_offset_mm[1]": 1e-4,
           "camera.ccd_rotation_deg[1]": 0.01, "camera.ccd_rotation_deg[2]": 0.01,
           "mirror.apex_height_mm": 0.3, "mirror.axis_offset_mm[0]": 2e-3, "mirror.axis_offset_mm[1]": 2e-3}
    for k, t in tol.items():
        assert abs(got[k] - float(truth.get(k))) < t, k
    # what matters: the distance map, the ground taken from the truth
    for row in record.compare_with_truth(res.calib, truth)["map"]:
        assert row["error_over_resolution"] < 0.05, row
    # each board's pose too: p = R [X, Y, 0] + t
    for b in res.boards:
        u, v, _ = project_scene.pixel_from_scene_point(res.calib, start.board_points(b.board_mm) @ b.R.T + b.t_mm)
        assert np.hypot(u - b.corners_px[:, 0], v - b.corners_px[:, 1]).max() < 5e-3


def test_the_labelling_is_found_whatever_the_detector_gave(truth):
    dets = _detections(truth, 6, 0.0, seed=2)
    for k, d in enumerate(dets):   # flip some boards' labelling (a mirror image of the grid)
        if k % 2:
            d.board_mm = start.labellings(GRID)[1]
    res = basins.fit_boards(fit.make_setup(calib_mod.reference().with_values(
        {"camera.ccd_rotation_deg[0]": truth.camera.ccd_rotation_deg[0]})), dets)
    assert res.mean_error_px < 1e-3
    for b in res.boards:   # a proper rotation, whichever labelling was kept
        assert np.linalg.det(b.R) == pytest.approx(1.0, abs=1e-9)


def test_noisy_corners_fit_to_the_noise_and_pass_leave_one_out(truth):
    sigma = 0.15
    dets = _detections(truth, 8, sigma, seed=3)
    setup = fit.make_setup(calib_mod.reference())
    res = basins.fit_boards(setup, dets)
    # the mean distance of 2-d Gaussian noise is sigma sqrt(pi / 2)
    assert res.mean_error_px == pytest.approx(sigma * np.sqrt(np.pi / 2), rel=0.2)
    loo = pipeline.leave_one_out(setup, res)
    assert res.mean_error_px < loo["mean_error_px"] < pipeline.MAX_LOO_RATIO * res.mean_error_px
    assert all(p is not None for p in loo["per_image_mean_px"])
    assert all(np.isfinite(p["sigma"]) for p in res.parameters)


def test_the_gauge_is_a_turn_of_the_assembly(truth):
    """Boards turned about the axis with the camera and mirror give the same corners."""
    dets = _detections(truth, 1, 0.0, seed=4)
    turned = turned_about_axis(truth, 5.0)
    R, t, uv = _poses(truth, 1, np.random.default_rng(4))[0]
    Ry = rot_y(np.radians(5.0))
    u, v, _ = project_scene.pixel_from_scene_point(turned, start.board_points(GRID) @ (Ry @ R).T + Ry @ t)
    assert np.hypot(u - uv[:, 0], v - uv[:, 1]).max() < 1e-6
    assert dets


def test_an_unknown_mirror_is_found_from_the_single_viewpoint_family(truth):
    dets = _detections(truth, 8, 0.05, seed=5)
    base = pipeline.unknown_base((640, 480), None)
    res = pipeline.calibrate_from_boards(dets, None, base=base, mirror_unknown=True)
    assert res.fit.mean_error_px < 0.08
    assert res.validation["mean_error_px"] < pipeline.MAX_LOO_RATIO * res.fit.mean_error_px
    assert res.fit.calib.mirror.profile in ("conic", "asphere")
    assert "vertex radius" in res.fit.gauge       # no rim given: the scale is held and said so
    assert [m["mirror"] for m in res.models] == ["conic", "asphere"]
    assert res.ok


def test_too_few_boards_is_a_step_error():
    dets = [SimpleNamespace(file="a", corners_px=None, board_mm=GRID, image_size=(640, 480), reason="no board")] * 5
    with pytest.raises(StepError, match="at least 3"):
        pipeline.calibrate_from_boards(dets, None)


def test_images_of_other_sizes_are_refused(truth):
    dets = _detections(truth, 3, 0.0, seed=6)
    dets[1].image_size = (800, 600)
    with pytest.raises(StepError, match="not all of one size"):
        pipeline.calibrate_from_boards(dets, None, base=truth)


def test_a_hyperbolic_truth_is_compared_in_the_fitted_conics_terms(truth):
    fitted = start.as_conic(calib_mod.reference())
    same = record._in_form_of(truth, fitted)
    assert same.get("mirror.radius_mm") == pytest.approx(1000 / np.sqrt(1000))
    assert same.get("mirror.conic_constant") == pytest.approx(-2.0)
    asph = start.as_asphere(fitted)
    assert record._in_form_of(truth, asph).get("mirror.coefficients[1]") == 0.0


def test_a_start_that_sees_corners_past_its_rim_is_drawn_back():
    """Corners alone (no rim) of a robot knocked far from the base's optics:
    from the base, some corners reflect past the rim.  Their residual grows
    with the distance past it, so the fit is drawn back to the corners'
    noise (with a constant residual there it stopped at 0.99 px)."""
    truth = presets.random_knock(calib_mod.reference(), np.random.default_rng(106))
    base = calib_mod.reference().with_values({"camera.ccd_rotation_deg[0]": truth.camera.ccd_rotation_deg[0]})
    res = pipeline.calibrate_from_boards(_detections(truth, 12, 0.1, seed=106), None, base=base)
    assert res.fit.mean_error_px < 0.15
    assert res.ok


def test_a_model_that_misses_the_corners_is_doubtful_by_its_smooth_residuals():
    """The mirror held at the wrong shape: the fit stops at a mean error
    that the 1 px rule lets through, but its residuals vary smoothly
    across every board."""
    truth = presets.random_knock(calib_mod.reference(), np.random.default_rng(106))
    base = truth.with_values({"mirror.B_mm2": 1500.0})
    res = pipeline.calibrate_from_boards(_detections(truth, 12, 0.1, seed=106), None, base=base)
    assert res.fit.mean_error_px < pipeline.MAX_MEAN_PX
    assert not res.ok
    assert any("vary smoothly" in d for d in res.doubts)


def test_corner_noise_alone_is_not_smooth(truth):
    base = calib_mod.reference().with_values({"camera.ccd_rotation_deg[0]": truth.camera.ccd_rotation_deg[0]})
    res = pipeline.calibrate_from_boards(_detections(truth, 8, 0.1, seed=12), None, base=base)
    smooth = [pipeline.residual_smoothness(b) for b in res.fit.boards]
    assert res.ok
    assert abs(np.median(smooth)) < 0.2


def _asphere_truth(seed):
    d = presets.random_knock(calib_mod.reference(), np.random.default_rng(seed)).to_dict()
    d["mirror"] = {"profile": "asphere", "radius_mm": 35.0, "conic_constant": -1.8, "coefficients": [5e-7, 0.0],
                   "rim_radius_mm": 35.0, "apex_height_mm": d["mirror"]["apex_height_mm"],
                   "axis_offset_mm": d["mirror"]["axis_offset_mm"]}
    return calib_mod.from_dict(d, "<asphere>")


def test_a_known_asphere_mirror_is_held_and_starts_an_unknown_one():
    truth = _asphere_truth(21)
    dets = _detections(truth, 6, 0.05, seed=21)
    held = pipeline.calibrate_from_boards(dets, None, base=truth)
    assert held.fit.calib.mirror.shape == truth.mirror.shape
    assert held.fit.mean_error_px < 0.08
    free = pipeline.calibrate_from_boards(dets, None, base=truth, mirror_unknown=True)
    assert free.fit.mean_error_px < 0.08
    assert [m["mirror"] for m in free.models] == ["conic", "asphere"]


def test_the_conic_part_of_a_tabulated_mirror_is_its_best_conic():
    conic = start.as_conic(calib_mod.reference())
    r = np.linspace(0.0, 40.0, 41)
    table = np.c_[r, conic.profile().sag(r)].tolist()
    doc = conic.to_dict()
    doc["mirror"] = {"profile": "tabulated", "table_mm": table, **{k: doc["mirror"][k] for k in
                     ("rim_radius_mm", "apex_height_mm", "axis_offset_mm")}}
    part = start.conic_part(calib_mod.from_dict(doc, "<table>"))
    assert part.mirror.profile == "conic"
    assert part.get("mirror.radius_mm") == pytest.approx(conic.get("mirror.radius_mm"), rel=1e-3)
    assert part.get("mirror.conic_constant") == pytest.approx(conic.get("mirror.conic_constant"), abs=1e-2)


def test_the_rim_is_the_one_two_frames_agree_on(monkeypatch):
    """The camera and mirror do not move between boards: a rim that one
    frame alone shows elsewhere (a scene edge) is not taken."""
    rims = [None, {"center_px": (704.0, 520.5), "radius_px": 291.7},
            {"center_px": (641.2, 521.3), "radius_px": 352.3}, None,
            {"center_px": (642.0, 521.0), "radius_px": 351.8}]
    monkeypatch.setattr(pipeline, "_rim_or_none", lambda k: rims[k])
    got = pipeline.find_rim_circle(list(range(len(rims))))
    assert got["image"] == 2 and got["radius_px"] == pytest.approx(352.3)
    assert pipeline.find_rim_circle([1])["image"] == 0             # one frame's rim, nothing against it
    assert pipeline.find_rim_circle([0, 1, 2]) is None              # two frames that disagree


def test_a_rim_of_unknown_size_does_not_hold_the_scale():
    """Without --rim-radius-mm nor a base, the rim's radius in mm is an
    assumption: the vertex radius is held instead, and the rim radius is
    set afterwards where the fitted mirror images the rim seen."""
    base = pipeline.unknown_base((640, 480), None)
    circle = (320.0, 240.0, 250.0)
    setup = fit.make_setup(base, mirror="conic", rim_circle=circle, rim_radius_known=False)
    assert "mirror.radius_mm" in setup.hold and setup.rim_circle is None
    assert "not given" in setup.gauge
    known = fit.make_setup(base, mirror="conic", rim_circle=circle)
    assert "mirror.radius_mm" not in known.hold and known.rim_circle == circle
    conic = start.as_conic(calib_mod.reference())
    f = SimpleNamespace(calib=conic, notes=[])
    pipeline._rim_onto_circle(f, pipeline._rim_image_px(conic, 30.0))
    assert f.calib.mirror.rim_radius_mm == pytest.approx(30.0, abs=1e-4)
    assert "30.00 mm" in f.notes[0]


def test_the_other_end_of_the_valley_is_fitted_too():
    """A start near the pinhole and one far from it (a telecentric camera)
    cannot be ranked by a short screen: the best of the other end is fitted."""
    near, far = (start.conic_mirror(calib_mod.reference(), 31.5, -1.6, apex_height_mm=a) for a in (112.0, 1750.0))
    ranked = [(6.8, far, []), (6.9, far, []), (7.5, near, []), (9.0, near, [])]
    assert basins._other_end(ranked) == [ranked[2]]
    assert basins._other_end([(6.8, far, []), (6.9, near, []), (7.0, near, [])]) == []   # the runner-up is
    assert basins._other_end([(1.0, far, []), (1.2, far, []), (2.0, near, [])]) == []    # beyond CLOSE_START
