"""A camera mounted at any turn to the robot's front: the spin alpha takes
any angle, and a frame turned in the image calibrates to the same map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from catamap.calibrate import body_plane, pipeline
from catamap.calibrate.start import base_for_frame
from catamap.detect.features import find_features
from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.model import presets as knock
from catamap.synth import render


def _turn(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


@pytest.fixture(scope="module")
def frame():
    ref = calib_mod.reference()
    true = knock.random_knock(ref, 7)
    img, truth = render.render(true, "knocked")
    return ref, true, img, truth


@pytest.fixture(scope="module")
def upright(frame):
    ref, _, img, _ = frame
    return pipeline.calibrate(img, ref, compute_map=True)


def test_the_spin_takes_any_angle_and_the_tilts_stay_bounded(ref):
    for a in (90.0, -180.0, 180.0, -135.5):
        assert ref.with_values({"camera.ccd_rotation_deg[0]": a}).camera.ccd_rotation_deg[0] == a
    with pytest.raises(calib_mod.CalibrationError, match=r"ccd_rotation_deg"):
        ref.with_values({"camera.ccd_rotation_deg[0]": 181.0})
    with pytest.raises(calib_mod.CalibrationError, match=r"camera\.ccd_rotation_deg\[1\].*sensor tilt"):
        ref.with_values({"camera.ccd_rotation_deg[1]": 31.0})
    with pytest.raises(calib_mod.CalibrationError, match=r"camera\.ccd_rotation_deg\[2\]"):
        ref.with_values({"camera.ccd_rotation_deg[2]": -45.0})


def _same_ground(dm_a, dm_b_moved, r_lo=800.0, r_hi=2000.0):
    """Median ground-point distance (mm) between two maps on the same pixels."""
    ok = (dm_a.status == 0) & (dm_b_moved[2] == 0)
    r = np.hypot(dm_a.x_mm, dm_a.y_mm)
    sel = ok & (r > r_lo) & (r < r_hi)
    assert sel.sum() > 10_000
    return float(np.median(np.hypot(dm_a.x_mm - dm_b_moved[0], dm_a.y_mm - dm_b_moved[1])[sel]))


def test_a_camera_mounted_half_a_turn_round_gives_the_same_map(frame, upright):
    """The frame turned by 180 degrees in the image (the same size, the
    reference as base, whose spin is 0): the spin comes out half a turn from
    the upright frame's, and every pixel looks at the same ground point."""
    ref, true, img, _ = frame
    res = pipeline.calibrate(np.ascontiguousarray(img[::-1, ::-1]), ref, compute_map=True)
    a_up = upright.calib.camera.ccd_rotation_deg[0]
    assert abs(_turn(res.calib.camera.ccd_rotation_deg[0] - a_up - 180.0)) < 0.2
    dm = res.dmap
    back = (dm.x_mm[::-1, ::-1], dm.y_mm[::-1, ::-1], dm.status[::-1, ::-1])
    assert _same_ground(upright.dmap, back) < 1.0


def _from_frame(img):
    """The automatic mode from a start made from the frame alone (as for a frame of another size)."""
    return pipeline.calibrate(img, base_for_frame((img.shape[1], img.shape[0]), find_features(img, None)),
                              compute_map=True)


def test_a_quarter_turn_frame_of_another_size(frame):
    """The frame turned a quarter in the image (480 x 640): from the start
    made from each frame, the spin a quarter turn from the upright frame's,
    every pixel on the same ground point, the map as good."""
    _, true, img, truth = frame
    upright = _from_frame(img)
    res = _from_frame(np.ascontiguousarray(np.rot90(img, -1)))     # clockwise as viewed
    a_up = upright.calib.camera.ccd_rotation_deg[0]
    assert abs(abs(_turn(res.calib.camera.ccd_rotation_deg[0] - a_up)) - 90.0) < 0.5
    dm = res.dmap
    back = (np.rot90(dm.x_mm, 1), np.rot90(dm.y_mm, 1), np.rot90(dm.status, 1))
    assert _same_ground(upright.dmap, back) < 1.0
    # against the truth, as the upright frame's features-only map is (test_autocal)
    ok = (back[2] == 0) & (truth["status"] == 0)
    rt = np.hypot(truth["x_mm"], truth["y_mm"])
    sel = ok & (rt > 800) & (rt < 2000)
    err = np.hypot(back[0] - truth["x_mm"], back[1] - truth["y_mm"])[sel] / rt[sel]
    assert np.median(err) < 0.08


def test_a_front_given_at_the_right_of_the_image(frame):
    """--front-deg 0 (the robot's front to the right of the image, a quarter
    turn from MODEL.md's default) is reached, not refused."""
    ref, _, img, _ = frame
    res = pipeline.calibrate(img, ref, compute_map=False, options=pipeline.Options(front_deg=0.0))
    assert res.parameters.values["camera.ccd_rotation_deg[0]"].source == "user's front"
    c = res.calib
    guess = tuple(res.features.body["center_px"])
    h = body_plane.image_heading(c, guess)
    assert abs(_turn(h)) < 0.5
    assert abs(abs(c.camera.ccd_rotation_deg[0]) - 90.0) < 10.0
    assert math.isfinite(compute_map(c).x_mm[240, 320])


def test_the_pose_follows_the_frame_turned_after_the_fit(ref):
    """The spin and centre read after a field fit turn and move the robot
    frame; the pose recorded with the calibration is in the new frame: a
    pixel lands on the same field point through either (calib, pose) pair."""
    from catamap.calibrate.spin import pose_in_frame
    from catamap.model import trace
    from catamap.synth.field import field_from_robot

    new = ref.with_values({"camera.ccd_rotation_deg[0]": 93.0, "robot.center_offset_mm": [12.0, -7.0]})
    pose = (1000.0, -500.0, 0.7)
    moved = pose_in_frame(new, ref, pose)
    u, v = np.array([200.0, 300.0, 420.0]), np.array([150.0, 350.0, 260.0])
    before = field_from_robot(pose, *trace.ground_from_pixel(ref, u, v)[:2])
    after = field_from_robot(moved, *trace.ground_from_pixel(new, u, v)[:2])
    np.testing.assert_allclose(np.c_[after], np.c_[before], atol=1e-6)
    assert abs(_turn(math.degrees(moved[2] - pose[2])) + 93.0) < 1.0


def test_an_unknown_mirrors_start_reads_a_turned_front(frame):
    """The unknown mirror's fit holds the spin read through its generic start
    (made from the frame at spin 0): read with camera and mirror turned
    together, the start's rim and lens stay put, and a quarter-turned
    frame's front gives a spin a quarter turn from the upright frame's."""
    _, _, img, _ = frame
    spins = []
    for im in (img, np.ascontiguousarray(np.rot90(img, -1))):
        feats = find_features(im, None)
        start = base_for_frame((im.shape[1], im.shape[0]), feats)
        turned = body_plane.spin_and_centre_from_body(start, feats, turn=True)
        spins.append(turned.camera.ccd_rotation_deg[0])
    assert abs(abs(_turn(spins[1] - spins[0])) - 90.0) < 0.5
