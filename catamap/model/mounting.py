"""The camera and mirror turned together about the mirror axis, relative to
the robot: what checkerboards cannot see.

Boards seen through the mirror fix the optics only up to a turn of the
whole camera-and-mirror assembly about the camera's +Y axis (every board
turned with it gives the same image).  The robot's front fixes the turn:
MODEL.md's camera frame has +Z towards it.  Turning the assembly by phi
turns the sensor (R_ccd -> Ry(phi) R_ccd, written back as alpha, beta,
gamma) and the mirror axis's offset; the lens's axis is +Y, the CCD offset
is in the sensor's own frame, and the ground and robot frame belong to the
robot, so they stay.
"""

from __future__ import annotations

import math

import numpy as np

from catamap.model.calibration import Calibration
from catamap.model.sensor import ccd_rotation, rot_y


def ccd_angles(R: np.ndarray) -> tuple[float, float, float]:
    """(alpha, beta, gamma) in radians of R = Rz(gamma) Rx(beta) Ry(alpha)."""
    beta = math.asin(float(np.clip(R[2, 1], -1.0, 1.0)))
    alpha = math.atan2(-R[2, 0], R[2, 2])
    gamma = math.atan2(-R[0, 1], R[1, 1])
    return alpha, beta, gamma


def turned_about_axis(calib: Calibration, phi_deg: float) -> Calibration:
    """``calib`` with its camera and mirror turned by ``phi_deg`` degrees
    (right-handed) about the camera's +Y axis, relative to the robot.

    A camera-frame point X seen by ``calib`` is seen at the same pixel by
    the result at Ry(phi) X.
    """
    Ry = rot_y(math.radians(phi_deg))
    R = Ry @ ccd_rotation(*np.radians(calib.camera.ccd_rotation_deg))
    mcx, mcz = calib.mirror.axis_offset_mm
    m = Ry @ np.array([mcx, 0.0, mcz])
    return calib.with_values({"camera.ccd_rotation_deg": [math.degrees(a) for a in ccd_angles(R)],
                              "mirror.axis_offset_mm": [float(m[0]), float(m[2])]})
