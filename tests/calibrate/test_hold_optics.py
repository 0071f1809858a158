"""``calibrate --hold-optics``: with the optics from boards seen through the
mirror, the frame gives only what a knock or a new mounting moves (ground
height and tilt, robot centre, spin, pose); the optics stay the base's to the
last bit up to a turn of the camera and mirror about the axis (what boards
cannot see), through the features chain and the field-line fit, and the map
meets half the resolution at 1, 2 and 3 m on catamap's own render."""

import math

import numpy as np
import pytest

from catamap.calibrate import evaluate, pipeline
from catamap.calibrate.body_plane import HOLD_OPTICS_TURNS, with_spin
from catamap.calibrate.field_fit import FIT_PARAMS, MOUNTING_KEYS, fit_params
from catamap.calibrate.from_features import parameters_from_features
from catamap.cli import main as cli_main
from catamap.detect.features import find_features
from catamap.model.mounting import turned_about_axis
from catamap.model.presets import knocked_preset
from catamap.synth import render
from catamap.synth.field import load_field
from catamap.synth.scene import load_scene
from catamap.util.fileio import write_png

# a turn about the axis moves the spin, the tilts and the mirror-axis offset together
TURNED = ["camera.ccd_rotation_deg[0]", "camera.ccd_rotation_deg[1]", "camera.ccd_rotation_deg[2]",
          "mirror.axis_offset_mm[0]", "mirror.axis_offset_mm[1]"]
OPTICS = [k for k, _, _ in FIT_PARAMS if k not in MOUNTING_KEYS and k not in TURNED] + [
    "mirror.A_mm2", "mirror.B_mm2", "lens.radial_correction[0]", "lens.radial_correction[1]"]


def optics_base(true):
    """The true optics with what a knock or a mounting moves at nominal, turned
    about the axis by minus the true spin: what boards seen through the mirror give."""
    return turned_about_axis(true.with_values({"ground.mirror_height_mm": 680.0, "ground.tilt_deg": [0.0, 0.0],
                                               "robot.center_offset_mm": [0.0, 0.0]}),
                             -true.camera.ccd_rotation_deg[0])


def assert_same_optics_up_to_a_turn(calib, base):
    for k in OPTICS:
        assert calib.get(k) == base.get(k), k
    if not HOLD_OPTICS_TURNS:     # the spin alone moves
        for k in TURNED[1:]:
            assert calib.get(k) == base.get(k), k
        return
    (bx, bz), (cx, cz) = base.mirror.axis_offset_mm, calib.mirror.axis_offset_mm
    phi = math.degrees(math.atan2(bz, bx) - math.atan2(cz, cx))   # Ry(phi) turns x towards -z
    turned = turned_about_axis(base, phi)
    for k in TURNED:
        assert calib.get(k) == pytest.approx(turned.get(k), abs=1e-6), k


@pytest.fixture(scope="module")
def knocked_frame():
    """The knocked preset's field frame (the knocked scene) and its truth."""
    scene = load_scene("knocked")
    true = knocked_preset()
    # the scene's four samples a pixel: one leaves the notch's edges a staircase that turned its front 0.4 degree
    img, truth = render.render(true, scene)
    return true, img, truth, load_field(scene.field)


def test_only_the_ground_is_fitted():
    assert [k for k, _, _ in fit_params(hold_optics=True)] == list(MOUNTING_KEYS)
    assert fit_params(hold_lens=True, hold_optics=True) == fit_params(hold_optics=True)


def test_a_sensor_tilt_the_posts_did_not_measure_gets_the_knock_ranges_prior():
    """Without the posts' vanishing point the start's tilt is the base's
    (0), and a knock tilts the sensor by up to 2 degrees (MODEL.md): the
    prior of 0.3 degree, meant for the posts' measurement, held the tilt of
    a render seen through a teal cast (one post not refined) 1.3 degrees
    off and its map 16 mm off at 1 m."""
    measured = dict((k, s) for k, s, _ in fit_params())
    unmeasured = dict((k, s) for k, s, _ in fit_params(tilt_measured=False))
    assert measured["camera.ccd_rotation_deg[1]"] == 0.3
    assert unmeasured["camera.ccd_rotation_deg[1]"] == unmeasured["camera.ccd_rotation_deg[2]"] == 1.0
    assert {k: s for k, s in unmeasured.items() if "ccd_rotation" not in k} == \
        {k: s for k, s in measured.items() if "ccd_rotation" not in k}
    assert fit_params(hold_optics=True, tilt_measured=False) == fit_params(hold_optics=True)


