"""The lens: radial correction of the back-propagated ray's angle, exact and
by the fitted polynomial the trace's fast path evaluates.

theta_out = theta + C(theta),  C(theta) = k0 + k1 theta + k2 theta^2 + k3 theta^3

theta is the angle (radians) of the ray leaving the pinhole from the lens
axis (+Y), on the sensor side of the correction; theta_out the angle of the
ray that actually leaves the lens towards the world.  The azimuth is kept.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from catamap.model import layout as L
from catamap.model.sensor import sensor_point
from catamap.util.cache import LRUCache
from catamap.util.jit import jit


@jit(inline="always")
def theta_out_from_in(theta, k0, k1, k2, k3):
    """theta + C(theta), radians."""
    return theta + k0 + theta * (k1 + theta * (k2 + theta * k3))


@jit
def theta_in_from_out(theta_out, k0, k1, k2, k3):
    """Invert the correction by Newton's method (monotonic for any real lens)."""
    t = theta_out - k0
    for _ in range(30):
        g = t + k0 + t * (k1 + t * (k2 + t * k3)) - theta_out
        gp = 1.0 + k1 + t * (2.0 * k2 + 3.0 * k3 * t)
        step = g / gp
        t -= step
        if abs(step) < 1e-15:
            break
    return t


@jit(inline="always")
def bend(dx, dy, dz, k0, k1, k2, k3):
    """Apply the correction to a unit direction (sensor side -> world side)."""
    h = math.sqrt(dx * dx + dz * dz)
    theta = math.atan2(h, dy)
    t2 = theta_out_from_in(theta, k0, k1, k2, k3)
    if h > 0.0:
        s = math.sin(t2) / h
        return dx * s, math.cos(t2), dz * s
    # on the axis: a k0 cone has no azimuth; keep the axis ray
    return 0.0, 1.0, 0.0


@jit(inline="always")
def unbend(dx, dy, dz, k0, k1, k2, k3):
    """Invert :func:`bend` for a unit world-side direction."""
    h = math.sqrt(dx * dx + dz * dz)
    theta_out = math.atan2(h, dy)
    t = theta_in_from_out(theta_out, k0, k1, k2, k3)
    if h > 0.0:
        s = math.sin(t) / h
        return dx * s, math.cos(t), dz * s
    return 0.0, 1.0, 0.0


def correction_rad(theta_rad: Any, radial_correction: Any) -> np.ndarray:
    """C(theta) (radians) for an array of angles ``theta_rad`` (radians), any
    shape; ``radial_correction`` is [k0, k1, k2, k3]."""
    k0, k1, k2, k3 = radial_correction
    th = np.asarray(theta_rad, dtype=np.float64)
    return k0 + th * (k1 + th * (k2 + th * k3))


def lens_poly(camera: Any, lens: Any) -> np.ndarray:
    """The lens correction as two polynomials in h = sin(theta), fitted once
    per calibration: sin(theta')/sin(theta) and cos(theta').

    They replace atan2, sin and cos per pixel (the trace's costliest steps)
    by two Horner evaluations; the fit is checked to 1e-10 rad and
    :func:`lens_ray` falls back to the exact formula outside its range or
    when it does not hold.

    Parameters
    ----------
    camera, lens : the calibration's ``camera`` and ``lens`` sections.

    Returns
    -------
    (3 + 2 LP_N,) ndarray
        ``[flag, w_max, n, sc[n], cs[n]]``; all zero when the fit is not used.
    """
    out = np.zeros(3 + 2 * L.LP_N)
    k = np.array(lens.radial_correction)
    if k[0] != 0.0:  # a cone at theta = 0: sin(theta')/sin(theta) is unbounded
        return out
    W, H = camera.image_size_px
    su, sv = camera.pixel_pitch_mm
    # the frame and a wide margin around it (projections search off-frame)
    us = np.array([-0.3 * W, 1.3 * W])
    vs = np.array([-0.3 * H, 1.3 * H])
    qx = np.abs(us - (W - 1) / 2).max() * su + abs(camera.ccd_offset_mm[0])
    qz = np.abs(vs - (H - 1) / 2).max() * sv + abs(camera.ccd_offset_mm[1])
    tilt = np.radians(np.abs(camera.ccd_rotation_deg[1:]).max())
    rho = math.hypot(qx, qz)
    theta_max = math.atan2(rho, camera.focal_mm) + tilt + 0.02
    if theta_max > 1.3:
        return out
    w_max = math.sin(theta_max)
    theta = np.linspace(0.0, theta_max, 400)
    w = np.sin(theta)
    t2 = theta + k[0] + theta * (k[1] + theta * (k[2] + theta * k[3]))
    sc = np.where(theta > 0, np.sin(t2) / np.where(theta > 0, np.sin(theta), 1.0), 1.0 + k[1])
    cs = np.cos(t2)
    x = w / w_max
    n = L.LP_N
    csc = _power_fit(x, sc, n)
    ccs = _power_fit(x, cs, n)
    err = max(np.abs(np.polynomial.polynomial.polyval(x, csc) - sc).max(),
              np.abs(np.polynomial.polynomial.polyval(x, ccs) - cs).max())
    if not err < 1e-10:
        return out
    out[0], out[1], out[2] = 1.0, w_max, n
    out[3:3 + n] = csc
    out[3 + n:3 + 2 * n] = ccs
    return out


