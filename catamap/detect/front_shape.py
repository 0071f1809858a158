"""The front's exact shape: a circle cut by a chord, a notch or a bump.

The outline is given in polar form about an origin near its centre; the
shape's radius along each ray is closed-form (:func:`shape_radius`), and its
parameters are fitted by :func:`refine_shape`, a compiled trust-region least
squares on the soft-L1 loss (the same cost as scipy's ``least_squares(...,
loss="soft_l1")``, without its per-iteration Python: the spin's searches
refine the shape dozens of times a frame).

Parameters, in order: p = (cx, cy, R, phi0 rad, a, b)

- cx, cy, R: the circle (units of the radii);
- phi0: the front's axis;
- a: the chord's distance from the centre (flat), the notch's depth or the
  bump's height;
- b: the notch's or bump's half-width (unused by the flat).
"""

from __future__ import annotations

import math

import numpy as np

from catamap.util.jit import jit

KIND_CODE = {"flat": 0, "notch": 1, "bump": 2}
N_PARAMS = 6
DIFF_STEP = 1e-6   # the Jacobian's forward-difference step, relative (scipy's 2-point rule)
FTOL = 1e-8        # stop when a step lowers the cost by less than this share of it ...
XTOL = 1e-8        # ... or moves the parameters by less than this share of them


@jit(inline="always")
def _radius_one(cx, cy, R, cn_, sn_, a, b, code, c, s):
    """The radius along the ray at angle (cos, sin) = (c, s) from the origin
    to the outline of :func:`shape_radius`; ``code`` the kind (KIND_CODE)."""
    uc = c * cx + s * cy
    rc = uc + math.sqrt(max(R * R - (cx * cx + cy * cy - uc * uc), 0.0))
    un = c * cn_ + s * sn_
    ut = -c * sn_ + s * cn_
    cn = cx * cn_ + cy * sn_
    ct = -cx * sn_ + cy * cn_
    if code == 0:
        return min(rc, (a + cn) / un) if un > 1e-9 else rc
    if abs(ut) > 1e-12:
        t1, t2 = (ct - b) / ut, (ct + b) / ut
        t_lo, t_hi = min(t1, t2), max(t1, t2)
    elif abs(ct) < b:
        t_lo, t_hi = -math.inf, math.inf
    else:
        t_lo, t_hi = math.inf, -math.inf
    if code == 1:
        r_in = max((R - a + cn) / un if un > 1e-9 else math.inf, t_lo)
        return r_in if (r_in < t_hi and r_in > 0.0 and r_in < rc) else rc
    if un > 1e-9:
        n_out = (R + a + cn) / un
    elif un < -1e-9:
        n_out = (-0.5 * R + cn) / un
    else:
        n_out = math.inf
    r_out = min(n_out, t_hi)
    return max(rc, r_out) if (t_lo < 0.0 and r_out > 0.0) else rc


@jit
def _radius_kernel(p, code, cphi, sphi, out):
    """out[i]: :func:`_radius_one` at parameters p for every ray i."""
    cn_, sn_ = math.cos(p[3]), math.sin(p[3])
    for i in range(cphi.size):
        out[i] = _radius_one(p[0], p[1], p[2], cn_, sn_, p[4], p[5], code, cphi[i], sphi[i])


@jit
def _radius_jacobian(p, code, cphi, sphi, f0, jac):
    """Forward differences of :func:`_radius_kernel` about its values ``f0``
    at p (N, 6), the steps as scipy's ``2-point`` takes them: DIFF_STEP *
    sign(p) * max(1, |p|), rounded to what p + step represents."""
    n = cphi.size
    f1 = np.empty(n)
    q = p.copy()
    for j in range(N_PARAMS):
        h = DIFF_STEP * (1.0 if p[j] >= 0.0 else -1.0) * max(1.0, abs(p[j]))
        q[j] = p[j] + h
        dx = q[j] - p[j]
        _radius_kernel(q, code, cphi, sphi, f1)
        for i in range(n):
            jac[i, j] = (f1[i] - f0[i]) / dx
        q[j] = p[j]


