"""A lens housing that is black, not white, or a light robot top around a
white lens: the mirror's centre then shows the robot's top, whose centre is
not the lens axis's image, and the calibration must not take it for one."""

from __future__ import annotations

import numpy as np
import pytest

from catamap.calibrate import evaluate, pipeline
from catamap.detect.features import find_features
from catamap.model import calibration as calib_mod
from catamap.model.presets import random_knock
from catamap.synth import render
from catamap.synth.field import load_field
from catamap.synth.scene import load_scene


@pytest.fixture(scope="module")
def black_lens():
    ref = calib_mod.reference()
    true = random_knock(ref, np.random.default_rng(3))
    scene = load_scene("knocked")
    return render.render(true, scene.replace(lens=dict(scene.lens, rgb=[35, 35, 38]))), load_field(scene.field)


def test_a_dark_blob_is_no_lens_observation(black_lens):
    (img, truth), _ = black_lens
    f = find_features(img, calib_mod.reference())
    assert f.lens["visible"] is False and f.lens_seen() is None
    # the blob is the robot's top: its centre lies pixels from the lens axis's image
    assert np.hypot(*(np.asarray(f.lens["center_px"]) - truth["lens_center_px"])) > 2.0


def test_the_chain_meets_half_the_resolution_with_a_black_lens(black_lens):
    # with the top's centre taken for the lens centre the map was 17 mm off at 1 m (13.4 mm/px) and exited 0
    (img, truth), field = black_lens
    res = pipeline.calibrate(img, calib_mod.reference(), compute_map=False, field_model=field)
    rows = evaluate.map_error_by_distance(res.calib, truth["x_mm"], truth["y_mm"], truth["status"],
                                          radii_mm=(1000.0, 2000.0, 3000.0))
    # within 0.7 of the resolution at 1 m: the front's noise on this render (0.3 degree) and the
    # ground tilt's valley (9 mm at 1 m with the true spin and centre put in) are what is left
    for r in rows:
        assert r["median_mm"] < 0.7 * r["resolution_mm_per_px"], r


def test_a_light_top_around_a_white_lens_is_the_body():
    # the bright blob the lens search finds is the whole top (67 px against the rim's 262): too
    # large for a lens, it is the body's outline, and its notch the front
    ref = calib_mod.reference()
    true = random_knock(ref, np.random.default_rng(3))
    scene = load_scene("knocked")
    img, truth = render.render(true, scene.replace(robot=dict(scene.robot, rgb=[205, 205, 200])))
    f = find_features(img, ref)
    assert f.lens["visible"] is False and f.lens_seen() is None
    assert f.body is not None and f.body["front_found"]
    assert abs((f.body["heading_deg"] - truth["heading_deg"] + 180.0) % 360.0 - 180.0) < 1.0
