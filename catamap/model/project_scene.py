"""Forward projection of scene points seen in the mirror: camera-frame
points -> mirror points -> pixels, the exact inverse of the trace.

A non-central mirror has no viewpoint to project through, so the mirror
point is found from Fermat's principle: the light path pinhole -> M -> X
is stationary over M on the mirror, and for a convex mirror it is a
minimum.  M is parametrised by its offset (a, b) from the mirror axis,
M = (mcx + a, mtf + sag(r), mcz + b) with r = hypot(a, b); the gradient of
the path length is zero exactly where the reflection law holds.  The
start is the best radius along the plane through the axis and X (the
exact answer for an aligned mirror), then damped Newton on (a, b).
The pixel is then the bare-lens projection of M
(:func:`catamap.model.project.pixel_of_camera_point`).

Status codes as :mod:`catamap.model.project`: 0 valid, 1 no reflection
within the rim (or X is behind the mirror), 5 outside the image frame;
on request, 6 for a reflection found on the surface continued beyond the
rim (what a fit needs to be drawn back: a corner there is not seen).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from catamap.model import layout as L
from catamap.model import mirror as mirror_mod
from catamap.model.geometry import CalibrationLike, geometry
from catamap.model.project import pixel_of_camera_point
from catamap.model.trace import MISS, OUTSIDE, VALID
from catamap.util.jit import jit, pjit, prange, threads_for

_STARTS = 24        # radii sampled along the axial plane for the start
_ITERS = 40         # Newton iterations at most (quadratic: 4 to 6 are typical)
_H = 1e-6           # mm: forward difference of the gradient for the Hessian
_TOL = 1e-11        # mm: Newton step at which M is converged
# mm: a full Newton step this short is the last: the next (the step squared
# times the curvature's scale, or 1e-6 of it by the Hessian's difference) is below _TOL
_LAST_STEP = 1e-6
# mm: after a full Newton step this short the Hessian is kept (it changes by
# about the step over the mirror's radius of curvature, the convergence's ratio)
_REUSE_BELOW = 1e-3
BEYOND_RIM = 6      # status: reflected on the surface continued beyond the rim (only with beyond_rim=True)
NOT_FOUND, FOUND, FOUND_BEYOND = 0, 1, 2


@jit(inline="always")
def _path(a, b, ox, oy, oz, xx, xy, xz, kind, coef):
    """(path length, gradient over a, b) of pinhole -> M(a, b) -> X, local frame."""
    r = math.sqrt(a * a + b * b)
    my = mirror_mod.sag_scalar(kind, coef, r)
    s = mirror_mod.slope_scalar(kind, coef, r)
    d1x, d1y, d1z = a - ox, my - oy, b - oz
    d2x, d2y, d2z = a - xx, my - xy, b - xz
    n1 = math.sqrt(d1x * d1x + d1y * d1y + d1z * d1z)
    n2 = math.sqrt(d2x * d2x + d2y * d2y + d2z * d2z)
    ex, ey, ez = d1x / n1 + d2x / n2, d1y / n1 + d2y / n2, d1z / n1 + d2z / n2
    if r > 0.0:
        ga = ex + ey * s * a / r
        gb = ez + ey * s * b / r
    else:
        ga, gb = ex, ez
    return n1 + n2, ga, gb


@jit(inline="always")
def _start(ox, oy, oz, xx, xy, xz, rmax, kind, coef):
    """Best (a, b) on the axial plane through X: coarse samples, then a
    parabola through the best sample and its neighbours."""
    h = math.hypot(xx, xz)
    ca, sa = (xx / h, xz / h) if h > 0.0 else (1.0, 0.0)
    best, fb = 0, np.inf
    for k in range(_STARTS + 1):
        r = rmax * k / _STARTS
        f, _, _ = _path(r * ca, r * sa, ox, oy, oz, xx, xy, xz, kind, coef)
        if f < fb:
            best, fb = k, f
    r = rmax * best / _STARTS
    if 0 < best < _STARTS:
        step = rmax / _STARTS
        fm, _, _ = _path((r - step) * ca, (r - step) * sa, ox, oy, oz, xx, xy, xz, kind, coef)
        fp, _, _ = _path((r + step) * ca, (r + step) * sa, ox, oy, oz, xx, xy, xz, kind, coef)
        den = fm - 2.0 * fb + fp
        if den > 0.0:
            r += 0.5 * step * (fm - fp) / den
    return r * ca, r * sa


@jit
def mirror_point_of_scene_point(x, y, z, P, kind, coef, ga0, gb0):
    """(ok, M) for one camera-frame point: the mirror point (camera frame,
    mm) whose reflection the pinhole sees X in.  (ga0, gb0): a guess of
    M's offset from the mirror axis (mm), or NaN to search for one."""
    mcx, mtf, mcz, rim = P[L.MCX], P[L.MTF], P[L.MCZ], P[L.RIM]
    ox, oy, oz = -mcx, -mtf, -mcz
    xx, xy, xz = x - mcx, y - mtf, z - mcz
    rmax = 1.5 * rim
    if ga0 == ga0 and math.hypot(ga0, gb0) < rmax:
        a, b = ga0, gb0
    else:
        a, b = _start(ox, oy, oz, xx, xy, xz, rmax, kind, coef)
    f, ga, gb = _path(a, b, ox, oy, oz, xx, xy, xz, kind, coef)
    done = False
    reuse, h11, h22, hs, det, newton = False, 0.0, 0.0, 0.0, 0.0, False
    for _ in range(_ITERS):
        if not reuse:
            _, ha, hb = _path(a + _H, b, ox, oy, oz, xx, xy, xz, kind, coef)
            _, ka, kb = _path(a, b + _H, ox, oy, oz, xx, xy, xz, kind, coef)
            h11, h21 = (ha - ga) / _H, (hb - gb) / _H
            h12, h22 = (ka - ga) / _H, (kb - gb) / _H
            hs = 0.5 * (h21 + h12)
            det = h11 * h22 - hs * hs
            newton = det > 0.0 and h11 > 0.0
        if newton:
            da, db = -(h22 * ga - hs * gb) / det, -(h11 * gb - hs * ga) / det
        else:   # not convex here: a gradient step of the curvature's size
            c = max(abs(h11), abs(h22), 1e-3)
            da, db = -ga / c, -gb / c
        lam = 1.0
        for _ in range(30):
            na, nb_ = a + lam * da, b + lam * db
            if math.hypot(na, nb_) <= rmax:
                fn, gna, gnb = _path(na, nb_, ox, oy, oz, xx, xy, xz, kind, coef)
                if fn <= f + 1e-13 * f:
                    break
            lam *= 0.5
        else:
            break
        a, b, f, ga, gb = na, nb_, fn, gna, gnb
        step = lam * math.hypot(da, db)
        if step < _TOL or (newton and lam == 1.0 and step < _LAST_STEP):
            done = True
            break
        reuse = newton and lam == 1.0 and step < _REUSE_BELOW
    r = math.hypot(a, b)
    my = mirror_mod.sag_scalar(kind, coef, r)
    mx, mz = a + mcx, b + mcz
    # both the pinhole and X must lie on the camera's side of the tangent plane
    nx, ny, nz = mirror_mod.normal_local(kind, coef, a, my, b)
    side_o = (ox - a) * nx + (oy - my) * ny + (oz - b) * nz
    side_x = (xx - a) * nx + (xy - my) * ny + (xz - b) * nz
    found = done and side_o > 0.0 and side_x > 0.0
    return (FOUND if r <= rim else FOUND_BEYOND) if found else NOT_FOUND, mx, my + mtf, mz


