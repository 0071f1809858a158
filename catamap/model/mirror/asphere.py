"""The even asphere: the conic's sag plus a4 r^4 + a6 r^6 + ...

Keys, in file order::

    radius_mm        R, the radius of curvature at the apex
    conic_constant   k
    coefficients     [a4, a6, ...]

Coefficients: ``[R, k, m, a4, a6, ...]`` with m the number of terms.  Rays
meet it by safeguarded Newton on y - sag(r) (the dispatch's sag surfaces).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from catamap.model.mirror.base import Profile
from catamap.model.mirror.conic import conic_sag, conic_slope
from catamap.util.jit import jit
from catamap.util.validate import Spec

KIND = 1


class Asphere(Profile):
    """A conic with even polynomial terms from r^4 up."""

    KEYS = {"radius_mm": Spec("float", None, 0.0, 1e6, False, True),
            "conic_constant": Spec("float", None, -1e3, 1e3, True, True),
            "coefficients": Spec("floatlist", None, -1e3, 1e3, True, True)}
    KIND = KIND
    RIM_KEY = "mirror.coefficients"

    def pack(self, keys: dict[str, Any]) -> np.ndarray:
        """The coefficients (see the module docstring) of the validated keys."""
        self.radius_mm = float(keys["radius_mm"])
        self.conic_constant = float(keys["conic_constant"])
        self.coefficients = tuple(float(a) for a in keys["coefficients"])
        return np.array([self.radius_mm, self.conic_constant, len(self.coefficients),
                         *self.coefficients], dtype=np.float64)


@jit(inline="always")
def sag(coef, r):
    """Sag (mm) at radius r (mm)."""
    s = conic_sag(coef[0], coef[1], r)
    m = int(coef[2])
    r2 = r * r
    p = r2 * r2
    for i in range(m):
        s += coef[3 + i] * p
        p *= r2
    return s


@jit(inline="always")
def slope(coef, r):
    """d sag / d r at radius r (mm)."""
    d = conic_slope(coef[0], coef[1], r)
    m = int(coef[2])
    r2 = r * r
    p = r2 * r
    for i in range(m):
        d += (4 + 2 * i) * coef[3 + i] * p
        p *= r2
    return d