def test_the_features_chain_moves_no_optics(knocked_frame):
    """Rim, lens centre and posts do not move the held optics; the spin and the centre still come from the body."""
    true, img, _, _ = knocked_frame
    base = optics_base(true)
    feats = find_features(img, base)
    ps, calib = parameters_from_features(base, feats, hold_optics=True)
    assert_same_optics_up_to_a_turn(calib, base)
    assert set(ps.values) == {"camera.ccd_rotation_deg[0]", "robot.center_offset_mm[0]", "robot.center_offset_mm[1]"}
    # the body gives the knock's spin (3 deg) and centre (10, -5) mm
    assert abs(calib.camera.ccd_rotation_deg[0] - true.camera.ccd_rotation_deg[0]) < 0.5
    assert np.hypot(*(np.subtract(calib.robot.center_offset_mm, true.robot.center_offset_mm))) < 3.0


def test_hold_optics_meets_half_the_resolution(knocked_frame):
    """The knock (ground, spin, centre) recovered with the true optics held:
    the map within half the resolution at 1, 2, 3 m (median and p95), the
    ground within 3 mm and 0.1 deg, the optics untouched."""
    true, img, truth, field = knocked_frame
    base = optics_base(true)
    res = pipeline.calibrate(img, base, compute_map=False,
                             options=pipeline.Options(fields=(field,), hold_optics=True))
    c = res.calib
    assert_same_optics_up_to_a_turn(c, base)
    assert [p["key"] for p in res.field_fit.params] == list(MOUNTING_KEYS)
    assert abs(c.ground.mirror_height_mm - true.ground.mirror_height_mm) < 3.0
    assert np.max(np.abs(np.subtract(c.ground.tilt_deg, true.ground.tilt_deg))) < 0.1
    rows = evaluate.map_error_by_distance(c, truth["x_mm"], truth["y_mm"], truth["status"], radii_mm=(1000, 2000, 3000))
    for r in rows:
        assert r["count"] > 100 and r["p95_mm"] < 0.5 * r["resolution_mm_per_px"], r


def test_command_refuses_hold_optics_without_base_and_field(knocked_frame, tmp_path, capsys):
    _, img, _, _ = knocked_frame
    frame = tmp_path / "f.png"
    write_png(frame, img)
    assert cli_main(["calibrate", str(frame), "--hold-optics", "-o", str(tmp_path / "o.yaml")]) == 2
    assert "--hold-optics" in capsys.readouterr().err
    assert cli_main(["calibrate", str(frame), "--hold-optics", "--mirror", "unknown", "--field", "msl2023",
                     "-o", str(tmp_path / "o.yaml")]) == 2
    assert "takes no base" in capsys.readouterr().err


def test_the_spin_as_a_turn_of_camera_and_mirror():
    """with_spin's turn: the spin reached, the tilts and the mirror offset turned with it."""
    base = knocked_preset()
    turned = with_spin(base, base.camera.ccd_rotation_deg[0] + 4.0, turn=True)
    assert turned.camera.ccd_rotation_deg[0] == pytest.approx(base.camera.ccd_rotation_deg[0] + 4.0, abs=0.1)
    assert np.hypot(*turned.mirror.axis_offset_mm) == pytest.approx(np.hypot(*base.mirror.axis_offset_mm))
    assert turned.mirror.axis_offset_mm != base.mirror.axis_offset_mm
    plain = with_spin(base, base.camera.ccd_rotation_deg[0] + 4.0)
    assert plain.mirror.axis_offset_mm == base.mirror.axis_offset_mm
