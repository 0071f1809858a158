"""The ground plane and the robot frame (REP-103: x forward, y left, z up).

The ground passes through G0, the point on the mirror axis
``ground.mirror_height_mm`` below the apex, with the unit normal n (the
mirror axis tilted by ``ground.tilt_deg``).  The robot frame's x axis is the
camera's +Z projected onto the ground, its origin the axis foot moved by
``robot.center_offset_mm``.  Camera frame, mm.
"""

from __future__ import annotations

import math

import numpy as np

from catamap.model import layout as L
from catamap.model.calibration import Calibration
from catamap.util.jit import jit


def robot_frame(calib: Calibration) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The robot frame and the ground plane of a calibration.

    Returns
    -------
    R : (3, 3) ndarray
        Rows: the robot's x, y and z axes in the camera frame.
    O : (3,) ndarray
        The robot origin (mm, camera frame); p_robot = R (p_cam - O).
    G0 : (3,) ndarray
        The ground point on the mirror axis (mm).
    n : (3,) ndarray
        The ground's unit normal, pointing up.
    """
    mir, gnd, rob = calib.mirror, calib.ground, calib.robot
    mcx, mcz = mir.axis_offset_mm
    g0 = (float(mcx), float(mir.apex_height_mm - gnd.mirror_height_mm), float(mcz))
    tx, tz = (math.radians(t) for t in gnd.tilt_deg)
    # n = Rz(tz) Rx(tx) (0, 1, 0), written out: fitting loops build a frame per evaluation
    n = (-math.sin(tz) * math.cos(tx), math.cos(tz) * math.cos(tx), math.sin(tx))
    # ex: the camera's +Z projected onto the ground, ey = n x ex
    ex = (-n[2] * n[0], -n[2] * n[1], 1.0 - n[2] * n[2])
    norm = math.sqrt(ex[0] * ex[0] + ex[1] * ex[1] + ex[2] * ex[2])
    ex = (ex[0] / norm, ex[1] / norm, ex[2] / norm)
    ey = (n[1] * ex[2] - n[2] * ex[1], n[2] * ex[0] - n[0] * ex[2], n[0] * ex[1] - n[1] * ex[0])
    ox, oy = rob.center_offset_mm
    O = np.array([g0[i] + ox * ex[i] + oy * ey[i] for i in range(3)])  # noqa: E741
    R = np.array([ex, ey, n])
    return R, O, np.array(g0), np.array(n)


@jit(inline="always")
def ground_point(hx, hy, hz, rx, ry, rz, P):
    """Where the ray h + s r meets the ground: (hit, x_mm, y_mm) in the robot
    frame; hit is False (and x, y NaN) when the ray does not descend to it."""
    nx, ny, nz = P[L.GN], P[L.GN + 1], P[L.GN + 2]
    den = rx * nx + ry * ny + rz * nz
    if den >= 0.0:
        return False, np.nan, np.nan
    s = ((P[L.G0] - hx) * nx + (P[L.G0 + 1] - hy) * ny + (P[L.G0 + 2] - hz) * nz) / den
    qx = hx + s * rx - P[L.O]
    qy = hy + s * ry - P[L.O + 1]
    qz = hz + s * rz - P[L.O + 2]
    x = qx * P[L.EX] + qy * P[L.EX + 1] + qz * P[L.EX + 2]
    y = qx * P[L.EY] + qy * P[L.EY + 1] + qz * P[L.EY + 2]
    return True, x, y


@jit(inline="always")
def ground_point_flat(hx, hy, hz, rx, ry, rz, P):
    """:func:`ground_point` without branches, for loops the compiler
    vectorises: (hit, x_mm, y_mm), x and y meaningless where hit is False."""
    nx, ny, nz = P[L.GN], P[L.GN + 1], P[L.GN + 2]
    den = rx * nx + ry * ny + rz * nz
    s = ((P[L.G0] - hx) * nx + (P[L.G0 + 1] - hy) * ny + (P[L.G0 + 2] - hz) * nz) / den
    qx = hx + s * rx - P[L.O]
    qy = hy + s * ry - P[L.O + 1]
    qz = hz + s * rz - P[L.O + 2]
    x = qx * P[L.EX] + qy * P[L.EX + 1] + qz * P[L.EX + 2]
    y = qx * P[L.EY] + qy * P[L.EY + 1] + qz * P[L.EY + 2]
    return den < 0.0, x, y
