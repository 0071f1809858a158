"""Mirror profiles: the general conic, the even asphere and the tabulated
profile, each against closed forms and against each other through the trace."""

import math

import numpy as np
import pytest
import yaml

from catamap.model import calibration as calib_mod
from catamap.model import trace


def _with_profile(ref, **mirror):
    doc = yaml.safe_load(ref.to_yaml())
    m = {k: v for k, v in doc["mirror"].items() if k not in ("profile", "A_mm2", "B_mm2")}
    doc["mirror"] = {**m, **mirror}
    return calib_mod.from_dict(doc)


def test_conic_sag_closed_forms(ref):
    r = np.linspace(0, 35, 50)
    sphere = _with_profile(ref, profile="conic", radius_mm=60.0, conic_constant=0.0).profile()
    np.testing.assert_allclose(sphere.sag(r), 60 - np.sqrt(60 ** 2 - r ** 2), atol=1e-12)
    parab = _with_profile(ref, profile="conic", radius_mm=25.0, conic_constant=-1.0).profile()
    np.testing.assert_allclose(parab.sag(r), r ** 2 / 50.0, atol=1e-12)
    hyp = ref.profile()
    np.testing.assert_allclose(hyp.sag(r), np.sqrt(1000 + r ** 2) - math.sqrt(1000), atol=1e-12)
    # slope against a central difference of the sag
    h = 1e-5
    for p in (sphere, parab, hyp):
        num = (p.sag(r[1:-1] + h) - p.sag(r[1:-1] - h)) / (2 * h)
        np.testing.assert_allclose(p.slope(r[1:-1]), num, rtol=1e-7, atol=1e-9)


def _same_map(c1, c2, tol_mm):
    u, v = np.meshgrid(np.arange(0, 640, 9.0), np.arange(0, 480, 9.0))
    x1, y1, s1 = trace.ground_from_pixel(c1, u, v)
    x2, y2, s2 = trace.ground_from_pixel(c2, u, v)
    both = (s1 == 0) & (s2 == 0)
    assert both.sum() > 2000
    # pixels straddling the rim may differ by a hair's breadth
    assert (s1 != s2).sum() < 0.002 * s1.size
    rel = np.hypot(x1 - x2, y1 - y2)[both]
    r = np.hypot(x1, y1)[both]
    near = r < 5000
    assert rel[near].max() < tol_mm


def test_hyperbolic_equals_conic_equals_asphere_equals_table(ref):
    conic = _with_profile(ref, profile="conic", radius_mm=1000 / math.sqrt(1000), conic_constant=-2.0)
    _same_map(ref, conic, 1e-7)
    asph = _with_profile(ref, profile="asphere", radius_mm=1000 / math.sqrt(1000), conic_constant=-2.0,
                         coefficients=[0.0, 0.0])
    _same_map(ref, asph, 1e-6)   # Newton vs closed form
    rr = np.linspace(0, 40, 161)
    table = [[float(a), float(math.sqrt(1000 + a * a) - math.sqrt(1000))] for a in rr]
    tab = _with_profile(ref, profile="tabulated", table_mm=table)
    # a C2 spline through 0.25 mm samples: slope error ~1e-8, 0.2 um at 5 m
    _same_map(ref, tab, 1e-3)
    prof = tab.profile()
    r = np.linspace(0, 35, 777)
    np.testing.assert_allclose(prof.sag(r), np.sqrt(1000 + r ** 2) - math.sqrt(1000), atol=1e-7)


def test_asphere_terms_move_the_ground_points(ref):
    base = dict(profile="asphere", radius_mm=1000 / math.sqrt(1000), conic_constant=-2.0)
    a0 = _with_profile(ref, **base, coefficients=[0.0])
    a1 = _with_profile(ref, **base, coefficients=[2e-6])
    u = np.array([319.5 + 200.0])
    v = np.array([239.5])
    x0, y0, _ = trace.ground_from_pixel(a0, u, v)
    x1, y1, _ = trace.ground_from_pixel(a1, u, v)
    # a steeper outer mirror looks farther out
    assert y1[0] > y0[0] + 10
    # and the hit point satisfies the asphere's own equation
    st, hit, _ = trace.mirror_rays_from_pixel(a1, u, v)
    r = math.hypot(hit[0, 0], hit[0, 2])
    c = 1 / base["radius_mm"]
    sag = c * r * r / (1 + math.sqrt(1 - (1 - 2.0) * c * c * r * r)) + 2e-6 * r ** 4
    assert hit[0, 1] - 110.0 == pytest.approx(sag, abs=1e-9)
