"""The conic profile: sag = c r^2 / (1 + sqrt(1 - (1+k) c^2 r^2)), c = 1/R.

Keys, in file order::

    radius_mm        R, the radius of curvature at the apex
    conic_constant   k: 0 sphere, -1 < k < 0 or k > 0 ellipsoid, -1 paraboloid,
                     k < -1 hyperboloid

Coefficients: ``[R, k]``.  Rays meet it in closed form (a quadratic).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from catamap.model.mirror.base import Profile, within_rim
from catamap.util.jit import jit
from catamap.util.validate import Spec

KIND = 0


class Conic(Profile):
    """A conic of revolution (sphere, ellipsoid, paraboloid, hyperboloid)."""

    KEYS = {"radius_mm": Spec("float", None, 0.0, 1e6, False, True),
            "conic_constant": Spec("float", None, -1e3, 1e3, True, True)}
    KIND = KIND
    RIM_KEY = "mirror.radius_mm"

    def pack(self, keys: dict[str, Any]) -> np.ndarray:
        """The coefficients (see the module docstring) of the validated keys."""
        self.radius_mm = float(keys["radius_mm"])
        self.conic_constant = float(keys["conic_constant"])
        return np.array([self.radius_mm, self.conic_constant])

    def focus_height_mm(self, apex_height_mm: float) -> float | None:
        """The outer focus of a hyperboloid (k < -1): a = -R/(1+k) from the
        centre to the apex, c = a sqrt(-k) from the centre to the focus."""
        k = self.conic_constant
        if k >= -1.0:
            return None
        a = -self.radius_mm / (1.0 + k)
        c = a * math.sqrt(-k)
        return apex_height_mm - a - c


@jit(inline="always")
def conic_sag(R, k, r):
    """The conic's sag (mm) at radius r for apex radius R and constant k; NaN past its extent."""
    c = 1.0 / R
    q = 1.0 - (1.0 + k) * c * c * r * r
    if q < 0.0:
        return np.nan
    return c * r * r / (1.0 + math.sqrt(q))


@jit(inline="always")
def conic_slope(R, k, r):
    """The conic's d sag / d r at radius r; NaN where the surface turns vertical or ends."""
    c = 1.0 / R
    q = 1.0 - (1.0 + k) * c * c * r * r
    if q <= 0.0:
        return np.nan
    return c * r / math.sqrt(q)


@jit(inline="always")
def sag(coef, r):
    """Sag (mm) at radius r (mm)."""
    return conic_sag(coef[0], coef[1], r)


@jit(inline="always")
def slope(coef, r):
    """d sag / d r at radius r (mm)."""
    return conic_slope(coef[0], coef[1], r)


@jit(inline="always")
def intersect(coef, rim, ox, oy, oz, dx, dy, dz):
    """First root t >= 0 of r^2 + (1+k) y^2 - 2 R y = 0 along o + t d on the
    sheet through the apex ((1+k) y <= R), or -1 when it misses or meets the
    surface beyond the rim.  Straight-line code with one division shared by
    the two roots (the trace's hottest step)."""
    R = coef[0]
    e = 1.0 + coef[1]
    a = dx * dx + dz * dz + e * dy * dy
    b = ox * dx + oz * dz + e * oy * dy - R * dy
    c = ox * ox + oz * oz + e * oy * oy - 2.0 * R * oy
    disc = b * b - a * c
    if disc < 0.0:
        return -1.0
    sq = math.sqrt(disc)
    q = -(b + sq) if b >= 0.0 else sq - b
    aq = a * q
    if aq == 0.0:
        # a == 0: a single root c / q (a ray parallel to a paraboloid's axis)
        if q == 0.0:
            return -1.0
        t1 = c / q
        t2 = -1.0
    else:
        inv = 1.0 / aq
        t1 = c * a * inv   # c / q
        t2 = q * q * inv   # q / a
        if t1 > t2:
            t1, t2 = t2, t1
    t = -1.0
    if t1 >= 0.0 and e * (oy + t1 * dy) <= R:
        t = t1
    elif t2 >= 0.0 and e * (oy + t2 * dy) <= R:
        t = t2
    if t < 0.0:
        return -1.0
    return within_rim(t, ox, oz, dx, dz, rim)


@jit(inline="always")
def normal(coef, x, y, z):
    """Half the gradient of r^2 + e y^2 - 2 R y: (0, -R, 0) at the apex."""
    R = coef[0]
    e = 1.0 + coef[1]
    return x, e * y - R, z


@jit(inline="always")
def intersect_flat(coef, rim, ox, oy, oz, dx, dy, dz):
    """:func:`intersect` without branches, for loops the compiler vectorises:
    (t, hit, exact).  ``hit`` says whether t is a hit; where ``exact`` is
    False (a ray parallel to a paraboloid's axis) the caller must use
    :func:`intersect` instead.  The same arithmetic as :func:`intersect`."""
    R = coef[0]
    e = 1.0 + coef[1]
    a = dx * dx + dz * dz + e * dy * dy
    b = ox * dx + oz * dz + e * oy * dy - R * dy
    c = ox * ox + oz * oz + e * oy * oy - 2.0 * R * oy
    disc = b * b - a * c
    sq = math.sqrt(max(disc, 0.0))
    q = -(b + sq) if b >= 0.0 else sq - b
    aq = a * q
    inv = 1.0 / aq
    t1 = c * a * inv
    t2 = q * q * inv
    lo = min(t1, t2)
    hi = max(t1, t2)
    ok_lo = lo >= 0.0 and e * (oy + lo * dy) <= R
    ok_hi = hi >= 0.0 and e * (oy + hi * dy) <= R
    t = lo if ok_lo else hi
    x = ox + t * dx
    z = oz + t * dz
    hit = disc >= 0.0 and (ok_lo or ok_hi) and x * x + z * z <= rim * rim
    return t, hit, aq != 0.0
