"""The body on the robot-top plane: the front's exact shape, no front on a
round top, and the top's height from the body's radius."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from catamap.calibrate import body_plane
from catamap.detect.features import find_features
from catamap.model import calibration as calib_mod
from catamap.model import presets as knock
from catamap.synth import render
from catamap.synth.scene import load_scene

INDEPENDENT = Path(__file__).resolve().parents[3] / "shared" / "data" / "independent"


def _truth(front):
    base = load_scene("reference")
    c = knock.random_knock(calib_mod.reference(), 21)
    _, truth = render.render(c, base.replace(robot=dict(base.robot, front=front)), supersample=1)
    top = c.ground.mirror_height_mm - c.mirror.apex_height_mm - truth["robot_top_height_mm"]
    return c, truth, top, base.robot


def test_round_top_has_no_front_and_gives_the_centre():
    c, truth, top, _ = _truth("none")
    start = c.with_values({"robot.center_offset_mm": [0.0, 0.0]})
    bp = body_plane.body_on_plane(start, truth["body_outline_px"], top)
    assert bp["front_found"] is False and bp["front_deg"] == 0.0
    assert math.hypot(bp["cx"] - c.robot.center_offset_mm[0], bp["cy"] - c.robot.center_offset_mm[1]) < 0.5
    assert abs(bp["radius_mm"] - 250.0) < 0.5
    assert body_plane.alpha_from_body(c, truth["body_outline_px"], top_below_pinhole_mm=top) is None


def test_flat_front_on_the_true_plane():
    """The exact chord: its direction on +x and its distance from the centre."""
    c, truth, top, robot = _truth("flat")
    bp = body_plane.body_on_plane(c, truth["body_outline_px"], top)
    assert bp["front_found"] and bp["front_kind"] == "flat"
    assert abs((bp["front_deg"] + 180.0) % 360.0 - 180.0) < 0.05
    chord = math.sqrt(robot["radius_mm"] ** 2 - (0.5 * robot["front_size_mm"]) ** 2)
    assert abs(bp["front_mm"] - chord) < 1.0
    assert math.hypot(bp["cx"], bp["cy"]) < 0.5


def test_a_tilted_ground_leaves_the_front_and_the_centre_where_the_renderer_put_them():
    """The renderer draws the top square to the mirror axis, and the body is
    read on the same plane: with the ground tilted 1.5 degrees about the
    robot's x axis, the flat front still reads on +x and the centre at the
    truth's offset."""
    base = load_scene("reference")
    c = knock.random_knock(calib_mod.reference(), 21).with_values({"ground.tilt_deg": [0.3, 1.5]})
    _, truth = render.render(c, base.replace(robot=dict(base.robot, front="flat")), supersample=1)
    top = c.ground.mirror_height_mm - c.mirror.apex_height_mm - truth["robot_top_height_mm"]
    bp = body_plane.body_on_plane(c, truth["body_outline_px"], top)
    assert abs((bp["front_deg"] + 180.0) % 360.0 - 180.0) < 0.05
    assert math.hypot(bp["cx"], bp["cy"]) < 0.5


def test_the_tops_two_builds_turn_the_front_by_about_the_tilt():
    """Read level with the ground instead, the tilted render's front turns by
    a part of its tilt about the robot's x axis (1.5 degrees; 0.55 of it for
    this top, 250 mm below the pinhole, 0.7 to 1.1 on the other renderer's
    frames, whose top is nearer the mirror): the gap the spin's uncertainty
    counts; untilted, the two readings agree."""
    base = load_scene("reference")
    feats_of = {}
    for tilt in (0.0, 1.5):
        c = knock.random_knock(calib_mod.reference(), 21).with_values({"ground.tilt_deg": [0.0, tilt]})
        img, truth = render.render(c, base.replace(robot=dict(base.robot, front="flat")), supersample=1)
        top = c.ground.mirror_height_mm - c.mirror.apex_height_mm - truth["robot_top_height_mm"]
        f = find_features(img, c)
        feats_of[tilt] = abs(body_plane.top_plane_gap_deg(c, f, top))
    assert feats_of[0.0] < 0.05
    assert 0.4 * 1.5 < feats_of[1.5] < 1.2 * 1.5, feats_of


def test_top_from_the_body_radius():
    c, truth, top, robot = _truth("notch")
    est = body_plane.top_from_body_radius(c, truth["body_outline_px"], robot["radius_mm"])
    assert abs(est - top) < 1.0


@pytest.mark.skipif(not INDEPENDENT.is_dir(), reason="../shared/data/independent is absent")
@pytest.mark.parametrize("i", [1, 4])
def test_top_from_the_radius_on_the_other_renderer(i):
    """Its disc (r = 240 mm, 190 mm below the apex), through its true calibration."""
    true = calib_mod.load(INDEPENDENT / f"synth{i}.yaml")
    img = cv2.cvtColor(cv2.imread(str(INDEPENDENT / f"synth{i}.png")), cv2.COLOR_BGR2RGB)
    f = find_features(img, true)
    est = body_plane.top_from_body_radius(true, f.body["outline_px"], 240.0, body_plane.post_exclusion(f))
    assert abs(est - (190.0 - true.mirror.apex_height_mm)) < 1.0
    assert np.isfinite(est)