@pjit
def _scene_kernel(p, P, kind, coef, guess, beyond, u, v, status, m):
    W, H = P[L.W], P[L.H]
    for i in prange(p.shape[0]):
        ga, gb = guess[i, 0] - P[L.MCX], guess[i, 2] - P[L.MCZ]
        found, mx, my, mz = mirror_point_of_scene_point(p[i, 0], p[i, 1], p[i, 2], P, kind, coef, ga, gb)
        m[i, 0], m[i, 1], m[i, 2] = mx, my, mz
        if found == NOT_FOUND or (found == FOUND_BEYOND and not beyond):
            u[i], v[i], status[i] = np.nan, np.nan, MISS
            continue
        uu, vv = pixel_of_camera_point(mx, my, mz, P)
        u[i], v[i] = uu, vv
        inside = -0.5 <= uu <= W - 0.5 and -0.5 <= vv <= H - 0.5
        status[i] = BEYOND_RIM if found == FOUND_BEYOND else (VALID if inside else OUTSIDE)


def pixel_from_scene_point(calib: CalibrationLike, points_mm: ArrayLike,
                           return_mirror: bool = False, guess_mirror_mm: ArrayLike | None = None,
                           beyond_rim: bool = False):
    """Pixels at which camera-frame points are seen in the mirror.

    Parameters
    ----------
    calib : Calibration or Geometry
        A Geometry built with ``exact_lens=True`` inverts the trace of the
        same geometry exactly; a calibration's cached packing uses the lens
        polynomial in the trace, which agrees to its fit accuracy.
    points_mm : (..., 3) array_like
        Camera-frame points (mm) in front of the mirror.
    return_mirror : bool
        Also return the mirror points.
    guess_mirror_mm : (..., 3) array_like, optional
        Mirror points of a nearby geometry (a fit's last evaluation): the
        Newton search starts there instead of searching; NaN rows search.
    beyond_rim : bool
        Give the pixel of a reflection on the surface continued past the
        rim (status 6, up to 1.5 rim radii) instead of status 1.

    Returns
    -------
    u, v : (...) float64 ndarrays
        Pixels (centres at whole numbers); NaN where status is 1.  Pixels
        outside the frame (status 5) are still given.
    status : (...) uint8 ndarray
        0 valid, 1 no reflection within the rim, 5 outside the image, 6 beyond the rim.
    mirror_mm : (..., 3) float64 ndarray, only with ``return_mirror``
        The reflection points on the mirror, camera frame.
    """
    g = geometry(calib)
    p = np.asarray(points_mm, dtype=np.float64)
    if p.shape[-1:] != (3,):
        raise ValueError(f"points_mm: expected shape (..., 3), got {p.shape}")
    shape = p.shape[:-1]
    pf = np.ascontiguousarray(p.reshape(-1, 3))
    n = pf.shape[0]
    u, v, m = np.empty(n), np.empty(n), np.empty((n, 3))
    status = np.empty(n, dtype=np.uint8)
    if guess_mirror_mm is None:
        guess = np.full((n, 3), np.nan)
    else:
        guess = np.ascontiguousarray(np.asarray(guess_mirror_mm, dtype=np.float64).reshape(n, 3))
    with threads_for(n):
        _scene_kernel(pf, g.P, g.kind, g.coef, guess, bool(beyond_rim), u, v, status, m)
    out = (u.reshape(shape), v.reshape(shape), status.reshape(shape))
    return out + (m.reshape(shape + (3,)),) if return_mirror else out