@jit
def _robust_cost(f, scale):
    """The soft-L1 cost of residuals f: 0.5 s^2 sum 2 (sqrt(1 + (f/s)^2) - 1)."""
    c = 0.0
    for i in range(f.size):
        z = (f[i] / scale) ** 2
        c += math.sqrt(1.0 + z) - 1.0
    return c * scale * scale


@jit
def _robust_normal_equations(f, J, scale, Js, H, g):
    """The Gauss-Newton system of the soft-L1 cost (scipy's scaling of the
    residuals and the Jacobian by the loss's derivatives): Js (N, 6) the
    scaled Jacobian, H = Js^T Js, g = Js^T fs."""
    H[:, :] = 0.0
    g[:] = 0.0
    for i in range(f.size):
        z = (f[i] / scale) ** 2
        rho1 = 1.0 / math.sqrt(1.0 + z)
        w = max(rho1 - 2.0 * z * 0.5 * rho1 ** 3, 1e-16)   # rho' + 2 z rho'', floored as scipy does
        sw = math.sqrt(w)
        fs = f[i] * rho1 / sw
        for j in range(N_PARAMS):
            Js[i, j] = J[i, j] * sw
        for j in range(N_PARAMS):
            g[j] += Js[i, j] * fs
            for k in range(j + 1):
                H[j, k] += Js[i, j] * Js[i, k]
    for j in range(N_PARAMS):
        for k in range(j):
            H[k, j] = H[j, k]


@jit
def _trust_region_step(H, g, delta, step):
    """The step s (scaled variables) minimising g.s + s.H.s / 2 within
    |s| <= delta: Gauss-Newton's when it fits, else the boundary's
    Levenberg-Marquardt step, its damping by Newton's method on the secular
    equation 1/|s(alpha)| = 1/delta (More and Sorensen).  Returns the
    predicted reduction of the cost."""
    lam, V = np.linalg.eigh(H)
    gv = V.T @ g
    lam = np.maximum(lam, 0.0)
    alpha = 0.0
    if lam.min() <= 1e-12 * max(lam.max(), 1e-300) or math.sqrt(np.sum((gv / lam) ** 2)) > delta:
        alpha = max(1e-3 * lam.max(), 1e-300)
        for _ in range(30):
            q = gv / (lam + alpha)
            nq = math.sqrt(np.sum(q * q))
            if abs(nq - delta) < 0.01 * delta:
                break
            dn = -np.sum(q * q / (lam + alpha)) / nq      # d|s| / d alpha
            # Newton on 1/|s| - 1/delta, which is nearly linear in alpha
            alpha = max(alpha - (nq - delta) / dn * nq / delta, 0.1 * alpha)
    s = -(V @ (gv / (lam + alpha)))
    step[:] = s
    return -(g @ s + 0.5 * (s @ (H @ s)))


