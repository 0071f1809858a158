"""The detectors' shared tools, the mask and the package's public names, on
small arrays with a known answer."""

from __future__ import annotations

import numpy as np

import catamap.detect as detect
from catamap.detect.mask import mask_from_features
from catamap.detect.planes import as_planes, planes
from catamap.detect.polar import circular_median, half_crossings, polar, ray_angles, subpixel_peak
from catamap.detect.posts import post_angles_about
from catamap.report.overlay import overlay


def test_public_names_are_importable():
    for name in detect.__all__:
        assert getattr(detect, name) is not None


def test_planes_pass_through_and_convert():
    img = np.full((4, 5, 3), 128, np.uint8)
    pl = planes(img)
    assert pl.shape == (3, 4, 5) and pl.dtype == np.float32
    assert as_planes(pl) is pl and as_planes(pl[:1]) is not None
    assert as_planes(pl[:1], three=True).shape == (3, 1, 4)   # not three planes: taken as an (H, W, C) image


def test_polar_samples_a_ring():
    vv, uu = np.mgrid[0:101, 0:101].astype(np.float32)
    r = np.hypot(uu - 50, vv - 50)[None]
    s, inside = polar(r, (50, 50), [10.0, 20.0], ray_angles(8))
    assert inside.all() and np.allclose(s[0], [[10.0, 20.0]] * 8, atol=0.1)


def test_profile_tools():
    p = np.array([0.0, 0.0, 2.0, 4.0, 2.0, 0.0])
    assert half_crossings(p, 3, 2.0) == (2.0, 4.0)
    assert half_crossings(np.array([4.0, 3.0, 0.0]), 0, 2.0) == (None, 1 + 1 / 3)
    x = np.r_[10.0, np.zeros(9)]
    assert circular_median(x, 1)[0] == 0.0
    s = -((np.arange(9.0) - 4.3) ** 2)[None]
    assert abs(4 + subpixel_peak(s, np.array([4]))[0] - 4.3) < 1e-9


def _feats():
    return {"rim": {"center_px": [50.0, 50.0], "radius_px": 40.0},
            "lens": {"center_px": [50.0, 50.0], "radius_px": 5.0},
            "body": None,
            "posts": [{"angle_deg": 0.0, "width_deg": 10.0}]}


def test_mask_blanks_outside_lens_and_posts():
    m = mask_from_features((101, 101), _feats())
    assert m.shape == (101, 101) and m.dtype == np.uint8
    assert m[50, 50] == 0 and m[0, 0] == 0          # lens, outside the rim
    assert m[50, 80] == 0 and m[20, 50] == 1        # the post at 0 degrees, free ground
    img = np.zeros((101, 101, 3), np.uint8)
    assert overlay(img, _feats(), m).shape == (101, 101, 3)


def test_post_angles_about_another_centre():
    post = {"angle_deg": 1.0, "width_deg": 1.0, "top_px": [80.0, 50.0], "half_width_px": 2.0,
            "line_px": [80.0, 50.0, 1.0, 0.0]}
    q = post_angles_about([post], (50.0, 50.0))[0]
    assert abs(q["angle_deg"]) < 1e-9
    assert abs(q["width_deg"] - 2 * np.degrees(np.arctan2(2.0, 30.0))) < 1e-9
    assert post["angle_deg"] == 1.0                  # a copy
