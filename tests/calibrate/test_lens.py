"""Lens calibration against the chessboard renderer's truth.

The renderer (catamap.chessboard) traces every sub-pixel's ray through the
lens (camera_rays_from_pixel) onto the board plane; the truth corners come
from the other direction (pixel_from_camera_point).  The fit only sees the
PNG files.  The accuracy targets of issue 5 are checked on fewer boards than
the 15 of the measurement in docs/lens.md, to keep the suite fast."""

from __future__ import annotations

import json
import math
import shutil

import cv2
import numpy as np
import pytest

from catamap.calibrate import lens as lc
from catamap.cli import main
from catamap.model import calibration as calib_mod
from catamap.model import lens as lens_mod
from catamap.synth import chessboard as cb

SPEC = cb.BoardSpec(8, 5, 2.5)
N_BOARDS = 12  # the measurement in docs/lens.md uses 15


@pytest.fixture(scope="module")
def ref_boards(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ref_boards")
    calib = calib_mod.reference()
    images, truth = cb.render_set(calib, SPEC, N_BOARDS, seed=11)
    cb.write_set(folder, images, truth)
    return folder, calib, truth


@pytest.fixture(scope="module")
def ref_fit(ref_boards):
    folder, calib, truth = ref_boards
    dets = lc.detect_images(lc.image_paths([str(folder)]), SPEC, calib.image_size)
    fit = lc.calibrate_lens(calib, SPEC, dets)
    return fit, lc.compare_with_truth(fit, truth)


# -- the renderer ------------------------------------------------------------

def test_pinhole_corners_follow_the_perspective_formula():
    """With C = 0 and an aligned sensor the lens is a pinhole: a camera point
    (X, Y, Z) images at Xu = (htf X / Y + dx) / su, Xv = -(htf Z / Y + dz) / sv
    (MODEL.md step 1, the ray being -Pp)."""
    c = calib_mod.reference().with_values({"lens.radial_correction": [0, 0, 0, 0],
                                           "camera.ccd_offset_mm": [0.05, -0.03]})
    R = cb._frame_facing(np.array([0.1, 1.0, -0.2]))
    t = np.array([6.0, 85.0, -12.0])
    uv = cb.corners_px(c, SPEC, R, t)
    X = SPEC.object_points() @ R.T + t
    su, sv = c.camera.pixel_pitch_mm
    u = 319.5 + (c.camera.focal_mm * X[:, 0] / X[:, 1] + 0.05) / su
    v = 239.5 - (c.camera.focal_mm * X[:, 2] / X[:, 1] - 0.03) / sv
    assert np.abs(uv[:, 0] - u).max() < 1e-6 and np.abs(uv[:, 1] - v).max() < 1e-6


def test_rendered_squares_have_their_colour_where_the_projection_puts_them(ref_boards):
    """Square centres projected with pixel_from_camera_point land on dark
    pixels for black squares and bright ones for white squares: the
    renderer's ray-plane intersection and the forward projection agree."""
    folder, calib, truth = ref_boards
    s = SPEC.square_mm
    j, i = np.mgrid[-1:SPEC.rows, -1:SPEC.cols]
    P = np.c_[(i.ravel() + 0.5) * s, (j.ravel() + 0.5) * s, np.zeros(i.size)]
    black = (i.ravel() + j.ravel()) % 2 == 0
    for b in truth["boards"][:4]:
        img = cv2.imread(str(folder / b["file"]), cv2.IMREAD_GRAYSCALE).astype(float)
        R, t = np.array(b["R"]), np.array(b["t_mm"])
        u, v = cb.project.pixel_from_camera_point(calib, P @ R.T + t)
        val = img[np.rint(v).astype(int), np.rint(u).astype(int)]
        assert val[black].max() < 60 and val[~black].min() > 120


def test_boards_cover_the_field_of_view_to_the_mirror_rim(ref_boards):
    folder, calib, truth = ref_boards
    theta_max = lc.theta_range_of_mirror(calib)
    uv = np.concatenate([np.array(b["corners_px"]) for b in truth["boards"]])
    d = cb.trace.camera_rays_from_pixel(calib, uv[:, 0], uv[:, 1])
    theta = np.arccos(d[:, 1])
    assert theta.max() > theta_max  # corners at and beyond the rim's angle
    W, H = calib.image_size
    assert uv[:, 0].min() < 0.15 * W and uv[:, 0].max() > 0.85 * W
    assert uv[:, 1].min() < 0.15 * H and uv[:, 1].max() > 0.85 * H
    for b in truth["boards"]:
        X = np.array(b["t_mm"]) + np.array(b["R"]) @ SPEC.centre()
        assert 70 <= np.linalg.norm(X) <= 100.5


def test_detector_finds_the_true_corners(ref_fit):
    fit, cmp = ref_fit
    assert not fit.rejected
    assert cmp["detector_rms_px"] < 0.08 and cmp["detector_max_px"] < 0.4


# -- the fit against the truth --------------------------------------------

def test_fit_meets_the_accuracy_targets(ref_fit):
    fit, cmp = ref_fit
    assert abs(cmp["focal_error_pct"]) < 0.5
    assert cmp["C_max_abs_error_rad"] < 1e-4
    assert cmp["rms_px"] < 0.1
    # the mirror's angles: the reference rim images at ~273 px, ~15.6 degrees
    assert 0.26 < cmp["theta_max_rad"] < 0.285


def test_errors_are_within_the_reported_uncertainty(ref_fit):
    fit, cmp = ref_fit
    f_err = cmp["focal_fit_mm"] - cmp["focal_true_mm"]
    assert abs(f_err) < 4 * fit.sigma["htf"]
    assert cmp["C_error_over_sigma_max"] < 4


def test_opencv_side_by_side_on_the_same_corners(ref_fit):
    fit, cmp = ref_fit
    # same corners, models that both hold to far below the detector noise
    assert fit.opencv["rms_px"] < 0.1 and abs(fit.rms_px - fit.opencv["rms_px"]) < 0.01
    assert abs(cmp["focal_opencv_error_pct"]) < 0.5


def test_k1_is_degenerate_with_the_focal_length(ref_fit):
    """Why k1 is fixed: freed, it correlates with htf to better than 0.999
    and htf's uncertainty grows by two orders of magnitude."""
    fit, _ = ref_fit
    d = fit.degeneracy["k1"]
    assert abs(d["corr_with_htf"]) > 0.999
    assert d["sigma_htf_if_free_mm"] > 100 * d["sigma_htf_mm"]
    assert fit.fixed == {"k0": 0.0, "k1": 0.0}


def test_six_mm_lens_returns_its_coefficients(tmp_path):
    """The chapter's 6 mm lens: htf 6.77 mm, C = 0.0002 theta^2 + 0.00075 theta^3.
    The fit returns its focal length and its C(theta), and tells it from the
    4 mm lens's C(theta) over the same angles."""
    calib = cb.six_mm()
    images, truth = cb.render_set(calib, SPEC, N_BOARDS, seed=5)
    cb.write_set(tmp_path, images, truth)
    dets = lc.detect_images(lc.image_paths([str(tmp_path)]), SPEC, calib.image_size)
    # the fit starts from the reference (4 mm) calibration: nothing of the truth
    fit = lc.calibrate_lens(calib_mod.reference(), SPEC, dets)
    cmp = lc.compare_with_truth(fit, truth)
    assert abs(cmp["focal_fit_mm"] - 6.77) / 6.77 < 0.005
    assert cmp["C_max_abs_error_rad"] < 1e-4
    th = np.linspace(0, cmp["theta_max_rad"], 200)
    c_fit = lens_mod.correction_rad(th, fit.calib.lens.radial_correction)
    c_4mm = lens_mod.correction_rad(th, (0, 0, 0.001, 0.0045))
    c_6mm = lens_mod.correction_rad(th, (0, 0, 0.0002, 0.00075))
    assert np.abs(c_fit - c_6mm).max() < np.abs(c_fit - c_4mm).max()
    # the true coefficients lie inside the fit's uncertainty (Mahalanobis)
    k = np.array([fit.values["k2"], fit.values["k3"]]) - [0.0002, 0.00075]
    assert k @ np.linalg.solve(fit.cov_k, k) < 4.0 ** 2


def test_flipped_offset_spun_sensor(tmp_path):
    """A camera that flips its frames, with its image centre 0.1 / -0.08 mm
    off the lens axis and the sensor spun 3 degrees: the fit (OpenCV's
    initial poses taken through the mirrored frame) returns the offset."""
    true = calib_mod.reference().with_values({
        "camera.flip_horizontal": True, "camera.ccd_offset_mm": [0.1, -0.08], "camera.focal_mm": 4.7,
        "camera.ccd_rotation_deg": [3.0, 0.0, 0.0], "lens.radial_correction": [0, 0, 0.0015, 0.003]})
    images, truth = cb.render_set(true, SPEC, 8, seed=2)
    cb.write_set(tmp_path, images, truth)
    base = calib_mod.reference().with_values({"camera.flip_horizontal": True,
                                              "camera.ccd_rotation_deg": [3.0, 0.0, 0.0]})
    dets = lc.detect_images(lc.image_paths([str(tmp_path)]), SPEC, base.image_size)
    fit = lc.calibrate_lens(base, SPEC, dets)
    cmp = lc.compare_with_truth(fit, truth)
    assert abs(cmp["focal_error_pct"]) < 0.5 and cmp["C_max_abs_error_rad"] < 1e-4 and cmp["rms_px"] < 0.1
    assert np.hypot(*cmp["principal_point_error_px"]) < 1.0
    # OpenCV's principal point, mapped back from the mirrored frame, agrees
    su = base.camera.pixel_pitch_mm[0]
    assert abs((639 - fit.opencv["cx_px"]) - (319.5 - 0.1 / su)) < 1.5


# -- commands and outputs --------------------------------------------------

def test_lens_command_writes_calibration_and_report(ref_boards, tmp_path, capsys):
    folder, calib, truth = ref_boards
    out, rep = tmp_path / "lens.yaml", tmp_path / "report.html"
    rc = main(["lens", str(folder), "--board", "8x5", "--square-mm", "2.5", "-o", str(out),
               "--report", str(rep), "--truth", str(folder / "truth.json")])
    assert rc == 0
    text = capsys.readouterr().out
    assert "OpenCV" in text and "RMS reprojection" in text and "fx * su" in text
    c = calib_mod.load(out)
    assert abs(c.camera.focal_mm - 4.56) / 4.56 < 0.005
    assert c.lens.radial_correction[0] == 0 and c.lens.radial_correction[1] == 0
    assert c.mirror == calib.mirror  # the rest of the robot is kept
    html = rep.read_text()
    assert html.count("data:image/png;base64,") == 3 and "board_00.png" in html
    assert "k1 fixed at 0" in html


def test_update_rewrites_in_place_with_backup(ref_boards, tmp_path):
    folder, calib, truth = ref_boards
    path = tmp_path / "robot.yaml"
    knocked = calib.with_values({"camera.focal_mm": 4.8, "mirror.apex_height_mm": 117.0})
    knocked.save(path)
    before = path.read_text()
    rc = main(["lens", str(folder), "--board", "8x5", "--square-mm", "2.5", "--calib", str(path), "--update"])
    assert rc == 0
    assert (tmp_path / "robot.yaml~").read_text() == before
    c = calib_mod.load(path)
    assert abs(c.camera.focal_mm - 4.56) / 4.56 < 0.005
    assert c.mirror.apex_height_mm == 117.0


def test_rejected_images_have_their_reason(ref_boards, tmp_path):
    folder, calib, truth = ref_boards
    for b in truth["boards"][:5]:
        shutil.copy(folder / b["file"], tmp_path / b["file"])
    img = cv2.imread(str(folder / truth["boards"][5]["file"]), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(tmp_path / "blurred.png"), cv2.GaussianBlur(img, (0, 0), 2.5))
    cv2.imwrite(str(tmp_path / "empty.png"), np.full((480, 640), 90, np.uint8))
    dets = lc.detect_images(lc.image_paths([str(tmp_path)]), SPEC, calib.image_size)
    fit = lc.calibrate_lens(calib, SPEC, dets)
    reasons = dict(fit.rejected)
    assert reasons["blurred.png"].startswith("blurred (edge width")
    assert reasons["empty.png"].startswith("no 8x5 board found")
    assert len(fit.used) == 5


def test_inconsistent_board_is_dropped_and_partial_boards_are_used(ref_fit):
    """A board whose corners disagree with the others (2 px of jitter, as a
    board that moved during exposure or a wrong detection would) is rejected
    after the first fit; boards with unusable corners (NaN rows, as the
    border check leaves them) still contribute their other corners."""
    fit0, _ = ref_fit
    rng = np.random.default_rng(3)
    dets = []
    for k, d in enumerate(fit0.detections):
        c = d.corners.copy()
        if k == 0:
            c = c + rng.normal(0, 2.0, c.shape)
        elif k in (1, 2):
            c[rng.permutation(len(c))[:12]] = np.nan
        dets.append(lc.Detection(d.path, c, "", d.edge_width_px))
    fit = lc.calibrate_lens(calib_mod.reference(), SPEC, dets)
    reasons = dict(fit.rejected)
    assert list(reasons) == [dets[0].path.name]
    assert reasons[dets[0].path.name].startswith("inconsistent with the other boards")
    assert [p["corners"] for p in fit.per_image[:2]] == [28, 28]
    assert fit.rms_px < 0.1 and abs(fit.values["htf"] - 4.56) / 4.56 < 0.005


# -- bad input: clear errors, nothing written ------------------------------

def _run_fails(args, capsys, tmp_path):
    before = sorted(p.name for p in tmp_path.iterdir())
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    return err


def test_no_images(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    err = _run_fails(["lens", str(tmp_path / "empty"), "--board", "8x5", "--square-mm", "2.5",
                      "-o", str(tmp_path / "l.yaml")], capsys, tmp_path)
    assert "holds no images" in err
    err = _run_fails(["lens", "--board", "8x5", "--square-mm", "2.5", "-o", str(tmp_path / "l.yaml")],
                     capsys, tmp_path)
    assert "no images given" in err


def test_unreadable_file(ref_boards, tmp_path, capsys):
    folder, _, _ = ref_boards
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n not really")
    err = _run_fails(["lens", str(folder / "board_00.png"), str(bad), "--board", "8x5", "--square-mm", "2.5",
                      "-o", str(tmp_path / "l.yaml")], capsys, tmp_path)
    assert "broken.png" in err and "not a readable image" in err


def test_boards_never_found(tmp_path, capsys):
    d = tmp_path / "imgs"
    d.mkdir()
    rng = np.random.default_rng(0)
    for k in range(3):
        cv2.imwrite(str(d / f"x{k}.png"), rng.integers(0, 255, (480, 640), dtype=np.uint8))
    err = _run_fails(["lens", str(d), "--board", "8x5", "--square-mm", "2.5", "-o", str(tmp_path / "l.yaml")],
                     capsys, tmp_path)
    assert "no usable 8x5 board in any of the 3 images" in err


def test_board_size_that_does_not_match(ref_boards, tmp_path, capsys):
    folder, _, _ = ref_boards
    files = [str(folder / f"board_{k:02d}.png") for k in range(2)]
    err = _run_fails(["lens", *files, "--board", "9x6", "--square-mm", "2.5",
                      "-o", str(tmp_path / "l.yaml"), "--report", str(tmp_path / "r.html")], capsys, tmp_path)
    assert "holds a 8x5 board" in err and "does not match" in err


def test_wrong_image_size_and_bad_options(ref_boards, tmp_path, capsys):
    folder, calib, _ = ref_boards
    small = calib.with_values({"camera.image_size_px": [320, 240]})
    small.save(tmp_path / "small.yaml")
    err = _run_fails(["lens", str(folder), "--board", "8x5", "--square-mm", "2.5", "--calib",
                      str(tmp_path / "small.yaml"), "-o", str(tmp_path / "l.yaml")], capsys, tmp_path)
    assert "image is 640 x 480 px" in err
    err = _run_fails(["lens", str(folder), "--board", "8by5", "--square-mm", "2.5", "-o", str(tmp_path / "l.yaml")],
                     capsys, tmp_path)
    assert "COLSxROWS" in err
    err = _run_fails(["lens", str(folder), "--board", "8x5", "--square-mm", "2.5"], capsys, tmp_path)
    assert "-o LENS.yaml" in err
    err = _run_fails(["lens", str(folder), "--board", "8x5", "--square-mm", "2.5", "--update"], capsys, tmp_path)
    assert "--update" in err
    err = _run_fails(["render-chessboard", "reference", "--count", "0", "-o", str(tmp_path / "b")], capsys, tmp_path)
    assert "--count" in err


def test_render_command_writes_images_and_truth(tmp_path, capsys):
    out = tmp_path / "b"
    rc = main(["render-chessboard", "6mm", "--count", "2", "--seed", "4", "--supersample", "2", "-o", str(out)])
    assert rc == 0
    truth = json.loads((out / "truth.json").read_text())
    assert truth["calibration"]["camera"]["focal_mm"] == 6.77
    assert truth["calibration"]["lens"]["radial_correction"] == [0.0, 0.0, 0.0002, 0.00075]
    assert sorted(p.name for p in out.iterdir()) == ["board_00.png", "board_01.png", "truth.json"]
    b = truth["boards"][0]
    assert len(b["corners_px"]) == 40 and math.isclose(np.linalg.det(np.array(b["R"])), 1.0)


def test_the_lens_report_plot_has_round_ticks_and_the_asked_size():
    from catamap.report.plot import nice_ticks, plot_png

    assert list(nice_ticks(0.0, 10.0)) == [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]
    x = np.linspace(0, 1, 20)
    img = plot_png([(x, x ** 2, (200, 30, 30), "x^2")], "x", "y", "t", bands=[(x, x - 0.1, x + 0.1, (0, 0, 200), "")],
                   vlines=[(0.5, (0, 160, 0), "half")], size=(300, 200))
    assert img.shape == (200, 300, 3) and img.dtype == np.uint8
    assert (img != 255).any()
