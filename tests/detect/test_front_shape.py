"""The front's exact shape and its compiled robust fit: the shape's radius
against the geometry it describes, the fit against scipy's least squares
on the same cost, and the recovery of known shapes from noisy outlines."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from catamap.detect.front_shape import KIND_CODE, _radius_jacobian, refine_shape, shape_radius


def _outline(kind, p, n=400, noise=0.0, seed=0):
    phi = np.linspace(0.0, 360.0, n, endpoint=False)
    t = np.radians(phi)
    r = shape_radius(p, kind, np.cos(t), np.sin(t))
    return phi, r + np.random.default_rng(seed).normal(0.0, noise, n)


def test_flat_radius_is_the_circle_cut_by_its_chord():
    # a circle of radius 100 about (3, -2), cut by the chord 80 from its centre towards 30 degrees
    p = np.array([3.0, -2.0, 100.0, math.radians(30.0), 80.0, 0.0])
    phi, r = _outline("flat", p)
    x, y = r * np.cos(np.radians(phi)) - 3.0, r * np.sin(np.radians(phi)) + 2.0
    along = x * math.cos(p[3]) + y * math.sin(p[3])
    on_circle = np.abs(np.hypot(x, y) - 100.0) < 1e-9
    on_chord = np.abs(along - 80.0) < 1e-9
    assert np.all(on_circle | on_chord)
    assert np.all(along <= 80.0 + 1e-9)
    assert on_chord.sum() > 0.05 * len(phi)


def test_notch_radius_stays_inside_the_circle():
    p = np.array([0.0, 0.0, 100.0, 0.0, 15.0, 25.0])
    phi, r = _outline("notch", p)
    assert np.all(r <= 100.0 + 1e-9)
    x = r * np.cos(np.radians(phi))
    y = r * np.sin(np.radians(phi))
    bottom = (np.abs(y) < 20.0) & (x > 0)
    assert np.allclose(x[bottom], 85.0)


@pytest.mark.parametrize("kind, p", [
    ("flat", [1.5, -0.8, 240.0, math.radians(12.0), 192.0, 0.0]),
    ("notch", [-2.0, 1.0, 250.0, math.radians(-40.0), 30.0, 45.0]),
    ("bump", [0.5, 0.5, 230.0, math.radians(100.0), 20.0, 35.0]),
])
def test_fit_recovers_a_shape_from_a_noisy_outline(kind, p):
    p = np.array(p)
    phi, r = _outline(kind, p, noise=0.3, seed=4)
    # start a little off: the centre 3 mm away, the axis 2 degrees, the depth 5 %; a wall is a
    # step in r(phi), so a notch's or bump's width has no gradient and comes from the seeds, exact here
    p0 = p + np.array([3.0, -2.0, 4.0, math.radians(2.0), 0.05 * p[4], 0.0])
    fit, cost, J = refine_shape(phi, r, kind, p0, scale=0.6)
    assert J.shape == (len(phi), 6)
    assert np.all(np.abs(fit[:3] - p[:3]) < 0.1)
    # the walls' steps leave the axis to a fraction of a degree (the heading is read from the front's
    # straight part, catamap.detect.front._bottom_heading); the flat's chord pins it
    assert abs(math.degrees(fit[3] - p[3])) < (0.05 if kind == "flat" else 0.5)
    assert abs(fit[4] - p[4]) < 0.2


def test_fit_reaches_scipys_minimum_of_the_same_cost():
    p = np.array([2.0, 1.0, 240.0, math.radians(200.0), 190.0, 0.0])
    phi, r = _outline("flat", p, noise=0.5, seed=9)
    r[::37] += 25.0                           # outliers: the loss is robust
    p0 = p + np.array([-4.0, 3.0, -5.0, math.radians(-3.0), 6.0, 0.0])
    fit, cost, _ = refine_shape(phi, r, "flat", p0, scale=1.0, max_nfev=200)
    t = np.radians(phi)
    c, s = np.cos(t), np.sin(t)

    def jac(q):
        J = np.empty((len(phi), 6))
        _radius_jacobian(np.asarray(q, float), KIND_CODE["flat"], c, s, shape_radius(q, "flat", c, s), J)
        return J

    ref = least_squares(lambda q: shape_radius(q, "flat", c, s) - r, p0, jac=jac, loss="soft_l1", f_scale=1.0,
                        x_scale="jac", ftol=1e-12, xtol=1e-12, max_nfev=500)
    assert cost <= ref.cost * (1.0 + 1e-6)
    assert np.all(np.abs(fit[:3] - ref.x[:3]) < 1e-3)
    assert abs(math.degrees(fit[3] - ref.x[3])) < 1e-4