def _power_fit(x: np.ndarray, y: np.ndarray, n: int) -> np.ndarray:
    """Power-series coefficients of a least-squares Chebyshev fit of n terms on [0, 1]."""
    fit = np.polynomial.chebyshev.Chebyshev.fit(x, y, n - 1, domain=[0, 1])
    return fit.convert(kind=np.polynomial.Polynomial).coef


# The polynomial depends on the camera and lens sections only: a slider on
# the mirror or the ground must not refit it.
_LENS_POLY = LRUCache(256)


def lens_poly_cached(camera: Any, lens: Any) -> np.ndarray:
    """:func:`lens_poly`, cached on the (hashable, frozen) camera and lens sections."""
    return _LENS_POLY.get_or((camera, lens), lambda: lens_poly(camera, lens))


@jit(inline="always")
def lens_ray(u, v, P):
    """World-side unit direction of the ray leaving the pinhole for (u, v)."""
    px, py, pz = sensor_point(u, v, P)
    r2 = px * px + py * py + pz * pz
    inv = -1.0 / math.sqrt(r2)
    if P[L.LP] != 0.0:
        w = math.sqrt((px * px + pz * pz) / r2)
        if w <= P[L.LP + 1]:
            x = w / P[L.LP + 1]
            n = L.LP_N
            sc = P[L.LP + 2 + n]
            cs = P[L.LP + 2 + 2 * n]
            for i in range(n - 2, -1, -1):
                sc = sc * x + P[L.LP + 3 + i]
                cs = cs * x + P[L.LP + 3 + n + i]
            f = sc * inv
            return px * f, cs, pz * f
    return bend(px * inv, py * inv, pz * inv, P[L.K], P[L.K + 1], P[L.K + 2], P[L.K + 3])


@jit(inline="always")
def lens_ray_flat(u, v, P):
    """:func:`lens_ray` by the polynomial alone, without branches, for loops
    the compiler vectorises: (dx, dy, dz, exact).  Where ``exact`` is False
    (no polynomial, or outside its range) the caller must use
    :func:`lens_ray` instead.  The same arithmetic as its polynomial path."""
    px, py, pz = sensor_point(u, v, P)
    r2 = px * px + py * py + pz * pz
    inv = -1.0 / math.sqrt(r2)
    w = math.sqrt((px * px + pz * pz) / r2)
    x = w / P[L.LP + 1]
    n = L.LP_N
    sc = P[L.LP + 2 + n]
    cs = P[L.LP + 2 + 2 * n]
    for i in range(n - 2, -1, -1):
        sc = sc * x + P[L.LP + 3 + i]
        cs = cs * x + P[L.LP + 3 + n + i]
    f = sc * inv
    return px * f, cs, pz * f, P[L.LP] != 0.0 and w <= P[L.LP + 1]
