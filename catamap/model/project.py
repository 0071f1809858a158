"""Forward projection: ground points and camera-frame points to pixels.

``pixel_from_ground`` solves the non-single-viewpoint projection by damped
Newton on the trace itself (:func:`catamap.model.trace.ground_from_pixel`),
from the guesses of a coarse inverse table (:mod:`catamap.model.inverse_table`,
re-exported here as ``inverse_table``); ``pixel_from_camera_point``
projects points seen directly through the lens (no mirror).

Status codes: those of :mod:`catamap.model.trace`, plus 5 (``OUTSIDE``):
seen by the mirror but outside the image frame.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from catamap.model import layout as L
from catamap.model import lens as lens_mod
from catamap.model.geometry import CalibrationLike, geometry
from catamap.model.inverse_table import inverse_table
from catamap.model.trace import (
    MISS,
    OUTSIDE,
    VALID,
    _ground_call,
    _ground_kernel,
    flat_broadcast,
)
from catamap.util.jit import jit, pjit, prange, threads_for

# ---------------------------------------------------------------------------
# Bare camera
# ---------------------------------------------------------------------------


@jit(inline="always")
def pixel_of_camera_point(x, y, z, P):
    """(u, v) of one camera-frame point seen directly through the lens."""
    R = P[L.RCCD:L.RCCD + 9]
    # sensor normal N = R_ccd (0, 1, 0), sensor centre S0 = (0, -htf, 0)
    Nx, Ny, Nz = R[1], R[4], R[7]
    htf = P[L.HTF]
    inv = 1.0 / math.sqrt(x * x + y * y + z * z)
    ex, ey, ez = lens_mod.unbend(x * inv, y * inv, z * inv, P[L.K], P[L.K + 1], P[L.K + 2], P[L.K + 3])
    # Pp = -s e on the plane (Pp - S0).N = 0
    den = ex * Nx + ey * Ny + ez * Nz
    s = htf * Ny / den
    qx, qy, qz = -s * ex, -s * ey + htf, -s * ez
    # q = R^T (Pp - S0)
    ax = R[0] * qx + R[3] * qy + R[6] * qz
    az = R[2] * qx + R[5] * qy + R[8] * qz
    u = (ax - P[L.DX]) / (P[L.SIGN] * P[L.SU]) + 0.5 * (P[L.W] - 1.0)
    v = (az - P[L.DZ]) / P[L.SV] + 0.5 * (P[L.H] - 1.0)
    return u, v


@pjit
def _camera_point_kernel(p, P, u, v):
    """Bare camera projection: camera-frame points -> pixels."""
    for i in prange(p.shape[0]):
        u[i], v[i] = pixel_of_camera_point(p[i, 0], p[i, 1], p[i, 2], P)


def pixel_from_camera_point(calib: CalibrationLike, points_mm: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of camera-frame points seen directly through the lens (no
    mirror; used for lens calibration).

    Parameters
    ----------
    calib : Calibration or Geometry
    points_mm : (..., 3) array_like
        Camera-frame points (mm).

    Returns
    -------
    u, v : (...) float64 ndarrays
        Pixels (centres at whole numbers).
    """
    g = geometry(calib)
    p = np.asarray(points_mm, dtype=np.float64)
    shape = p.shape[:-1]
    pf = np.ascontiguousarray(p.reshape(-1, 3))
    u = np.empty(pf.shape[0])
    v = np.empty(pf.shape[0])
    with threads_for(pf.shape[0]):
        _camera_point_kernel(pf, g.P, u, v)
    return u.reshape(shape), v.reshape(shape)


# ---------------------------------------------------------------------------
# Newton on the trace
# ---------------------------------------------------------------------------

_H = 1e-4   # px: central differences of the trace, accurate to ~1e-9 relative on this smooth map


@jit(inline="always")
def _one_side(s, x, y, gx, gy):
    """A neighbour's ground point and step, or the centre's and 0 when it is off the mirror."""
    if s != VALID:
        return gx, gy, 0.0
    return x, y, _H


