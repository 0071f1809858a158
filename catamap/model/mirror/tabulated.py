"""The tabulated profile: a sag table from the drawing, as a C2 cubic spline
with zero slope at the apex.

Keys, in file order::

    table_mm   [[r, sag], ...], r from 0 (the apex row [0, 0]) past the rim

Coefficients: ``[n, knots[n], c[4 x (n-1)]]``, the spline's polynomial
coefficients on each interval, highest power first as scipy stores them.
Rays meet it by safeguarded Newton on y - sag(r).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from catamap.model.errors import CalibrationError
from catamap.model.mirror.base import Profile
from catamap.util.jit import jit
from catamap.util.validate import Spec

KIND = 2


class Tabulated(Profile):
    """A sag table interpolated by a cubic spline."""

    KEYS = {"table_mm": Spec("table", None, None, None, True, True)}
    KIND = KIND
    RIM_KEY = "mirror.table_mm"

    def pack(self, keys: dict[str, Any]) -> np.ndarray:
        """The coefficients (see the module docstring) of the validated keys."""
        t = np.asarray(keys["table_mm"], dtype=np.float64)
        source, key, rim = self.source, self.RIM_KEY, self.rim_radius_mm
        if t.ndim != 2 or t.shape[1] != 2 or t.shape[0] < 4:
            raise CalibrationError(source, key, "expected at least 4 rows of [r, sag]")
        r, s = t[:, 0], t[:, 1]
        if r[0] != 0.0 or s[0] != 0.0:
            raise CalibrationError(source, key, "expected the first row to be the apex [0, 0]")
        if np.any(np.diff(r) <= 0):
            raise CalibrationError(source, key, "expected strictly increasing radii")
        if r[-1] < rim:
            raise CalibrationError(source, key, f"the table ends at r = {r[-1]} mm, before the rim radius {rim} mm")
        self.table_mm = t
        from scipy.interpolate import CubicSpline  # deferred: start-up time, only tabulated mirrors need it

        sp = CubicSpline(r, s, bc_type=((1, 0.0), "not-a-knot"))
        return np.concatenate([[len(r)], r, sp.c.ravel()]).astype(np.float64)


@jit
def _locate(coef, r):
    """The interval of the knots coef[1:1+n] that holds r (binary search)."""
    n = int(coef[0])
    lo = 0
    hi = n - 2
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if coef[1 + mid] <= r:
            lo = mid
        else:
            hi = mid - 1
    return lo


@jit(inline="always")
def _piece(coef, r):
    """(dx, c3, c2, c1, c0): r's offset into its interval and that interval's cubic."""
    n = int(coef[0])
    i = _locate(coef, r)
    base = 1 + n
    m = n - 1
    return (r - coef[1 + i], coef[base + i], coef[base + m + i], coef[base + 2 * m + i],
            coef[base + 3 * m + i])


@jit(inline="always")
def sag(coef, r):
    """Sag (mm) at radius r (mm)."""
    dx, c3, c2, c1, c0 = _piece(coef, r)
    return ((c3 * dx + c2) * dx + c1) * dx + c0


@jit(inline="always")
def slope(coef, r):
    """d sag / d r at radius r (mm)."""
    dx, c3, c2, c1, _c0 = _piece(coef, r)
    return (3.0 * c3 * dx + 2.0 * c2) * dx + c1
