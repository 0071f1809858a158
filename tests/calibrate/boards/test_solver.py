"""The board fit's Levenberg-Marquardt: a bent valley followed by the
step's geodesic acceleration, and the Jacobian's camera-side columns, which
reuse the corners' mirror points, equal to full evaluations."""

from __future__ import annotations

import numpy as np
import pytest
from test_fit import _detections

from catamap.calibrate.boards import basins, fit, solver
from catamap.model import calibration as calib_mod
from catamap.model import presets


def _rosenbrock(k):
    calls = [0]

    def fun(x):
        calls[0] += 1
        return np.array([k * (x[1] - x[0] ** 2), 1.0 - x[0]])

    def jac(x):
        return np.array([[-2.0 * k * x[0], k], [-1.0, 0.0]])

    return fun, jac, calls


def test_a_bent_valley_is_followed_not_crawled():
    # Rosenbrock's valley at k = 1000: the damped steps alone need about 360 Jacobians
    fun, jac, _ = _rosenbrock(1000.0)
    res = solver.levenberg_marquardt(fun, jac, np.array([-1.2, 1.0]), np.zeros(2, bool), 1.0,
                                     max_iter=2000, rtol=1e-15)
    assert np.allclose(res.x, [1.0, 1.0], atol=1e-6)
    assert res.njev < 120


def test_a_solve_told_to_stop_stops_where_it_is():
    fun, jac, _ = _rosenbrock(1000.0)
    x0 = np.array([-1.2, 1.0])
    asked = []
    res = solver.levenberg_marquardt(fun, jac, x0, np.zeros(2, bool), 1.0, max_iter=2000, rtol=1e-15,
                                     stop=lambda: asked.append(1) or len(asked) > 5)
    assert res.njev == 5 and res.jac is None
    # until told, the same steps as a solve that runs on
    five = solver.levenberg_marquardt(fun, jac, x0, np.zeros(2, bool), 1.0, max_iter=5, rtol=1e-15)
    assert np.array_equal(res.x, five.x)


@pytest.mark.parametrize("mirror", ["known", "conic"])
def test_camera_side_columns_equal_full_evaluations(mirror):
    truth = presets.random_knock(calib_mod.reference(), np.random.default_rng(11))
    dets = _detections(truth, 4, 0.1, seed=7)
    setup = fit.make_setup(calib_mod.reference(), mirror=mirror)
    boards = basins._posed(setup.base, dets)
    prob = setup.problem(setup.base, boards)
    x = fit._x0(setup.base, setup.names, boards)
    J = prob.jacobian(x)
    f0 = prob(x)
    h = 1e-6 * np.maximum(1.0, np.abs(x))
    side = [j for j in range(prob.n_opt) if prob.camera_side[j]]
    assert len(side) >= 7
    for j in side:
        xp = x.copy()
        xp[j] += h[j]
        full = (prob._evaluate(xp) - f0) / h[j]
        assert np.allclose(J[:, j], full, rtol=1e-4, atol=1e-3 * np.abs(full).max()), setup.names[j]
