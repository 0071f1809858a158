"""The one dispatch from a profile's kind to its compiled kernels, shared by
the trace, the renderer and the fits.  A kind without a branch here
evaluates to NaN and its rays miss: it is never taken for another profile.

Verbs (local mirror frame, mm; ``coef`` from the profile's ``pack``)::

    sag_scalar(kind, coef, r)                   height above the apex
    slope_scalar(kind, coef, r)                 d sag / d r
    intersect_local(kind, coef, rim, o, d)      first t >= 0 on the surface, -1 on a miss
    normal_local(kind, coef, x, y, z)           unnormalised normal towards the camera
    sag_array, slope_array                      the scalar verbs over a 1-D array
    rim_check(kind, coef, rim, n)               0, or why the surface fails before the rim
"""

from __future__ import annotations

import math

import numpy as np

from catamap.model.mirror import asphere, conic, tabulated
from catamap.model.mirror.base import within_rim
from catamap.util.jit import jit

KIND_CONIC = conic.KIND
KIND_ASPHERE = asphere.KIND
KIND_TABLE = tabulated.KIND


@jit
def sag_scalar(kind, coef, r):
    """Sag (mm) at radius r (mm); NaN for an unknown kind."""
    if kind == KIND_CONIC:
        return conic.sag(coef, r)
    if kind == KIND_ASPHERE:
        return asphere.sag(coef, r)
    if kind == KIND_TABLE:
        return tabulated.sag(coef, r)
    return np.nan


@jit
def slope_scalar(kind, coef, r):
    """d sag / d r at radius r (mm); NaN for an unknown kind."""
    if kind == KIND_CONIC:
        return conic.slope(coef, r)
    if kind == KIND_ASPHERE:
        return asphere.slope(coef, r)
    if kind == KIND_TABLE:
        return tabulated.slope(coef, r)
    return np.nan


@jit
def sag_array(kind, coef, r):
    """:func:`sag_scalar` over a 1-D float64 array of radii (mm)."""
    out = np.empty_like(r)
    for i in range(r.size):
        out[i] = sag_scalar(kind, coef, r[i])
    return out


@jit
def slope_array(kind, coef, r):
    """:func:`slope_scalar` over a 1-D float64 array of radii (mm)."""
    out = np.empty_like(r)
    for i in range(r.size):
        out[i] = slope_scalar(kind, coef, r[i])
    return out


@jit
def rim_check(kind, coef, rim, n):
    """The surface checked at ``n`` radii evenly from the apex to the rim
    (mm): 0 when its sag and slope are finite everywhere and the slope never
    falls below -1e-12; 1 when one is not finite; 2 when the sag falls (not
    convex).  One call where the profile's constructor checks every surface
    a fit tries."""
    step = rim / (n - 1)
    falls = False
    for i in range(n):
        r = rim if i == n - 1 else i * step
        s = sag_scalar(kind, coef, r)
        d = slope_scalar(kind, coef, r)
        if not (math.isfinite(s) and math.isfinite(d)):
            return 1
        if d < -1e-12:
            falls = True
    return 2 if falls else 0


@jit(inline="always")
def intersect_local(kind, coef, rim, ox, oy, oz, dx, dy, dz):
    """First intersection t >= 0 of the ray o + t d with the physical sheet,
    in the local mirror frame.  Returns t, or -1.0 when the ray misses the
    surface, meets it beyond the rim, or the kind is unknown.  d need not be
    unit length."""
    if kind == KIND_CONIC:
        return conic.intersect(coef, rim, ox, oy, oz, dx, dy, dz)
    if kind == KIND_ASPHERE or kind == KIND_TABLE:
        return _intersect_sag(kind, coef, rim, ox, oy, oz, dx, dy, dz)
    return -1.0


@jit
def _intersect_sag(kind, coef, rim, ox, oy, oz, dx, dy, dz):
    """Sag surfaces: f(t) = y(t) - sag(r(t)) on [0, t_top], where t_top is
    where the ray climbs past the highest point of the surface inside the
    rim; safeguarded Newton (bisection whenever a step leaves the bracket)."""
    if dy <= 0.0:
        return -1.0
    ymax = sag_scalar(kind, coef, rim)
    t_lo = 0.0
    t_hi = (ymax - oy) / dy
    if t_hi <= 0.0:
        return -1.0
    f_lo = oy - sag_scalar(kind, coef, math.sqrt(ox * ox + oz * oz))
    if f_lo > 0.0:
        return -1.0  # starts above the surface: not a camera-side ray
    x = ox + t_hi * dx
    z = oz + t_hi * dz
    rr = math.sqrt(x * x + z * z)
    f_hi = oy + t_hi * dy - sag_scalar(kind, coef, rr)
    if not (f_hi >= 0.0):
        return -1.0
    # start from the ray's crossing of the apex plane, a good first guess
    t = -oy / dy
    if t <= t_lo or t >= t_hi:
        t = 0.5 * (t_lo + t_hi)
    for _ in range(60):
        x = ox + t * dx
        z = oz + t * dz
        rr = math.sqrt(x * x + z * z)
        f = oy + t * dy - sag_scalar(kind, coef, rr)
        if f < 0.0:
            t_lo = t
        else:
            t_hi = t
        if rr > 0.0:
            drdt = (x * dx + z * dz) / rr
        else:
            drdt = 0.0
        fp = dy - slope_scalar(kind, coef, rr) * drdt
        tn = t - f / fp if fp != 0.0 else 0.5 * (t_lo + t_hi)
        if not (tn > t_lo and tn < t_hi):
            tn = 0.5 * (t_lo + t_hi)
        if abs(tn - t) < 1e-12 * (1.0 + abs(t)):
            t = tn
            break
        t = tn
    return within_rim(t, ox, oz, dx, dz, rim)


@jit(inline="always")
def normal_local(kind, coef, x, y, z):
    """Unnormalised surface normal at a surface point (local frame), pointing
    towards the camera side (-y); NaN for an unknown kind."""
    if kind == KIND_CONIC:
        return conic.normal(coef, x, y, z)
    if kind == KIND_ASPHERE or kind == KIND_TABLE:
        rr = math.sqrt(x * x + z * z)
        s = slope_scalar(kind, coef, rr)
        if rr > 0.0:
            return s * x / rr, -1.0, s * z / rr
        return 0.0, -1.0, 0.0
    return np.nan, np.nan, np.nan