@jit(inline="always")
def _jacobian_of(s1, ax, ay, s2, bx, by, s3, cx, cy, s4, dx, dy, gx, gy):
    """(ok, j11, j21, j12, j22) from the traces at u + h, u - h, v + h, v - h:
    central differences, one-sided at the rim; ok is False where neither
    side is on the mirror."""
    h = _H
    if s1 != VALID or s2 != VALID or s3 != VALID or s4 != VALID:
        ax, ay, hu1 = _one_side(s1, ax, ay, gx, gy)
        bx, by, hu2 = _one_side(s2, bx, by, gx, gy)
        cx, cy, hv1 = _one_side(s3, cx, cy, gx, gy)
        dx, dy, hv2 = _one_side(s4, dx, dy, gx, gy)
        if hu1 + hu2 == 0.0 or hv1 + hv2 == 0.0:
            return False, 0.0, 0.0, 0.0, 0.0
        return (True, (ax - bx) / (hu1 + hu2), (ay - by) / (hu1 + hu2),
                (cx - dx) / (hv1 + hv2), (cy - dy) / (hv1 + hv2))
    return True, (ax - bx) / (2 * h), (ay - by) / (2 * h), (cx - dx) / (2 * h), (cy - dy) / (2 * h)


@jit(inline="always")
def _damped_step(j11, j21, j12, j22, ex, ey):
    """(ok, du, dv, step): the Newton step for the error (ex, ey), at most
    64 px long; ok is False for a singular Jacobian."""
    det = j11 * j22 - j12 * j21
    if det == 0.0:
        return False, 0.0, 0.0, 0.0
    du = -(j22 * ex - j12 * ey) / det
    dv = -(-j21 * ex + j11 * ey) / det
    # damp: never jump more than 64 px, and backtrack off the mirror
    step = math.sqrt(du * du + dv * dv)
    if step > 64.0:
        du *= 64.0 / step
        dv *= 64.0 / step
        step = 64.0
    return True, du, dv, step


# A step shorter than this keeps its Jacobian for the next: over 0.1 px the
# map's Jacobian moves by about 1e-3 of itself, so the steps still close in
# by three orders of magnitude each, for one trace instead of five.
REUSE_BELOW_PX = 0.1


@jit(inline="always")
def _kept(lam, step):
    """The accepted step's length if a following step may reuse its Jacobian, else inf."""
    return lam * step if lam == 1.0 else np.inf


# Below this many active points a lockstep step (six parallel launches)
# costs more than scalar Newton on each point.
SMALL = 4096
LOCKSTEP_MIN = 8 * SMALL   # smaller sets: scalar Newton from the start (one launch)


@jit(inline="always")
def _line_search(uu, vv, du, dv, step, err0, tx, ty, lam, tries, P, kind, coef):
    """(ok, lam, status, x, y): halve the step (from lam, ``tries`` times at
    most) until it lands on the mirror closer to the target (or the step is
    below 1e-7 px)."""
    sn, nx_, ny_ = MISS, np.nan, np.nan
    for _ in range(tries):
        sn, nx_, ny_ = _ground_call(uu + lam * du, vv + lam * dv, P, kind, coef)
        if sn == VALID:
            en = (nx_ - tx) ** 2 + (ny_ - ty) ** 2
            if en < err0 or lam * step < 1e-7:
                return True, lam, sn, nx_, ny_
        lam *= 0.5
    return False, lam, sn, nx_, ny_


@jit(inline="always")
def _newton(uu, vv, s0, gx, gy, tx, ty, iters, P, kind, coef, jac, last):
    """(status, u, v, s0, gx, gy, last): at most ``iters`` damped Newton
    steps on ground_from_pixel(u, v) = (tx, ty) from (uu, vv), whose trace
    is (s0, gx, gy).  ``jac`` (4,): the last Jacobian (j11, j21, j12, j22),
    used again (and updated in place otherwise) while the last accepted
    step, ``last`` px, is below REUSE_BELOW_PX."""
    h = _H
    for _ in range(iters):
        if s0 != VALID:
            break
        if not last < REUSE_BELOW_PX:
            s1, ax, ay = _ground_call(uu + h, vv, P, kind, coef)
            s2, bx, by = _ground_call(uu - h, vv, P, kind, coef)
            s3, cx, cy = _ground_call(uu, vv + h, P, kind, coef)
            s4, dx, dy = _ground_call(uu, vv - h, P, kind, coef)
            ok, jac[0], jac[1], jac[2], jac[3] = _jacobian_of(s1, ax, ay, s2, bx, by, s3, cx, cy, s4, dx, dy, gx, gy)
            if not ok:
                break
        ok, du, dv, step = _damped_step(jac[0], jac[1], jac[2], jac[3], gx - tx, gy - ty)
        if not ok:
            break
        err0 = (gx - tx) ** 2 + (gy - ty) ** 2
        ok, lam, sn, nx_, ny_ = _line_search(uu, vv, du, dv, step, err0, tx, ty, 1.0, 30, P, kind, coef)
        if not ok:
            break
        uu += lam * du
        vv += lam * dv
        s0, gx, gy = sn, nx_, ny_
        last = _kept(lam, step)
        if lam * step < 1e-10:
            return VALID, uu, vv, s0, gx, gy, last
    return MISS, uu, vv, s0, gx, gy, last