@pytest.mark.skipif(not INDEPENDENT.is_dir(), reason="../shared/data/independent is absent")
def test_the_other_renderers_fronts_on_a_top_square_to_the_mirror_axis():
    """Through their true calibrations at their true top, the other
    renderer's six fronts read within 0.2 degree, though their ground tilts
    about the robot's x axis reach 1.25 degrees (read on a plane parallel to
    the ground, frame 1's front came out 1.3 degrees off); each disc's centre
    lies on the mirror axis, which their truths' centre offsets (10 to 17
    mm) leave: no image shows them."""
    for i in range(6):
        true = calib_mod.load(INDEPENDENT / f"synth{i}.yaml")
        img = cv2.cvtColor(cv2.imread(str(INDEPENDENT / f"synth{i}.png")), cv2.COLOR_BGR2RGB)
        f = find_features(img, true)
        bp = body_plane.body_on_plane(true, f.body["outline_px"], 190.0 - true.mirror.apex_height_mm,
                                      body_plane.post_exclusion(f))
        assert abs((bp["front_deg"] + 180.0) % 360.0 - 180.0) < 0.2, (i, bp["front_deg"])
        ox, oy = true.robot.center_offset_mm
        assert math.hypot(bp["cx"] + ox, bp["cy"] + oy) < 0.5, (i, bp["cx"], bp["cy"])


def test_the_two_models_of_a_clean_front_agree():
    """On the true outline of a flat front the templates' heading and the
    exact shape's agree: their gap, which the spin's uncertainty counts, is small."""
    c, truth, top, _ = _truth("flat")
    bp = body_plane.body_on_plane(c, truth["body_outline_px"], top)
    assert bp["model_gap_deg"] is not None and 0.0 <= bp["model_gap_deg"] < 0.3
    quick = body_plane.body_on_plane(c, truth["body_outline_px"], top, refine=False)
    assert quick["model_gap_deg"] is None


def test_the_spin_uncertainty_counts_the_models_gap(monkeypatch):
    """parameters_from_features' spin uncertainty from the body's front is
    the exact shape's spread and the two models' gap together (a gap of 1
    degree put into the body's reading)."""
    from catamap.calibrate import from_features

    c = knock.random_knock(calib_mod.reference(), 21)
    img, _ = render.render(c, load_scene("reference"), supersample=1)
    ref = calib_mod.reference()
    feats = find_features(img, ref)
    seen = []

    def with_gap(*args, **kwargs):
        bp = body_plane.body_on_plane(*args, **kwargs)
        if bp is not None:
            bp = dict(bp, model_gap_deg=1.0)
            seen.append(bp)
        return bp

    monkeypatch.setattr(from_features, "body_on_plane", with_gap)
    ps, _ = from_features.parameters_from_features(ref, feats)
    assert seen and ps.derived["front"]["source"] == "body front"
    want = math.hypot(seen[-1]["heading_sd_deg"], 1.0)
    assert ps.derived["front"]["spin_sd_deg"] == pytest.approx(want, rel=1e-9)
    assert ps.derived["front"]["spin_sd_deg"] > 1.0


def test_the_centre_moves_with_the_assumed_top_depth_as_its_sensitivity_says():
    """A knocked robot whose top lies 130 mm below the pinhole, read on the
    assumed 250 mm: the body's centre comes out off by about the recorded
    shift per 100 mm times the 120 mm (a linearisation: within a fifth);
    given the true depth, within a millimetre.  The verdict's centre sigma
    is that shift for TOP_DEPTH_SIGMA_MM."""
    from catamap.calibrate import pipeline
    from catamap.calibrate.from_features import parameters_from_features
    from catamap.model import trace

    c = knock.knocked_preset()
    R, O = trace.robot_from_camera(c)
    scene = load_scene("knocked")
    scene = scene.replace(robot=dict(scene.robot, top_height_mm=float(-(R @ O)[2]) - 130.0))
    img, _ = render.render(c, scene)
    feats = find_features(img, c)

    def centre_error(top):
        ps, got = parameters_from_features(c, feats, top_below_pinhole_mm=top)
        return math.hypot(*np.subtract(got.robot.center_offset_mm, c.robot.center_offset_mm)), ps, got

    err, ps, got = centre_error(None)
    per_100 = ps.derived["robot_top"]["centre_mm_per_100mm"]
    assert ps.derived["robot_top"]["assumed"] and err > 4.0
    assert abs(err - 1.2 * per_100) < 0.2 * err, (err, per_100)
    assert centre_error(130.0)[0] < 1.0
    opts = pipeline.Options(top_below_pinhole_mm=body_plane.TOP_BELOW_PINHOLE_MM)
    sigma = pipeline._centre_source(got, feats, opts, top_assumed=True)[1]
    assert sigma[0] == "body"
    assert sigma[1] == pytest.approx(per_100 * body_plane.TOP_DEPTH_SIGMA_MM / 100.0, rel=0.05)
    assert pipeline._centre_source(got, feats, opts, top_assumed=False)[1] == ("body", None)
