"""The sensor: pixels to points on the (misaligned) CCD plane.

A pixel (u, v) lies on the aligned sensor at
``q = (dx -/+ Xu su, 0, dz + Xv sv)`` with ``Xu = u - (W-1)/2`` and
``Xv = v - (H-1)/2`` (minus: the image of a mirror is reversed; plus when the
camera delivers flipped frames), then ``Pp = (0, -htf, 0) + R_ccd q`` with
``R_ccd = Rz(gamma) Rx(beta) Ry(alpha)`` about fixed axes through the sensor
centre.  Camera frame, mm.
"""

from __future__ import annotations

import math

import numpy as np

from catamap.model import layout as L
from catamap.util.jit import jit


def rot_x(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about the x axis, (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about the y axis, (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about the z axis, (3, 3)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ccd_rotation(alpha_rad: float, beta_rad: float, gamma_rad: float) -> np.ndarray:
    """R_ccd = Rz(gamma) Rx(beta) Ry(alpha), a (3, 3) matrix (angles in radians)."""
    return rot_z(gamma_rad) @ rot_x(beta_rad) @ rot_y(alpha_rad)


@jit(inline="always")
def sensor_point(u, v, P):
    """Pp, the camera-frame point (mm) of pixel (u, v) on the misaligned CCD."""
    qx = P[L.DX] + P[L.SIGN] * (u - 0.5 * (P[L.W] - 1.0)) * P[L.SU]
    qz = P[L.DZ] + (v - 0.5 * (P[L.H] - 1.0)) * P[L.SV]
    # R_ccd @ (qx, 0, qz) + (0, -htf, 0)
    px = P[L.RCCD + 0] * qx + P[L.RCCD + 2] * qz
    py = P[L.RCCD + 3] * qx + P[L.RCCD + 5] * qz - P[L.HTF]
    pz = P[L.RCCD + 6] * qx + P[L.RCCD + 8] * qz
    return px, py, pz
