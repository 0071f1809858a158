"""The sensor spin from what the user knows: the robot's heading on the
field, or its motion between two frames.

One frame cannot tell a spin of the sensor (alpha) from a turn of the
robot: the field-line fit puts the robot-frame points on the lines with
the pose's heading, whatever alpha is.  When the robot's true heading on
the field is known (the user set it facing a goal: ``--heading-deg``), or
its direction of travel is (it drove straight forward between two frames:
``--front-from-motion``), the difference between the fitted heading and
the true one is the robot frame's rotation, which a change of alpha undoes.
"""

from __future__ import annotations

import math

import numpy as np

from catamap.model import trace
from catamap.model.calibration import Calibration
from catamap.util.fit2d import fit_rigid_2d, wrap_deg

# the field-line fit's headings are known up to the field's symmetry (every
# built-in field looks the same turned by 180 degrees)
FIELD_SYMMETRY_RAD = math.pi
MIN_TRAVEL_MM = 300.0     # a shorter drive gives the direction to worse than a few degrees
MAX_TURN_DEG = 3.0        # "straight forward": the two headings may differ by this much


class SpinError(ValueError):
    """The user's heading or motion cannot give the spin (names why)."""


def wrap_rad(a: float, period: float = 2 * math.pi) -> float:
    """``a`` reduced to (-period / 2, period / 2]."""
    return float(-((-a + period / 2) % period - period / 2))


def azimuth_per_alpha(calib: Calibration, step_deg: float = 0.2) -> float:
    """d(robot-frame azimuth of the ground points) / d(alpha), both in
    radians, averaged over a ring of pixels half-way out on the mirror
    (about -1: spinning the sensor one way turns the mapped world the other)."""
    W, H = calib.image_size
    ang = np.linspace(0, 2 * math.pi, 48, endpoint=False)
    u0, v0 = W / 2 + 0.25 * min(W, H) * np.cos(ang), H / 2 + 0.25 * min(W, H) * np.sin(ang)
    a0 = calib.camera.ccd_rotation_deg[0]
    az = []
    for a in (a0 - step_deg, a0 + step_deg):
        c = calib.with_values({"camera.ccd_rotation_deg[0]": a}, validate=False)
        x, y, st = trace.ground_from_pixel(c, u0, v0)
        az.append(np.where(st == 0, np.arctan2(y, x), np.nan))
    d = np.angle(np.exp(1j * (az[1] - az[0])))
    slope = float(np.nanmedian(d) / math.radians(2 * step_deg))
    if not math.isfinite(slope) or abs(slope) < 0.1:
        raise SpinError("the sensor spin does not turn the map under this calibration")
    return slope


def turn_robot_frame(calib: Calibration, delta_rad: float) -> Calibration:
    """``calib`` with alpha changed so that its robot-frame points turn by
    ``delta_rad`` (counter-clockwise, about the robot's z axis)."""
    slope = azimuth_per_alpha(calib)
    a = calib.camera.ccd_rotation_deg[0] + math.degrees(delta_rad / slope)
    return calib.with_values({"camera.ccd_rotation_deg[0]": wrap_deg(a)})


def spin_from_heading(calib: Calibration, fitted_heading_rad: float, true_heading_rad: float,
                      max_turn_deg: float = 30.0,
                      period_rad: float = FIELD_SYMMETRY_RAD) -> tuple[Calibration, float]:
    """The calibration whose robot frame faces ``true_heading_rad`` at the pose
    the field fit found with heading ``fitted_heading_rad``.

    The difference is reduced modulo ``period_rad`` (the field's symmetry for
    a heading given on the field; 2 pi for a direction of travel).  Returns
    (calibration, turn in degrees).  Raises SpinError when the turn is
    larger than ``max_turn_deg`` (the heading given is not the robot's).
    """
    delta = wrap_rad(fitted_heading_rad - true_heading_rad, period_rad)
    if abs(math.degrees(delta)) > max_turn_deg:
        raise SpinError(f"the robot's fitted heading is {math.degrees(delta):+.1f} deg from the one given "
                        f"(more than {max_turn_deg:g}): is it the robot's heading on the field, and its front?")
    return turn_robot_frame(calib, delta), math.degrees(delta)


def heading_from_motion(pose1: tuple, pose2: tuple, sigma1: tuple | None = None,
                        sigma2: tuple | None = None, symmetric: bool = True) -> tuple[float, float]:
    """The direction of travel (rad, field frame) from pose 1 to pose 2
    (x_mm, y_mm, heading_rad each) of a robot that drove straight forward,
    and its uncertainty (deg) from the poses' position sigmas (mm).

    Each frame's pose is fitted up to the field's symmetry: with
    ``symmetric``, pose 2 is replaced by its half-turn twin when that one
    faces the way pose 1 does.  Raises SpinError when the robot moved less
    than MIN_TRAVEL_MM or turned more than MAX_TURN_DEG."""
    if symmetric and abs(wrap_rad(pose2[2] - pose1[2])) > math.pi / 2:
        pose2 = (-pose2[0], -pose2[1], wrap_rad(pose2[2] + math.pi))
    dx, dy = pose2[0] - pose1[0], pose2[1] - pose1[1]
    dist = math.hypot(dx, dy)
    if not dist >= MIN_TRAVEL_MM:
        raise SpinError(f"the robot moved only {dist:.0f} mm between the frames (at least "
                        f"{MIN_TRAVEL_MM:.0f} mm are needed to give its front)")
    turn = math.degrees(wrap_rad(pose2[2] - pose1[2]))
    if abs(turn) > MAX_TURN_DEG:
        raise SpinError(f"the robot turned {turn:+.1f} deg between the frames: drive it straight forward")
    s2 = sum(s * s for s in (sigma1 or (0.0, 0.0))[:2]) + sum(s * s for s in (sigma2 or (0.0, 0.0))[:2])
    sigma_deg = math.degrees(math.sqrt(0.5 * s2) / dist)
    return math.atan2(dy, dx), sigma_deg


def pose_in_frame(calib: Calibration, fit_calib: Calibration, pose: tuple) -> tuple[float, float, float]:
    """The robot's field pose (x_mm, y_mm, heading_rad) in ``calib``'s robot
    frame, from ``pose`` in ``fit_calib``'s (the field fit's): the two
    differ by the spin and the centre read after the fit, a rigid motion on
    the ground, found here from the same pixels traced through both."""
    W, H = calib.image_size
    ang = np.linspace(0, 2 * math.pi, 48, endpoint=False)
    u = W / 2 + 0.25 * min(W, H) * np.cos(ang)
    v = H / 2 + 0.25 * min(W, H) * np.sin(ang)
    xn, yn, sn = trace.ground_from_pixel(calib, u, v)
    xf, yf, sf = trace.ground_from_pixel(fit_calib, u, v)
    ok = (sn == 0) & (sf == 0)
    if ok.sum() < 3:
        return tuple(float(p) for p in pose)
    theta, t = fit_rigid_2d(np.c_[xn[ok], yn[ok]], np.c_[xf[ok], yf[ok]])   # p_fit = R p_new + t
    h = float(pose[2])
    ch, sh = math.cos(h), math.sin(h)
    return (float(pose[0] + ch * t[0] - sh * t[1]), float(pose[1] + sh * t[0] + ch * t[1]),
            wrap_rad(h + theta))