@pjit
def _newton_rest(act, na, x, y, uu, vv, s0, gx, gy, iters, P, kind, coef, jac, last, status):
    """The remaining steps of the active points act[:na], each on its own (scalar Newton)."""
    for m in prange(na):
        k = act[m]
        status[k], uu[k], vv[k], s0[k], gx[k], gy[k], last[k] = _newton(
            uu[k], vv[k], s0[k], gx[k], gy[k], x[k], y[k], iters, P, kind, coef, jac[k], last[k])


@pjit
def _project_kernel(x, y, u0, v0, P, kind, coef, u, v, status):
    """Forward projection of each (x, y) on its own, by scalar Newton from (u0, v0)."""
    jac = np.empty((x.size, 4))
    for i in prange(x.size):
        uu, vv = u0[i], v0[i]
        s0, gx, gy = MISS, np.nan, np.nan
        if math.isfinite(uu) and math.isfinite(vv):
            s0, gx, gy = _ground_call(uu, vv, P, kind, coef)
        st, uu, vv, s0, gx, gy, _ = _newton(uu, vv, s0, gx, gy, x[i], y[i], 40, P, kind, coef, jac[i], np.inf)
        status[i] = st
        _finish_one(i, x, y, uu, vv, gx, gy, s0, P, u, v, status)


@pjit
def _halvings_rest(pend, n_p, tries, uu, vv, gx, gy, s0, x, y, du, dv, step, lam, last, P, kind, coef, state):
    """The remaining halvings of the pending points pend[:n_p], each on its own; state as in :func:`_accept`."""
    for m in prange(n_p):
        k = pend[m]
        err0 = (gx[k] - x[k]) ** 2 + (gy[k] - y[k]) ** 2
        ok, lam[k], sn, nx_, ny_ = _line_search(uu[k], vv[k], du[k], dv[k], step[k], err0, x[k], y[k], lam[k],
                                                tries, P, kind, coef)
        state[m] = 0
        if ok:
            uu[k] += lam[k] * du[k]
            vv[k] += lam[k] * dv[k]
            s0[k], gx[k], gy[k] = sn, nx_, ny_
            last[k] = _kept(lam[k], step[k])
            state[m] = 2 if lam[k] * step[k] < 1e-10 else 1


# Newton in lockstep: every step gathers the active points' trace positions
# into one contiguous array and traces them in one parallel loop, which the
# compiler vectorises for conic mirrors (trace._ground_kernel).


@pjit
def _positions(act, na, uu, vv, du, dv, lam, jac, tu, tv):
    """Where to trace: for each active point k = act[m], its four Jacobian
    neighbours u +- h, v +- h at 4m .. 4m+3 (``jac``), or its trial step u + lam du at m."""
    h = _H
    for m in prange(na):
        k = act[m]
        if jac:
            tu[4 * m], tv[4 * m] = uu[k] + h, vv[k]
            tu[4 * m + 1], tv[4 * m + 1] = uu[k] - h, vv[k]
            tu[4 * m + 2], tv[4 * m + 2] = uu[k], vv[k] + h
            tu[4 * m + 3], tv[4 * m + 3] = uu[k], vv[k] - h
        else:
            tu[m], tv[m] = uu[k] + lam[k] * du[k], vv[k] + lam[k] * dv[k]


@jit
def _trace_positions(act, na, uu, vv, du, dv, lam, jac, P, kind, coef, w):
    """Trace the positions of :func:`_positions` into w's ts, tx, ty."""
    tu, tv, ts, tx, ty = w
    nt = 4 * na if jac else na
    _positions(act, na, uu, vv, du, dv, lam, jac, tu, tv)
    _ground_kernel(tu, tv, nt, P, kind, coef, tx, ty, ts)


@pjit
def _jacobians(need, nn, gx, gy, ts, tx, ty, jac):
    """The Jacobians of the points need[:nn] from their four traces (NaN
    where neither side of an axis is on the mirror)."""
    for m in prange(nn):
        k = need[m]
        i = 4 * m
        good, j11, j21, j12, j22 = _jacobian_of(ts[i], tx[i], ty[i], ts[i + 1], tx[i + 1], ty[i + 1],
                                                ts[i + 2], tx[i + 2], ty[i + 2], ts[i + 3], tx[i + 3], ty[i + 3],
                                                gx[k], gy[k])
        if not good:
            j11 = j21 = j12 = j22 = np.nan
        jac[k, 0], jac[k, 1], jac[k, 2], jac[k, 3] = j11, j21, j12, j22


