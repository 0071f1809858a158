"""A robust Levenberg-Marquardt for the board fit: dense normal equations
(a board fit has under a few hundred unknowns), Marquardt's diagonal
scaling, and the soft-L1 loss by reweighting at every step.

scipy's trust-region solver needed hundreds of Jacobians on these fits
(a long flat valley: the mirror's scale against its height); Marquardt's
damping walks it in tens (docs/decisions.md).  Where the valley also bends
(the focal length against C's linear and cubic terms, with the camera
unknown), each damped step is cut short by the bend; the step's geodesic
acceleration (Transtrum and Sethna, 2012), the residuals' second
derivative along it from one more evaluation, follows the bend.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

ATOL = 1e-14   # cost (residual units squared) per residual below which a step's gain is rounding
ACCEL_H = 0.1      # fraction of the step at which the residuals' second derivative along it is taken
ACCEL_RATIO = 0.75  # the acceleration is used only while 2 |a| / |v| stays below this (scaled norms)


@dataclass
class Solution:
    """x, the final residuals ``fun``, the robust ``cost``, the Jacobian
    ``jac`` and the robust weights ``weights`` at x, and the number of
    Jacobians ``njev``."""

    x: np.ndarray
    fun: np.ndarray
    cost: float
    jac: np.ndarray
    weights: np.ndarray
    njev: int


def soft_l1(r: np.ndarray, f_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(rho, weight) per residual: rho = 2 f^2 (sqrt(1 + (r/f)^2) - 1), and
    the reweighting w = rho'(r) / (2 r) = 1 / sqrt(1 + (r/f)^2)."""
    z = 1.0 + (r / f_scale) ** 2
    s = np.sqrt(z)
    return 2.0 * f_scale ** 2 * (s - 1.0), 1.0 / s


def _cost(f: np.ndarray, robust: np.ndarray, f_scale: float) -> float:
    rho, _ = soft_l1(f[robust], f_scale)
    return float(0.5 * (rho.sum() + np.sum(f[~robust] ** 2)))


def _accelerated(fun, x, f, J, w, M, d, v) -> np.ndarray | None:
    """v + a / 2, a the geodesic acceleration: the residuals' second
    derivative along v by finite differences, mapped through the same
    damped normal matrix M; None where it is not small against v."""
    rvv = (2.0 / ACCEL_H) * ((fun(x + ACCEL_H * v) - f) / ACCEL_H - J @ v)
    try:
        a = -np.linalg.solve(M, J.T @ (w * rvv))
    except np.linalg.LinAlgError:
        return None
    size_v = math.sqrt(float(np.sum(d * v * v)))
    if not (np.all(np.isfinite(a)) and 2.0 * math.sqrt(float(np.sum(d * a * a))) <= ACCEL_RATIO * size_v):
        return None
    return v + 0.5 * a


def levenberg_marquardt(fun: Callable[[np.ndarray], np.ndarray], jac: Callable[[np.ndarray], np.ndarray],
                        x0: np.ndarray, robust: np.ndarray, f_scale: float, max_iter: int = 100,
                        rtol: float = 1e-10, stop: Callable[[], bool] | None = None) -> Solution:
    """Minimise 1/2 sum rho(f_i) (soft-L1 on the rows ``robust``, squares
    on the others, such as priors).

    Parameters
    ----------
    fun, jac : callables of x giving (m,) residuals and their (m, n) Jacobian.
    x0 : (n,) start.
    robust : (m,) bool, the rows under the robust loss.
    f_scale : the loss's knee, in the residuals' unit.
    max_iter : Jacobians at most.
    rtol : stop when a step lowers the cost by less than this fraction
        (or by less than ``ATOL`` per residual: exact data).
    stop : called before each Jacobian; True abandons the solve (a
        speculative one whose result is no longer wanted: its Solution has
        no ``jac`` nor ``weights``).
    """
    x = np.asarray(x0, dtype=np.float64).copy()
    f = fun(x)
    cost = _cost(f, robust, f_scale)
    lam = 1e-3
    njev = 0
    J = None
    for _ in range(max_iter):
        if stop is not None and stop():
            return Solution(x, f, cost, None, None, njev)
        J = jac(x)
        njev += 1
        w = np.ones_like(f)
        w[robust] = soft_l1(f[robust], f_scale)[1]
        A = J.T @ (w[:, None] * J)
        g = J.T @ (w * f)
        d = np.maximum(np.diag(A), 1e-12 * max(1.0, float(np.diag(A).max())))
        improved = False
        for _ in range(12):
            try:
                M = A + lam * np.diag(d)
                v = -np.linalg.solve(M, g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            # the accelerated step first, then the plain one: never fewer accepted steps than without
            for step in (_accelerated(fun, x, f, J, w, M, d, v), v):
                if step is None:
                    continue
                f_new = fun(x + step)
                cost_new = _cost(f_new, robust, f_scale)
                if np.isfinite(cost_new) and cost_new < cost:
                    improved = True
                    break
            if improved:
                break
            lam *= 4.0
        if not improved:
            break
        drop = cost - cost_new
        x, f, cost = x + step, f_new, cost_new
        lam = max(lam / 3.0, 1e-9)
        if drop < rtol * cost + ATOL * f.size:
            break
    J = jac(x) if J is None or improved else J
    w = np.ones_like(f)
    w[robust] = soft_l1(f[robust], f_scale)[1]
    return Solution(x, f, cost, J, w, njev)
