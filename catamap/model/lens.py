"""The lens: radial correction of the back-propagated ray's angle.

theta_out = theta + C(theta),  C(theta) = k0 + k1 theta + k2 theta^2 + k3 theta^3

theta is the angle (radians) of the ray leaving the pinhole from the lens
axis (+Y), on the sensor side of the correction; theta_out the angle of the
ray that actually leaves the lens towards the world.  The azimuth is kept.
"""

from __future__ import annotations

import math

import numpy as np

from catamap.util.jit import jit


@jit(inline="always")
def theta_out_from_in(theta, k0, k1, k2, k3):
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


def correction_rad(theta_rad, radial_correction):
    """C(theta) for an array of angles (radians)."""
    k0, k1, k2, k3 = radial_correction
    th = np.asarray(theta_rad, dtype=np.float64)
    return k0 + th * (k1 + th * (k2 + th * k3))