@pjit
def _steps(act, na, gx, gy, x, y, jac, du, dv, step, lam, ok):
    """Each active point's damped Newton step from its Jacobian."""
    for m in prange(na):
        k = act[m]
        good = math.isfinite(jac[k, 0])
        if good:
            good, du[k], dv[k], step[k] = _damped_step(jac[k, 0], jac[k, 1], jac[k, 2], jac[k, 3],
                                                       gx[k] - x[k], gy[k] - y[k])
        lam[k] = 1.0
        ok[m] = good


@pjit
def _accept(act, na, uu, vv, gx, gy, s0, x, y, du, dv, step, lam, last, ts, tx, ty, state):
    """Line search: a step that lands on the mirror closer to the target (or
    is below 1e-7 px) moves the point (state 1, or 2 when it has converged);
    otherwise the step halves (state 0)."""
    for m in prange(na):
        k = act[m]
        state[m] = 0
        if ts[m] == VALID:
            en = (tx[m] - x[k]) ** 2 + (ty[m] - y[k]) ** 2
            if en < (gx[k] - x[k]) ** 2 + (gy[k] - y[k]) ** 2 or lam[k] * step[k] < 1e-7:
                uu[k] += lam[k] * du[k]
                vv[k] += lam[k] * dv[k]
                s0[k], gx[k], gy[k] = VALID, tx[m], ty[m]
                last[k] = _kept(lam[k], step[k])
                state[m] = 2 if lam[k] * step[k] < 1e-10 else 1
                continue
        lam[k] *= 0.5


@jit
def _keep(act, na, flags, want):
    """Compact act[:na] to the entries whose flag is ``want``; return their count."""
    n = 0
    for m in range(na):
        if flags[m] == want:
            act[n] = act[m]
            n += 1
    return n


@jit
def _line_search_all(act, na, uu, vv, gx, gy, s0, x, y, du, dv, step, lam, last, P, kind, coef, w, status):
    """At most 30 halvings for every active point; returns how many moved
    without converging (compacted into act), marking the converged VALID."""
    _, _, ts, tx, ty = w
    pend = act[:na].copy()
    state = np.empty(na, dtype=np.uint8)
    moved = np.zeros(x.size, dtype=np.uint8)
    n_p = na
    for r in range(30):
        if n_p == 0:
            break
        if n_p < SMALL:
            _halvings_rest(pend, n_p, 30 - r, uu, vv, gx, gy, s0, x, y, du, dv, step, lam, last, P, kind, coef,
                           state)
        else:
            _trace_positions(pend, n_p, uu, vv, du, dv, lam, False, P, kind, coef, w)
            _accept(pend, n_p, uu, vv, gx, gy, s0, x, y, du, dv, step, lam, last, ts, tx, ty, state)
        for m in range(n_p):
            moved[pend[m]] = state[m]
            if state[m] == 2:
                status[pend[m]] = VALID
        n_p = 0 if n_p < SMALL else _keep(pend, n_p, state, 0)
    for m in range(na):
        state[m] = moved[act[m]]
    return _keep(act, na, state, 1)


