"""Mirror surface profiles: surfaces of revolution y = sag(r) about the axis.

Every profile is one small unit with the same interface:

* ``KEYS``: its keys in the calibration file's ``mirror`` section, in order;
* ``sag(r)``, ``slope(r)``: numpy arrays in, arrays out (mm, mm/mm);
* ``kernel()``: ``(kind, coef)``, the integer kind and float64 coefficient
  array that the compiled trace uses (closed-form intersection for conics,
  safeguarded Newton on ``y - sag(r)`` for the others).

Local mirror frame: origin at the apex, +y along the axis away from the
camera, r the distance from the axis.  The physical sheet is the one through
the apex.

Profiles and their parameters, in file order::

    hyperbolic  A_mm2, B_mm2            y^2/A - r^2/B = 1 (its own frame)
    conic       radius_mm, conic_constant
                sag = c r^2 / (1 + sqrt(1 - (1+k) c^2 r^2)), c = 1/radius
                k = 0 sphere, -1 < k < 0 or k > 0 ellipsoid, -1 paraboloid,
                k < -1 hyperboloid
    asphere     radius_mm, conic_constant, coefficients
                conic sag + a4 r^4 + a6 r^6 + ...  (coefficients [a4, a6, ...])
    tabulated   table_mm                [[r, sag], ...] from the drawing,
                r from 0, a C2 cubic spline with zero slope at the apex
"""

from __future__ import annotations

import math

import numpy as np

from catamap.util.jit import jit

KIND_CONIC = 0
KIND_ASPHERE = 1
KIND_TABLE = 2


class Profile:
    KEYS: dict[str, tuple] = {}
    kind = KIND_CONIC

    def __init__(self, source: str, rim_radius_mm: float):
        self.source = source
        self.rim_radius_mm = float(rim_radius_mm)
        self.coef = np.zeros(2)

    def kernel(self) -> tuple[int, np.ndarray]:
        return self.kind, self.coef

    def sag(self, r):
        """Surface height above the apex (mm) at radius r (mm), any shape."""
        r = np.asarray(r, dtype=np.float64)
        return _sag_array(self.kind, self.coef, r.ravel()).reshape(r.shape)

    def slope(self, r):
        """d sag / d r at radius r."""
        r = np.asarray(r, dtype=np.float64)
        return _slope_array(self.kind, self.coef, r.ravel()).reshape(r.shape)

    @property
    def depth_mm(self) -> float:
        """Sag at the rim: the mirror's depth."""
        return float(self.sag(self.rim_radius_mm))

    def _check_rim(self, key: str):
        from catamap.model.calibration import CalibrationError

        rr = np.linspace(0.0, self.rim_radius_mm, 257)
        s, d = self.sag(rr), self.slope(rr)
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(d))):
            raise CalibrationError(self.source, key,
                                   f"the surface does not reach the rim radius {self.rim_radius_mm} mm")
        if np.any(d < -1e-12):
            raise CalibrationError(self.source, key,
                                   "expected a convex mirror whose sag grows from the apex to the rim")


class Conic(Profile):
    KEYS = {"radius_mm": ("float", None, 0.0, 1e6, False, True),
            "conic_constant": ("float", None, -1e3, 1e3, True, True)}
    kind = KIND_CONIC

    def __init__(self, keys: dict, source: str, rim_radius_mm: float):
        super().__init__(source, rim_radius_mm)
        self.radius_mm = float(keys["radius_mm"])
        self.conic_constant = float(keys["conic_constant"])
        self.coef = np.array([self.radius_mm, self.conic_constant])
        self._check_rim("mirror.radius_mm")


class Hyperbolic(Conic):
    """y^2/A - r^2/B = 1: a conic with radius B/sqrt(A), constant -(1 + B/A)."""

    KEYS = {"A_mm2": ("float", None, 0.0, 1e8, False, True),
            "B_mm2": ("float", None, 0.0, 1e8, False, True)}

    def __init__(self, keys: dict, source: str, rim_radius_mm: float):
        A, B = float(keys["A_mm2"]), float(keys["B_mm2"])
        self.A_mm2, self.B_mm2 = A, B
        super().__init__({"radius_mm": B / math.sqrt(A), "conic_constant": -(1.0 + B / A)},
                         source, rim_radius_mm)

    @property
    def a_mm(self) -> float:
        return math.sqrt(self.A_mm2)

    @property
    def c_mm(self) -> float:
        """Centre-to-focus distance sqrt(A + B)."""
        return math.sqrt(self.A_mm2 + self.B_mm2)


