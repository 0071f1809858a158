"""The branch-free (vectorised) paths of the trace give the branchy scalar
chain's answers: every status, and the ground points to float64 rounding,
including the pixels they hand back (no lens polynomial, a ray along a
paraboloid's axis)."""

import math

import numba as nb
import numpy as np
import pytest
from conftest import knocked

from catamap.model import calibration as calib_mod
from catamap.model import project, trace
from catamap.model.geometry import geometry
from catamap.util.jit import pjit


@pjit
def _scalar_chain(u, v, P, kind, coef, x, y, st):
    for i in nb.prange(u.size):
        st[i], x[i], y[i] = trace._ground_one(u[i], v[i], P, kind, coef)


def _both(calib, u, v):
    g = geometry(calib)
    x0, y0, s0 = np.empty(u.size), np.empty(u.size), np.empty(u.size, np.uint8)
    _scalar_chain(u, v, g.P, g.kind, g.coef, x0, y0, s0)
    x1, y1, s1 = trace.ground_from_pixel(calib, u, v)
    return (x0, y0, s0), (x1, y1, s1)


def _pixels(calib, n, rng):
    W, H = calib.image_size
    return rng.uniform(-0.3 * W, 1.3 * W, n), rng.uniform(-0.3 * H, 1.3 * H, n)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vectorised_conic_trace_is_the_scalar_chain(seed):
    rng = np.random.default_rng(seed)
    calib = knocked(rng)
    u, v = _pixels(calib, 30_000, rng)
    W, H = calib.image_size
    gu, gv = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    u, v = np.concatenate([u, gu.ravel()]), np.concatenate([v, gv.ravel()])
    (x0, y0, s0), (x1, y1, s1) = _both(calib, u, v)
    np.testing.assert_array_equal(s1, s0)
    ok = s0 == 0
    assert ok.sum() > 100_000 and (s0 == trace.MISS).sum() > 10_000
    r = np.hypot(x0[ok], y0[ok])
    err = np.hypot(x1[ok] - x0[ok], y1[ok] - y0[ok])
    near = r < 20_000.0
    assert err[near].max() < 1e-6              # mm, the bound
    # far out a ray grazes the ground, and a rounding of its direction moves the point by kilometres
    # (a ray 3e11 mm out): there the two must agree on the ray, its angle below the horizon
    below_rad = calib.ground.mirror_height_mm * err / r ** 2
    assert below_rad.max() < 1e-12
    assert np.isnan(x1[~ok]).all() and np.isnan(y1[~ok]).all()


def test_pixels_without_the_lens_polynomial_take_the_exact_path(ref):
    # k0 != 0: no polynomial at all; every pixel goes through the exact formula
    calib = ref.with_values({"lens.radial_correction": [0.002, 0.0, 0.001, 0.0045]})
    assert geometry(calib).P[trace.L.LP] == 0.0
    rng = np.random.default_rng(3)
    u, v = _pixels(calib, 20_000, rng)
    (x0, y0, s0), (x1, y1, s1) = _both(calib, u, v)
    np.testing.assert_array_equal(s1, s0)
    np.testing.assert_array_equal(x1, x0)
    np.testing.assert_array_equal(y1, y0)


def test_a_ray_along_a_paraboloids_axis():
    # the ray through the pinhole along the axis meets a paraboloid once (a == 0 in the quadratic)
    doc = calib_mod.reference().to_dict()
    m = doc["mirror"]
    m.pop("A_mm2")
    m.pop("B_mm2")
    m.update(profile="conic", radius_mm=40.0, conic_constant=-1.0)
    calib = calib_mod.from_dict(doc, "paraboloid")
    W, H = calib.image_size
    u, v = np.array([(W - 1) / 2, 10.0]), np.array([(H - 1) / 2, 10.0])
    (x0, y0, s0), (x1, y1, s1) = _both(calib, u, v)
    np.testing.assert_array_equal(s1, s0)
    assert s1[0] == trace.VALID and math.hypot(x1[0], y1[0]) < 1.0
    np.testing.assert_allclose(x1, x0, rtol=1e-12, atol=1e-9)


def test_lockstep_newton_solves_what_scalar_newton_solves():
    rng = np.random.default_rng(7)
    calib = knocked(rng)
    n = project.LOCKSTEP_MIN
    r, a = rng.uniform(150, 9000, n), rng.uniform(-np.pi, np.pi, n)
    x, y = r * np.cos(a), r * np.sin(a)
    u0, v0 = project.inverse_table(calib).guess(x, y)
    g = geometry(calib)
    out = [(np.empty(n), np.empty(n), np.empty(n, np.uint8)) for _ in range(2)]
    for kernel, (u, v, st) in zip((project._newton_all, project._project_kernel), out):
        kernel(x, y, u0, v0, g.P, g.kind, g.coef, u, v, st)
    (u1, v1, s1), (u2, v2, s2) = out
    np.testing.assert_array_equal(s1, s2)
    ok = s1 == trace.VALID
    assert ok.sum() > n // 2
    assert np.abs(u1[ok] - u2[ok]).max() < 1e-6 and np.abs(v1[ok] - v2[ok]).max() < 1e-6
