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