class Asphere(Profile):
    KEYS = {"radius_mm": ("float", None, 0.0, 1e6, False, True),
            "conic_constant": ("float", None, -1e3, 1e3, True, True),
            "coefficients": ("floatlist", None, -1e3, 1e3, True, True)}
    kind = KIND_ASPHERE

    def __init__(self, keys: dict, source: str, rim_radius_mm: float):
        super().__init__(source, rim_radius_mm)
        self.radius_mm = float(keys["radius_mm"])
        self.conic_constant = float(keys["conic_constant"])
        self.coefficients = tuple(float(a) for a in keys["coefficients"])
        self.coef = np.array([self.radius_mm, self.conic_constant, len(self.coefficients),
                              *self.coefficients], dtype=np.float64)
        self._check_rim("mirror.coefficients")


class Tabulated(Profile):
    KEYS = {"table_mm": ("table", None, None, None, True, True)}
    kind = KIND_TABLE

    def __init__(self, keys: dict, source: str, rim_radius_mm: float):
        from scipy.interpolate import CubicSpline

        from catamap.model.calibration import CalibrationError

        super().__init__(source, rim_radius_mm)
        t = np.asarray(keys["table_mm"], dtype=np.float64)
        key = "mirror.table_mm"
        if t.ndim != 2 or t.shape[1] != 2 or t.shape[0] < 4:
            raise CalibrationError(source, key, "expected at least 4 rows of [r, sag]")
        r, s = t[:, 0], t[:, 1]
        if r[0] != 0.0 or s[0] != 0.0:
            raise CalibrationError(source, key, "expected the first row to be the apex [0, 0]")
        if np.any(np.diff(r) <= 0):
            raise CalibrationError(source, key, "expected strictly increasing radii")
        if r[-1] < rim_radius_mm:
            raise CalibrationError(source, key,
                                   f"the table ends at r = {r[-1]} mm, before the rim radius {rim_radius_mm} mm")
        self.table_mm = t
        sp = CubicSpline(r, s, bc_type=((1, 0.0), "not-a-knot"))
        n = len(r)
        # Layout: n, knots[n], then the 4 x (n-1) polynomial coefficients
        # (highest power first, as scipy stores them) on each interval.
        self.coef = np.concatenate([[n], r, sp.c.ravel()]).astype(np.float64)
        self._check_rim(key)


PROFILES: dict[str, type[Profile]] = {
    "hyperbolic": Hyperbolic,
    "conic": Conic,
    "asphere": Asphere,
    "tabulated": Tabulated,
}


def profile_from_keys(name: str, keys: dict, source: str, rim_radius_mm: float) -> Profile:
    return PROFILES[name](keys, source, rim_radius_mm)


def check_shape_value(source: str, key: str, value, spec: tuple):
    """Validate one profile key (numbers, a list of numbers, or a table)."""
    from catamap.model.calibration import CalibrationError, check_value

    kind = spec[0]
    if kind == "floatlist":
        if not isinstance(value, (list, tuple)):
            raise CalibrationError(source, key, f"expected a list of numbers, got {value!r}")
        return tuple(check_value(source, f"{key}[{i}]", v, ("float",) + spec[1:]) for i, v in enumerate(value))
    if kind == "table":
        if not isinstance(value, (list, tuple)) or not all(isinstance(row, (list, tuple)) and len(row) == 2 for row in value):
            raise CalibrationError(source, key, "expected a list of [r_mm, sag_mm] pairs")
        return tuple(tuple(check_value(source, f"{key}[{i}]", v, ("float", None, -1e6, 1e6, True, True)) for v in row)
                     for i, row in enumerate(value))
    return check_value(source, key, value, spec)


# ---------------------------------------------------------------------------
# Compiled scalar kernels (shared by the trace, the renderer and the fits)
# ---------------------------------------------------------------------------

@jit(inline="always")
def _conic_sag(R, k, r):
    c = 1.0 / R
    q = 1.0 - (1.0 + k) * c * c * r * r
    if q < 0.0:
        return np.nan
    return c * r * r / (1.0 + math.sqrt(q))


@jit(inline="always")
def _conic_slope(R, k, r):
    c = 1.0 / R
    q = 1.0 - (1.0 + k) * c * c * r * r
    if q <= 0.0:
        return np.nan
    return c * r / math.sqrt(q)


