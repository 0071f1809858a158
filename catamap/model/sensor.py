"""The sensor: pixels to points on the (misaligned) CCD plane and back.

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


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ccd_rotation(alpha_rad: float, beta_rad: float, gamma_rad: float) -> np.ndarray:
    """R_ccd = Rz(gamma) Rx(beta) Ry(alpha), a 3 x 3 matrix."""
    return rot_z(gamma_rad) @ rot_x(beta_rad) @ rot_y(alpha_rad)
