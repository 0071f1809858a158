"""Any mirror from the frame alone (catamap.calibrate.unknown_mirror): a
render with a non-reference conic mirror and no base, a frame of another
size, an independent renderer's frame, and the errors that name their step."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import SHARED_DATA

from catamap.calibrate import unknown_mirror as um
from catamap.calibrate.errors import StepError
from catamap.calibrate.evaluate import map_error_by_distance
from catamap.calibrate.start import base_for_frame, frame_circles
from catamap.detect.features import find_features
from catamap.detect.mask import mask_from_features
from catamap.maps import analysis
from catamap.maps.distance_map import compute_map
from catamap.model import calibration as calib_mod
from catamap.model.errors import CalibrationError
from catamap.synth import render
from catamap.synth.field import load_field
from catamap.synth.scene import load_scene

INDEPENDENT = SHARED_DATA / "independent"


def _conic_robot() -> calib_mod.Calibration:
    d = calib_mod.reference().to_dict()
    d["mirror"] = {"profile": "conic", "radius_mm": 40.0, "conic_constant": -1.6, "rim_radius_mm": 35.0,
                   "apex_height_mm": 105.0, "axis_offset_mm": [0.8, -0.5]}
    d["camera"]["ccd_offset_mm"] = [0.05, -0.04]
    d["ground"]["mirror_height_mm"] = 720.0
    d["ground"]["tilt_deg"] = [0.5, -0.3]
    return calib_mod.from_dict(d, "<conic robot>")


@pytest.fixture(scope="module")
def conic_frame():
    scene = load_scene("knocked")
    img, truth = render.render(_conic_robot(), scene, supersample=1)
    return img, truth, load_field(scene.field)


def test_a_conic_mirror_with_no_base_maps_within_half_the_resolution(conic_frame):
    """No base, no prior calibration: the global search finds the radial
    mapping and the pose, the conic fit the rest.  Measured 1.6 and 3.2 mm
    at 1 and 2 m (resolution 11 and 29 mm/px) on this frame, 2.2 s of CPU."""
    img, truth, field = conic_frame
    res = um.calibrate_unknown_mirror(img, field, asphere="never")
    assert res.profile == "conic" and res.calib.mirror.profile == "conic"
    assert res.calib.image_size == (640, 480)
    # the pose on the field (no symmetric twin can explain a view off the centre spot this well)
    X, Y, h = res.pose
    assert np.hypot(X - truth["pose"][0], Y - truth["pose"][1]) < 60.0
    assert abs(np.degrees(np.remainder(h - truth["pose"][2] + np.pi, 2 * np.pi) - np.pi)) < 1.0
    assert res.search["best_cost"] < 0.5 * res.search["runner_up_cost"]
    for row in map_error_by_distance(res.calib, truth["x_mm"], truth["y_mm"], truth["status"],
                                     radii_mm=(1000, 2000)):
        assert row["median_mm"] < 0.5 * row["resolution_mm_per_px"], row


def test_the_fit_is_not_held_at_the_starts_guess(conic_frame):
    """The conic start's mirror height is a guess from a rough radial model:
    a fit that holds it with a knock's prior (40 mm) stops near it, one
    that holds it with the guess's own spread reaches the frame's (this
    frame: 763 against 738 mm, truth 720; 3.3 against 0.7 mm at 1 m)."""
    img, truth, field = conic_frame
    true = _conic_robot()
    feats = find_features(img, None)
    rim, lens = frame_circles(feats)
    mask = mask_from_features(img.shape[1::-1], feats.to_dict())
    start = true.with_values({"ground.mirror_height_mm": 1.3 * true.ground.mirror_height_mm})
    out = {}
    for wide in (False, True):
        res, _ = um._fit(img, start, mask, field, rim, lens, tuple(truth["pose"]), um.fit_params(wide), "fit")
        row = map_error_by_distance(res.calib, truth["x_mm"], truth["y_mm"], truth["status"], radii_mm=(1000,))[0]
        out[wide] = (abs(res.calib.ground.mirror_height_mm - true.ground.mirror_height_mm), row["median_mm"])
    assert out[True][0] < 0.6 * out[False][0] and out[True][1] < 0.5 * out[False][1], out


def test_a_knocks_priors_when_every_loose_fit_diverges(monkeypatch):
    calls = []

    def fits(*args, wide):
        calls.append(wide)
        if wide:
            raise StepError("field-line fit diverged", "ground.mirror_height_mm went to -4.9")
        return "fit", "lines", "cand", []

    monkeypatch.setattr(um, "_conic_fits_with", fits)
    assert um._conic_fits(*[None] * 11) == ("fit", "lines", "cand", [], False) and calls == [True, False]
    assert dict((k, s) for k, s, _ in um.fit_params(True))["ground.mirror_height_mm"] == pytest.approx(200.0)
    assert dict((k, s) for k, s, _ in um.fit_params(False))["ground.mirror_height_mm"] == pytest.approx(40.0)


def test_too_few_line_pixels_name_the_step(conic_frame):
    """A frame whose ground shows no lines: one line naming the step, a
    StepError (no traceback, no innocent file blamed)."""
    img, _, field = conic_frame
    feats = find_features(img, None)
    blank = np.empty_like(img)
    blank[:] = np.median(img.reshape(-1, 3), axis=0).astype(np.uint8)
    with pytest.raises(StepError, match=r"^line pixels: only \d+ field-line pixels") as exc:
        um.calibrate_unknown_mirror(blank, field, features=feats)
    assert not isinstance(exc.value, CalibrationError) and exc.value.step == "line pixels"


def test_a_diverged_fit_names_the_step_not_the_file():
    err = CalibrationError("base.yaml", "ground.mirror_height_mm", "expected a value > 0.0, got -16.4")
    out = um.diverged("field-line fit", err)
    assert str(out) == "field-line fit diverged: ground.mirror_height_mm went to -16.4"
    assert "base.yaml" not in str(out) and out.step == "field-line fit diverged"


def test_a_frame_of_another_size_gets_a_base_from_the_frame():
    """An 800 x 600 camera over the reference optics (pitch scaled by 0.8):
    the base found from the frame's rim and lens is that set-up, so its map
    is within half the resolution of the truth at 1 and 2 m."""
    ref = calib_mod.reference()
    true = ref.with_values({"camera.image_size_px": [800, 600],
                            "camera.pixel_pitch_mm": [0.8 * p for p in ref.camera.pixel_pitch_mm]})
    img, truth = render.render(true, load_scene("reference"), supersample=1)
    feats = find_features(img, None)
    base = base_for_frame((800, 600), feats)
    assert base.image_size == (800, 600)
    assert abs(analysis.rim_in_image(base)["radius_px"] - feats.rim["radius_px"]) < 0.5
    tm = compute_map(true)
    for row in map_error_by_distance(base, tm.x_mm, tm.y_mm, tm.status, radii_mm=(1000, 2000)):
        assert row["median_mm"] < 0.5 * row["resolution_mm_per_px"], row


@pytest.mark.skipif(not (INDEPENDENT / "synth3.png").exists(), reason=f"independent frames not found in {INDEPENDENT}")
def test_an_independent_renderers_frame_with_no_base():
    """A frame catamap did not make (hyperbolic mirror, knocks, a flat-front
    top), the spin given as the body would give it: measured 9.0 and 11.8 mm
    at 1 and 2 m (resolution 11.4 and 26 mm/px); the pose to 15 mm.  About
    6 s (four fits)."""
    from catamap.util.fileio import read_image

    img = read_image(INDEPENDENT / "synth3.png")
    true = calib_mod.load(INDEPENDENT / "synth3.yaml")
    pose = json.loads((INDEPENDENT / "cases.json").read_text())["synth3"]["pose"]
    res = um.calibrate_unknown_mirror(img, load_field("msl2008"), spin_deg=true.camera.ccd_rotation_deg[0])
    # the pose, up to the field's 180-degree symmetry
    assert min(np.hypot(res.pose[0] - s * pose[0], res.pose[1] - s * pose[1]) for s in (1, -1)) < 60.0
    est = res.calib.with_values({"robot.center_offset_mm": list(true.robot.center_offset_mm)})
    tm = compute_map(true)
    for row in map_error_by_distance(est, tm.x_mm, tm.y_mm, tm.status, radii_mm=(1000, 2000)):
        assert row["median_mm"] < row["resolution_mm_per_px"], row


@pytest.mark.skipif(not (INDEPENDENT / "synth3.png").exists(), reason=f"independent frames not found in {INDEPENDENT}")
def test_an_unknown_mirrors_spin_from_the_body_says_how_uncertain_it_is():
    """Read through the generic start and through the unknown mirror's fit,
    the front of independent frame 3 gives spins a degree apart (the fit's
    is 0.94 degree off the truth): that spread is the spin's uncertainty,
    and the command exits 3 with it instead of 0 with a map 19 mm off at
    1 m (resolution 11.5 mm)."""
    from catamap.calibrate.body_plane import front_spin_spread
    from catamap.util.fileio import read_image

    img = read_image(INDEPENDENT / "synth3.png")
    feats = find_features(img, None)
    start = base_for_frame(img.shape[1::-1], feats)
    res = um.calibrate_unknown_mirror(img, load_field("msl2008"), features=feats)
    assert front_spin_spread([start, start], feats) < 0.5
    assert front_spin_spread([start, res.calib], feats) > 0.6


@pytest.mark.skipif(not (INDEPENDENT / "synth3.png").exists(), reason=f"independent frames not found in {INDEPENDENT}")
def test_an_unknown_mirrors_run_says_which_robot_top_its_centre_was_read_on():
    """With the mirror unknown no parameters read the body before the fit:
    the run still records the top's depth it read the centre on (assumed,
    and what 100 mm of it does), and with --body-radius-mm the depth found
    through the fitted calibration, its record read there afresh (the
    implied radius the given one)."""
    from catamap.calibrate import pipeline
    from catamap.util.fileio import read_image

    img = read_image(INDEPENDENT / "synth3.png")
    tops = {}
    for radius in (None, 240.0):
        opts = pipeline.Options(fields=(load_field("msl2008"),), mirror_unknown=True, body_radius_mm=radius)
        tops[radius] = pipeline.calibrate(img, None, compute_map=False, options=opts).parameters.derived["robot_top"]
    assumed, found = tops[None], tops[240.0]
    assert assumed["assumed"] and assumed["source"].startswith("assumed") and assumed["top_below_pinhole_mm"] == 250.0
    assert "centre_mm_per_100mm" in assumed and "implied_radius_mm" in assumed
    assert not found["assumed"] and found["source"] == "from the body radius 240 mm"
    assert found["top_below_pinhole_mm"] < 200.0 and found["implied_radius_mm"] == pytest.approx(240.0, abs=0.5)


def test_a_mirror_that_does_not_fill_the_frame_with_no_base():
    """A shorter focal length: the mirror is a disc in a mostly dark frame.
    Its rim is found from the image alone, and the map is within half the
    resolution at 1 and 2 m (measured 3.2 and 8.4 mm, resolution 17 and 41
    mm/px; before, no rim was found)."""
    ref = calib_mod.reference()
    small = ref.with_values({"camera.focal_mm": 0.7 * ref.camera.focal_mm})
    scene = load_scene("knocked").replace(field="msl2008")
    img, truth = render.render(small, scene, supersample=1)
    res = um.calibrate_unknown_mirror(img, load_field(scene.field), asphere="never")
    for row in map_error_by_distance(res.calib, truth["x_mm"], truth["y_mm"], truth["status"],
                                     radii_mm=(1000, 2000)):
        assert row["median_mm"] < 0.5 * row["resolution_mm_per_px"], row


def test_the_profile_spread_is_how_far_two_maps_lie_apart_by_ring():
    ref = calib_mod.reference()
    same = um.profile_spread(SimpleNamespace(calib=ref), SimpleNamespace(calib=ref))
    assert [w["r_mm"] for w in same] == [1000.0, 2000.0, 3000.0]
    assert all(w["spread_mm"] == 0.0 and w["resolution_mm_per_px"] > 0 for w in same)
    # the mirror 2 % higher above the ground: every range about 2 % longer
    higher = ref.with_values({"ground.mirror_height_mm": 1.02 * ref.ground.mirror_height_mm})
    rows = um.profile_spread(SimpleNamespace(calib=ref), SimpleNamespace(calib=higher))
    for w in rows:
        assert w["spread_mm"] == pytest.approx(0.02 * w["r_mm"], rel=0.15), w