@jit
def _table_locate(coef, r):
    n = int(coef[0])
    lo = 0
    hi = n - 2
    # binary search on knots coef[1:1+n]
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if coef[1 + mid] <= r:
            lo = mid
        else:
            hi = mid - 1
    return lo


@jit
def sag_scalar(kind, coef, r):
    if kind == KIND_CONIC:
        return _conic_sag(coef[0], coef[1], r)
    if kind == KIND_ASPHERE:
        s = _conic_sag(coef[0], coef[1], r)
        m = int(coef[2])
        r2 = r * r
        p = r2 * r2
        for i in range(m):
            s += coef[3 + i] * p
            p *= r2
        return s
    n = int(coef[0])
    i = _table_locate(coef, r)
    dx = r - coef[1 + i]
    base = 1 + n
    m = n - 1
    c3 = coef[base + i]
    c2 = coef[base + m + i]
    c1 = coef[base + 2 * m + i]
    c0 = coef[base + 3 * m + i]
    return ((c3 * dx + c2) * dx + c1) * dx + c0


@jit
def slope_scalar(kind, coef, r):
    if kind == KIND_CONIC:
        return _conic_slope(coef[0], coef[1], r)
    if kind == KIND_ASPHERE:
        d = _conic_slope(coef[0], coef[1], r)
        m = int(coef[2])
        r2 = r * r
        p = r2 * r
        for i in range(m):
            d += (4 + 2 * i) * coef[3 + i] * p
            p *= r2
        return d
    n = int(coef[0])
    i = _table_locate(coef, r)
    dx = r - coef[1 + i]
    base = 1 + n
    m = n - 1
    c3 = coef[base + i]
    c2 = coef[base + m + i]
    c1 = coef[base + 2 * m + i]
    return (3.0 * c3 * dx + 2.0 * c2) * dx + c1


@jit
def _sag_array(kind, coef, r):
    out = np.empty_like(r)
    for i in range(r.size):
        out[i] = sag_scalar(kind, coef, r[i])
    return out


@jit
def _slope_array(kind, coef, r):
    out = np.empty_like(r)
    for i in range(r.size):
        out[i] = slope_scalar(kind, coef, r[i])
    return out


@jit(inline="always")
def _intersect_conic(R, k, rim, ox, oy, oz, dx, dy, dz):
    """First root t >= 0 of r^2 + (1+k) y^2 - 2 R y = 0 along o + t d on the
    sheet through the apex ((1+k) y <= R), or -1 when it misses or meets the
    surface beyond the rim.  Straight-line code with one division shared by
    the two roots (the trace's hottest step)."""
    e = 1.0 + k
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
    x = ox + t * dx
    z = oz + t * dz
    if x * x + z * z > rim * rim:
        return -1.0
    return t


@jit(inline="always")
def intersect_local(kind, coef, rim, ox, oy, oz, dx, dy, dz):
    """First intersection t >= 0 of the ray o + t d with the physical sheet,
    in the local mirror frame.  Returns t, or -1.0 when the ray misses the
    surface or meets it beyond the rim.  d need not be unit length."""
    if kind == KIND_CONIC:
        return _intersect_conic(coef[0], coef[1], rim, ox, oy, oz, dx, dy, dz)
    return _intersect_sag(kind, coef, rim, ox, oy, oz, dx, dy, dz)


@jit
def _intersect_sag(kind, coef, rim, ox, oy, oz, dx, dy, dz):
    """Sag surfaces (asphere, table): safeguarded Newton on y - sag(r)."""
    # Sag surfaces: f(t) = y(t) - sag(r(t)) on [0, t_top], where t_top is
    # where the ray climbs past the highest point of the surface inside the
    # rim; safeguarded Newton (bisection whenever a step leaves the bracket).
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
    x = ox + t * dx
    z = oz + t * dz
    if x * x + z * z > rim * rim:
        return -1.0
    return t


@jit(inline="always")
def normal_local(kind, coef, x, y, z):
    """Unnormalised surface normal at a surface point (local frame), pointing
    towards the camera side (-y)."""
    if kind == KIND_CONIC:
        R = coef[0]
        e = 1.0 + coef[1]
        # half the gradient of r^2 + e y^2 - 2 R y: (0, -R, 0) at the apex
        return x, e * y - R, z
    rr = math.sqrt(x * x + z * z)
    s = slope_scalar(kind, coef, rr)
    if rr > 0.0:
        return s * x / rr, -1.0, s * z / rr
    return 0.0, -1.0, 0.0
