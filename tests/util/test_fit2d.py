"""The 2-D fits on points with a known answer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from catamap.util.fit2d import (
    ellipse_params,
    fit_circle,
    fit_circle_robust,
    fit_ellipse,
    fit_line,
    fit_rigid_2d,
    image_angle_deg,
    ransac_circle,
)


def _circle(cu, cv, r, n=200):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return cu + r * np.cos(t), cv - r * np.sin(t)


def test_image_angle_counter_clockwise_with_v_down():
    assert np.allclose(image_angle_deg([1, 0, -1, 0], [0, -1, 0, 1]), [0, 90, 180, 270])
    assert image_angle_deg(1.0, 1e-12) >= 0.0


def test_circle_fits_recover_an_exact_circle():
    u, v = _circle(320.5, 240.25, 200.0)
    for fit in (fit_circle(u, v), ransac_circle(u, v, 0.5), fit_circle_robust(u, v)[:3]):
        assert np.allclose(fit, (320.5, 240.25, 200.0), atol=1e-6)


def test_robust_fit_rejects_outliers():
    u, v = _circle(300.0, 200.0, 150.0)
    rng = np.random.default_rng(1)
    bad = rng.choice(u.size, 40, replace=False)
    grow = 1 + np.where(np.isin(np.arange(u.size), bad), rng.uniform(0.1, 0.3, u.size), 0.0)
    u, v = 300.0 + (u - 300.0) * grow, 200.0 + (v - 200.0) * grow   # outliers 15 to 45 px out
    cu, cv, r, keep, rms = fit_circle_robust(u, v, ransac_px=2.0)
    assert np.hypot(cu - 300.0, cv - 200.0) < 0.02 and abs(r - 150.0) < 0.02
    assert not keep[bad].any() and rms < 0.02


def test_robust_circle_is_the_huber_minimum():
    # the circle's Huber loss is at its least: no step of centre or radius lowers it
    from catamap.util.fit2d import _huber_circle, _huber_cost

    rng = np.random.default_rng(4)
    t = rng.uniform(0.0, 4.0, 300)            # an arc, with heavy-tailed noise
    u = 250.0 + 120.0 * np.cos(t) + rng.standard_t(2, t.size)
    v = 180.0 + 120.0 * np.sin(t) + rng.standard_t(2, t.size)
    cu, cv, r = _huber_circle(u, v, *fit_circle(u, v), scale=0.7)

    def cost(p):
        return _huber_cost(np.hypot(u - p[0], v - p[1]) - p[2], 0.7)

    best = cost((cu, cv, r))
    for d in np.vstack([np.eye(3), -np.eye(3)]) * 1e-3:
        assert cost(np.add((cu, cv, r), d)) >= best


def test_ellipse_layouts_agree():
    t = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    u, v = 320 + 100 * np.cos(t), 240 - 60 * np.sin(t)
    cu, cv, a, b, ang = ellipse_params(u, v)
    d = fit_ellipse(u, v)
    assert d == {"center_px": [cu, cv], "semi_axes_px": [a, b], "angle_deg": ang}
    assert abs(a - 100) < 0.1 and abs(b - 60) < 0.1 and min(ang, 180 - ang) < 0.1
    assert fit_ellipse(u[:19], v[:19]) is None


def test_line_direction_follows_the_points():
    s = np.linspace(0, 10, 11)
    p, d = fit_line(5 - 0.6 * s, 2 + 0.8 * s)
    assert np.allclose(d, [-0.6, 0.8]) and np.allclose(p, [5 - 3.0, 2 + 4.0])
    _, d2 = fit_line((5 - 0.6 * s)[::-1], (2 + 0.8 * s)[::-1])
    assert np.allclose(d2, [0.6, -0.8])


@pytest.mark.parametrize("theta", [0.7, -2.9, math.pi - 1e-3])
def test_fit_rigid_2d_recovers_a_turn_and_shift(theta):
    rng = np.random.default_rng(3)
    p = rng.uniform(-2000, 2000, (40, 2))
    c, s = math.cos(theta), math.sin(theta)
    q = p @ np.array([[c, -s], [s, c]]).T + [120.0, -45.0]
    got, t = fit_rigid_2d(p, q + rng.normal(0, 0.01, q.shape))
    assert math.remainder(got - theta, 2 * math.pi) == pytest.approx(0.0, abs=1e-5)
    assert t == pytest.approx([120.0, -45.0], abs=0.05)
