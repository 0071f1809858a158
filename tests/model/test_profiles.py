"""The contract every mirror profile keeps (COLMAP's models_test style: one
example per registered profile, the same checks on each): the slope is the
derivative of the sag, traced hit points lie on the surface, and the traced
reflection obeys the law of reflection.  A kind the dispatch does not know
evaluates to NaN and misses."""

import math

import numpy as np
import pytest

from catamap.model import calibration as calib_mod
from catamap.model import mirror, trace

_R = np.linspace(0.0, 40.0, 41)

# one example per registered profile, keys in file order (a new profile needs one here)
EXAMPLES = {
    "hyperbolic": {"A_mm2": 1000.0, "B_mm2": 1000.0},
    "conic": {"radius_mm": 31.6, "conic_constant": -2.0},
    "asphere": {"radius_mm": 31.6, "conic_constant": -2.0, "coefficients": [1e-6, -1e-9]},
    "tabulated": {"table_mm": [[float(a), float(b)] for a, b in zip(_R, np.sqrt(1000 + _R ** 2) - math.sqrt(1000))]},
}


def test_every_profile_has_an_example():
    assert list(EXAMPLES) == list(mirror.PROFILES)


def _calibration(name):
    doc = calib_mod.reference().to_dict()
    m = doc["mirror"]
    for key in mirror.PROFILES["hyperbolic"].KEYS:
        m.pop(key)
    m.update(profile=name, **EXAMPLES[name])
    return calib_mod.from_dict(doc, name)


@pytest.fixture(params=list(mirror.PROFILES), scope="module")
def calib(request):
    return _calibration(request.param)


def test_keys_in_file_order(calib):
    prof = calib.profile()
    assert isinstance(prof, mirror.PROFILES[calib.mirror.profile])
    assert list(calib.mirror.shape) == list(type(prof).KEYS)
    back = calib_mod.loads(calib.to_yaml())
    np.testing.assert_array_equal(back.profile().coef, prof.coef)


def test_slope_is_the_derivative_of_the_sag(calib):
    prof = calib.profile()
    r = np.linspace(0.5, calib.mirror.rim_radius_mm - 0.5, 200)
    h = 1e-5
    numeric = (prof.sag(r + h) - prof.sag(r - h)) / (2 * h)
    np.testing.assert_allclose(prof.slope(r), numeric, rtol=1e-6, atol=1e-8)
    assert prof.sag(0.0) == pytest.approx(0.0, abs=1e-12)
    assert prof.slope(0.0) == pytest.approx(0.0, abs=1e-9)


def _traced(calib, step=9):
    W, H = calib.image_size
    u, v = np.meshgrid(np.arange(0, W, step, dtype=float), np.arange(0, H, step, dtype=float))
    st, hit, rd = trace.mirror_rays_from_pixel(calib, u.ravel(), v.ravel())
    d = trace.camera_rays_from_pixel(calib, u.ravel(), v.ravel())
    ok = st == trace.VALID
    assert ok.sum() > 1000
    return hit[ok], d[ok], rd[ok]


def _local(calib, hit):
    mcx, mcz = calib.mirror.axis_offset_mm
    return hit - np.array([mcx, calib.mirror.apex_height_mm, mcz])


def test_hit_points_lie_on_the_surface(calib):
    prof = calib.profile()
    p = _local(calib, _traced(calib)[0])
    r = np.hypot(p[:, 0], p[:, 2])
    assert r.max() <= calib.mirror.rim_radius_mm + 1e-9
    np.testing.assert_allclose(p[:, 1], prof.sag(r), atol=1e-9)


def test_reflection_law_at_hit_points(calib):
    prof = calib.profile()
    hit, d, rd = _traced(calib)
    p = _local(calib, hit)
    r = np.hypot(p[:, 0], p[:, 2])
    s = prof.slope(r)
    safe = np.where(r > 0, r, 1.0)
    n = np.c_[s * p[:, 0] / safe, -np.ones_like(r), s * p[:, 2] / safe]
    n /= np.linalg.norm(n, axis=1)[:, None]
    np.testing.assert_allclose(np.linalg.norm(rd, axis=1), 1.0, atol=1e-12)
    # equal angles: the normal components are opposite, the tangential ones equal
    np.testing.assert_allclose(np.sum(d * n, axis=1), -np.sum(rd * n, axis=1), atol=1e-9)
    # coplanar: incoming, reflected and the normal in one plane
    np.testing.assert_allclose(np.sum(np.cross(d, rd) * n, axis=1), 0.0, atol=1e-9)
    assert np.all(np.sum(d * n, axis=1) < 0)   # n faces the camera: the rays meet the front


def test_unknown_kind_is_nan_and_a_miss():
    coef = np.array([31.6, -2.0])
    assert math.isnan(mirror.sag_scalar(99, coef, 1.0))
    assert math.isnan(mirror.slope_scalar(99, coef, 1.0))
    assert mirror.intersect_local(99, coef, 35.0, 0.0, -110.0, 0.0, 0.1, 1.0, 0.0) == -1.0
    assert all(math.isnan(c) for c in mirror.normal_local(99, coef, 1.0, 0.1, 0.0))
    assert mirror.intersect_local(mirror.KIND_CONIC, coef, 35.0, 0.0, -110.0, 0.0, 0.1, 1.0, 0.0) > 0.0


def test_a_focus_only_where_the_profile_has_one():
    hyp = _calibration("hyperbolic").profile()
    # y^2/A - r^2/B = 1: the outer focus sqrt(A) + sqrt(A + B) below the apex
    assert hyp.focus_height_mm(110.0) == pytest.approx(110.0 - math.sqrt(1000) - math.sqrt(2000))
    assert _calibration("conic").profile().focus_height_mm(110.0) is not None
    assert _calibration("asphere").profile().focus_height_mm(110.0) is None
    assert _calibration("tabulated").profile().focus_height_mm(110.0) is None
