"""The rim when the mount beyond it is not dark: grey, lit from one side;
and the robot's body, which has no scene inside, not taken for the rim."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from catamap.detect.features import find_features
from catamap.detect.planes import planes, smooth
from catamap.detect.rim_any_mount import (
    SCENE_RATIO_MIN,
    centres_by_votes,
    outside_edge_share,
    scene_inside_ratio,
)
from catamap.maps.analysis import rim_in_image
from catamap.model import calibration as calib_mod
from catamap.model import presets as knock
from catamap.synth import render
from catamap.synth.scene import load_scene
from catamap.util.fileio import read_image

INDEPENDENT = Path(__file__).resolve().parents[3] / "shared" / "data" / "independent"


def _painted(img, centre, radius, fill):
    """``img`` with every pixel beyond the circle (0.5 px out) set to ``fill`` (H, W) grey levels."""
    H, W = img.shape[:2]
    yy, xx = np.mgrid[0:H, 0:W]
    out = np.hypot(xx - centre[0], yy - centre[1]) > radius + 0.5
    im = img.copy()
    im[out] = np.clip(fill, 0, 255).astype(np.uint8)[out][:, None]
    return im


@pytest.fixture(scope="module")
def knocked():
    return render.render(knock.random_knock(calib_mod.reference(), 7), "knocked")


@pytest.mark.parametrize("mount", ["grey", "lit from one side"])
def test_the_rim_is_found_beyond_a_mount_that_is_not_dark(knocked, mount):
    img, truth = knocked
    H, W = img.shape[:2]
    xx = np.mgrid[0:H, 0:W][1]
    fill = np.full((H, W), 120.0) if mount == "grey" else 60.0 + 140.0 * xx / (W - 1)
    im = _painted(img, truth["rim_center_px"], truth["rim_radius_px"], fill)
    for base in (None, calib_mod.reference()):
        rim = find_features(im, base).rim
        assert np.hypot(*(np.array(rim["center_px"]) - truth["rim_center_px"])) < 2.0
        assert abs(rim["radius_px"] - truth["rim_radius_px"]) < 2.0


def test_a_dark_mount_keeps_the_dark_mount_search(knocked):
    # the search that assumes no dark mount is a fallback: a frame with one is read as before
    img, truth = knocked
    rim = find_features(img, None).rim
    assert rim["scene_ratio"] >= SCENE_RATIO_MIN and "outside_edge_share" not in rim
    assert np.hypot(*(np.array(rim["center_px"]) - truth["rim_center_px"])) < 0.3


def test_the_scene_is_inside_the_rim_and_not_inside_the_body(knocked):
    img, truth = knocked
    sm = smooth(planes(img, gamma=1.0), 1.0)
    rim = (*truth["rim_center_px"], truth["rim_radius_px"])
    body = np.asarray(truth["body_outline_px"], float)
    cu, cv = body.mean(axis=0)
    body_circle = (cu, cv, float(np.median(np.hypot(body[:, 0] - cu, body[:, 1] - cv))))
    assert scene_inside_ratio(sm, rim) > 3 * SCENE_RATIO_MIN
    assert scene_inside_ratio(sm, body_circle) < 1.0
    # the dark mount beyond the rim has no edges; the scene beyond the body has
    assert outside_edge_share(sm, rim) < 0.25
    assert outside_edge_share(sm, body_circle) > 0.5


def test_edge_normals_vote_for_a_circles_centre():
    rng = np.random.default_rng(3)
    img = rng.normal(90, 4, (300, 400)).astype(np.float32)
    cv2.circle(img, (230, 140), 110, 200.0, -1)
    cv2.line(img, (0, 20), (399, 60), 30.0, 3)        # a straight edge votes along itself
    (u, v), *_ = centres_by_votes(cv2.GaussianBlur(img, (0, 0), 1.0))
    assert np.hypot(u - 230, v - 140) <= 3.0


@pytest.mark.skipif(not INDEPENDENT.is_dir(), reason="../shared/data/independent is not there")
def test_the_body_of_another_renderers_robot_is_not_the_rim():
    # the frame of a renderer that is not catamap's, its mount painted grey: the dark-mount
    # search took the robot's body (117 px) for the rim (273 px)
    img = read_image(INDEPENDENT / "synth0.png")
    rim = rim_in_image(calib_mod.load(INDEPENDENT / "synth0.yaml"))
    im = _painted(img, rim["center_px"], rim["radius_px"], np.full(img.shape[:2], 120.0))
    got = find_features(im, None).rim
    assert abs(got["radius_px"] - rim["radius_px"]) < 2.0
    assert np.hypot(*(np.array(got["center_px"]) - rim["center_px"])) < 2.0


def test_a_rendered_grey_mount_beside_the_bright_surroundings():
    # the mirror's outermost zone shows the walls and people, as bright as a grey mount on some
    # rays: each ray's outermost edge is the rim, and the residual allowed is looser there
    scene = load_scene("knocked").replace(mount_rgb=[120, 120, 120])
    rng = np.random.default_rng(3)
    for _ in range(3):
        true = knock.random_knock(calib_mod.reference(), rng)
    img, truth = render.render(true, scene)
    rim = find_features(img, calib_mod.reference()).rim
    assert np.hypot(*(np.array(rim["center_px"]) - truth["rim_center_px"])) < 0.5
    assert abs(rim["radius_px"] - truth["rim_radius_px"]) < 0.5