@jit
def _newton_all(x, y, u0, v0, P, kind, coef, u, v, status):
    """Damped Newton on ground_from_pixel(u, v) = (x, y) from (u0, v0), all
    points in lockstep; each point takes the steps of a scalar Newton
    (central-difference Jacobian, kept after a short step, at most 64 px,
    backtracking)."""
    n = x.size
    w = (np.empty(4 * n), np.empty(4 * n), np.empty(4 * n, dtype=np.uint8), np.empty(4 * n), np.empty(4 * n))
    uu, vv, gx, gy = u0.copy(), v0.copy(), np.empty(n), np.empty(n)
    du, dv, step, lam = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    jac, last = np.empty((n, 4)), np.full(n, np.inf)
    need = np.empty(n, dtype=np.int64)
    s0 = np.empty(n, dtype=np.uint8)
    _ground_kernel(uu, vv, n, P, kind, coef, gx, gy, s0)
    act = np.empty(n, dtype=np.int64)
    na = 0
    for k in range(n):
        status[k] = MISS
        if not (math.isfinite(uu[k]) and math.isfinite(vv[k])):
            s0[k] = MISS
        if s0[k] == VALID:
            act[na] = k
            na += 1
    for it in range(40):
        if na < SMALL:
            _newton_rest(act, na, x, y, uu, vv, s0, gx, gy, 40 - it, P, kind, coef, jac, last, status)
            break
        nn = 0
        for m in range(na):     # the points whose Jacobian is traced afresh
            if not last[act[m]] < REUSE_BELOW_PX:
                need[nn] = act[m]
                nn += 1
        if nn:
            _trace_positions(need, nn, uu, vv, du, dv, lam, True, P, kind, coef, w)
            _jacobians(need, nn, gx, gy, w[2], w[3], w[4], jac)
        ok = np.empty(na, dtype=np.bool_)
        _steps(act, na, gx, gy, x, y, jac, du, dv, step, lam, ok)
        na = _keep(act, na, ok, True)
        na = _line_search_all(act, na, uu, vv, gx, gy, s0, x, y, du, dv, step, lam, last, P, kind, coef, w,
                              status)
    _finish(x, y, uu, vv, gx, gy, s0, P, u, v, status)


@jit(inline="always")
def _finish_one(k, x, y, uu, vv, gx, gy, s0, P, u, v, status):
    """Point k's pixel and status: a point that stopped on the mirror counts
    as solved when within 1e-6 of the local scale of its target."""
    if s0 == VALID and status[k] != VALID:
        if (gx - x[k]) ** 2 + (gy - y[k]) ** 2 < 1e-12 * (1.0 + x[k] * x[k] + y[k] * y[k]):
            status[k] = VALID
    if status[k] == VALID:
        u[k], v[k] = uu, vv
        if uu < -0.5 or vv < -0.5 or uu > P[L.W] - 0.5 or vv > P[L.H] - 0.5:
            status[k] = OUTSIDE
    else:
        u[k], v[k] = np.nan, np.nan


@pjit
def _finish(x, y, uu, vv, gx, gy, s0, P, u, v, status):
    """:func:`_finish_one` for every point of the lockstep."""
    for k in prange(x.size):
        _finish_one(k, x, y, uu[k], vv[k], gx[k], gy[k], s0[k], P, u, v, status)


def pixel_from_ground(calib: CalibrationLike, x_mm: ArrayLike, y_mm: ArrayLike,
                      guess: tuple[ArrayLike, ArrayLike] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward projection of robot-frame ground points to sub-pixels.

    Solves the non-single-viewpoint projection by Newton's method on the
    trace itself, so it holds under every misalignment and round-trips with
    :func:`~catamap.model.trace.ground_from_pixel` to better than 1e-6 px.

    Parameters
    ----------
    calib : Calibration or Geometry
    x_mm, y_mm : array_like
        Robot frame (mm), broadcast together to a shape S.
    guess : (u, v) arrays of shape S, optional
        Starting pixels (e.g. a previous calibration's solution, for tools
        that re-project the same ground points on every parameter change);
        non-finite entries fall back to the built-in inverse table.

    Returns
    -------
    u, v : (S) float64 ndarrays
        Pixels, NaN where no pixel sees the point.
    status : (S) uint8 ndarray
        0 seen inside the image, 1 not seen by the mirror, 5 seen by the
        mirror but outside the image frame.
    """
    g = geometry(calib)
    shape, (xf, yf) = flat_broadcast(x_mm, y_mm)
    if guess is not None:
        u0 = np.broadcast_to(np.asarray(guess[0], np.float64), shape).ravel().copy()
        v0 = np.broadcast_to(np.asarray(guess[1], np.float64), shape).ravel().copy()
        bad = ~(np.isfinite(u0) & np.isfinite(v0))
        if bad.any():
            gu, gv = inverse_table(calib).guess(xf[bad], yf[bad])
            u0[bad], v0[bad] = gu, gv
    else:
        u0, v0 = inverse_table(calib).guess(xf, yf)
    u = np.empty(xf.size)
    v = np.empty(xf.size)
    st = np.empty(xf.size, dtype=np.uint8)
    args = (xf, yf, np.ascontiguousarray(u0), np.ascontiguousarray(v0), g.P, g.kind, g.coef, u, v, st)
    if xf.size >= LOCKSTEP_MIN:
        _newton_all(*args)
    else:
        # each point costs about 20 traces: weigh the work, not the points
        with threads_for(20 * xf.size):
            _project_kernel(*args)
    return u.reshape(shape), v.reshape(shape), st.reshape(shape)