@jit
def _trf_soft_l1(p0, code, cphi, sphi, r, scale, max_nfev, Js):
    """Trust-region least squares of the soft-L1 cost of shape_radius(p) - r,
    the variables scaled by the Jacobian's column norms (the largest seen);
    returns (p, cost, evaluations), Js the loss-scaled Jacobian at p."""
    n = cphi.size
    p = p0.copy()
    f = np.empty(n)
    _radius_kernel(p, code, cphi, sphi, f)
    f -= r
    cost = _robust_cost(f, scale)
    nfev = 1
    J = np.empty((n, N_PARAMS))
    H = np.empty((N_PARAMS, N_PARAMS))
    g = np.empty(N_PARAMS)
    step_h = np.empty(N_PARAMS)
    q = np.empty(N_PARAMS)
    fq = np.empty(n)
    col = np.zeros(N_PARAMS)
    delta = -1.0
    while True:
        _radius_jacobian(p, code, cphi, sphi, f + r, J)
        _robust_normal_equations(f, J, scale, Js, H, g)
        if np.max(np.abs(g)) < 1e-8 or nfev >= max_nfev:
            break
        for j in range(N_PARAMS):
            cn = math.sqrt(H[j, j])
            col[j] = max(col[j], cn if cn > 0.0 else 1.0)
        d = 1.0 / col
        if delta < 0.0:
            delta = math.sqrt(np.sum((p * col) ** 2))
            delta = delta if delta > 0.0 else 1.0
        Hh = H * np.outer(d, d)
        gh = g * d
        reduction, cq, done = -1.0, cost, False
        while reduction <= 0.0 and nfev < max_nfev:
            predicted = _trust_region_step(Hh, gh, delta, step_h)
            for j in range(N_PARAMS):
                q[j] = p[j] + d[j] * step_h[j]
            _radius_kernel(q, code, cphi, sphi, fq)
            fq -= r
            nfev += 1
            h_norm = math.sqrt(np.sum(step_h * step_h))
            if not np.all(np.isfinite(fq)):
                delta = 0.25 * h_norm
                continue
            cq = _robust_cost(fq, scale)
            reduction = cost - cq
            ratio = reduction / predicted if predicted > 0.0 else (1.0 if predicted == 0.0 and reduction == 0.0
                                                                   else 0.0)
            # the usual radius update: shrink on a poor model, grow on a good step at the boundary
            if ratio < 0.25:
                delta_new = 0.25 * h_norm
            elif ratio > 0.75 and h_norm > 0.95 * delta:
                delta_new = 2.0 * delta
            else:
                delta_new = delta
            step_norm = math.sqrt(np.sum((d * step_h) ** 2))
            done = (reduction < FTOL * cost and ratio > 0.25) or \
                step_norm < XTOL * (XTOL + math.sqrt(np.sum(p * p)))
            if done:
                break
            delta = delta_new
        if reduction > 0.0:
            p[:] = q
            f[:] = fq
            cost = cq
        if done or reduction <= 0.0:
            _radius_jacobian(p, code, cphi, sphi, f + r, J)
            _robust_normal_equations(f, J, scale, Js, H, g)
            break
    return p, cost, nfev


def shape_radius(p, kind: str, cphi: np.ndarray, sphi: np.ndarray) -> np.ndarray:
    """Radius (N,) along rays from the origin at angles (cos, sin) ``cphi``,
    ``sphi`` (N,) of the outline of shape ``kind`` with parameters p (the
    module's list)."""
    out = np.empty(cphi.size)
    _radius_kernel(np.asarray(p, np.float64), KIND_CODE[kind], cphi, sphi, out)
    return out


def refine_shape(phi_deg: np.ndarray, r: np.ndarray, kind: str, p0: np.ndarray, scale: float,
                 max_nfev: int = 40) -> tuple[np.ndarray, float, np.ndarray]:
    """Robust least squares (soft L1 at ``scale``, units of r) of the exact
    outline of ``kind`` to polar points (``phi_deg`` degrees, ``r``, (N,)),
    from p0 (6,).  Returns (parameters (6,), robust cost, the loss-scaled
    Jacobian at the solution (N, 6), whose J^T J is the cost's Gauss-Newton
    Hessian)."""
    t = np.radians(np.asarray(phi_deg, float))
    cphi, sphi = np.ascontiguousarray(np.cos(t)), np.ascontiguousarray(np.sin(t))
    Js = np.empty((cphi.size, N_PARAMS))
    p, cost, _ = _trf_soft_l1(np.asarray(p0, np.float64).copy(), KIND_CODE[kind], cphi, sphi,
                             np.ascontiguousarray(r, dtype=np.float64), float(scale), int(max_nfev), Js)
    return p, float(cost), Js
