"""The body outline on the plane of the robot's top: the robot centre, the
front feature and, from it, the sensor spin alpha.

The body outline's pixels are traced to the mirror and their reflected rays
cut with the plane of the robot's top (``top_below_pinhole_mm`` below the
pinhole, :func:`plane_from_pixel`); a circle through those points, leaving
out the front feature's sector, has its centre at the robot centre, whose
robot-frame coordinates under the current calibration are the correction to
the robot centre offset (:func:`body_on_plane`).  The sensor spin alpha
that puts the front feature on the robot's +x axis is found by a secant
search (:func:`alpha_from_body`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from catamap.calibrate.rim_lens import fast_geometry
from catamap.detect.features import Features
from catamap.detect.polar import half_crossings
from catamap.model import trace
from catamap.model.calibration import Calibration
from catamap.model.geometry import CalibrationLike
from catamap.util.fit2d import fit_circle_robust, fit_line, image_angle_deg

TOP_BELOW_PINHOLE_MM = 250.0  # robot top below the pinhole (the renderer's default scene)


def plane_from_pixel(calib: CalibrationLike, u: ArrayLike, v: ArrayLike,
                     top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame (x, y) (mm, the shape of ``u`` and ``v``) where the
    reflected rays of pixels (u, v) cut the horizontal plane of the robot's
    top (``top_below_pinhole_mm`` below the pinhole), by
    trace.mirror_rays_from_pixel.  NaN where the ray misses."""
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    st, hit, d = trace.mirror_rays_from_pixel(calib, u, v)
    R, O = trace.robot_from_camera(calib)
    P = (hit - O) @ R.T
    D = d @ R.T
    z_top = float((R @ (-O))[2]) - top_below_pinhole_mm
    with np.errstate(all="ignore"):
        t = (z_top - P[..., 2]) / D[..., 2]
    ok = (st == 0) & (t > 0) & np.isfinite(t)
    x = np.where(ok, P[..., 0] + t * D[..., 0], np.nan)
    y = np.where(ok, P[..., 1] + t * D[..., 1], np.nan)
    return x, y


def pixel_from_plane(calib: CalibrationLike, x: ArrayLike, y: ArrayLike, guess_uv: tuple,
                     top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
                     iterations: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (u, v) whose reflected rays reach robot-frame points (x, y)
    (mm) on the robot-top plane: Newton's method on :func:`plane_from_pixel`
    from ``guess_uv`` (two arrays of the points' shape)."""
    x = np.atleast_1d(np.asarray(x, float))
    y = np.atleast_1d(np.asarray(y, float))
    u = np.array(guess_uv[0], float).reshape(x.shape)
    v = np.array(guess_uv[1], float).reshape(x.shape)
    h = 0.25
    for _ in range(iterations):
        X, Y = plane_from_pixel(calib, np.stack([u, u + h, u]), np.stack([v, v, v + h]), top_below_pinhole_mm)
        a, b = (X[1] - X[0]) / h, (X[2] - X[0]) / h
        c, d = (Y[1] - Y[0]) / h, (Y[2] - Y[0]) / h
        det = a * d - b * c
        ex, ey = x - X[0], y - Y[0]
        du = np.where(np.isfinite(det) & (det != 0), (d * ex - b * ey) / det, 0.0)
        dv = np.where(np.isfinite(det) & (det != 0), (-c * ex + a * ey) / det, 0.0)
        # damped: the map is strongly non-linear near the mirror's centre
        step = np.hypot(du, dv)
        sc = np.minimum(1.0, 20.0 / np.maximum(step, 1e-12))
        u, v = u + sc * du, v + sc * dv
        if np.nanmax(step) < 1e-3:
            break
    return u, v


def _circle_without_front(x, y, cx, cy, front_deg, half_width_deg):
    """Robust circle (cx, cy, radius, rms) through the points outside the front's sector."""
    phi = np.degrees(np.arctan2(y - cy, x - cx))
    keep = np.abs((phi - front_deg + 180.0) % 360.0 - 180.0) > half_width_deg
    if keep.sum() < 10:
        keep[:] = True
    cx, cy, rad, _, rms = fit_circle_robust(x[keep][::2], y[keep][::2], scale=3.0, iterations=2)
    return cx, cy, rad, rms


def _straight_edge_front(x, y, phi, rr, rad, front_deg, half_width_deg, peak_mm):
    """The front as the normal of a robust line through the feature's flat
    (or the notch's bottom), which needs no centre; ``front_deg`` when the
    points do not make a straight edge square to it."""
    cand = (np.abs((phi - front_deg + 180.0) % 360.0 - 180.0) < half_width_deg) & (np.abs(rr - rad) > 0.3 * peak_mm)
    if cand.sum() < 8:
        return front_deg
    inl = cand
    p0, dl = fit_line(x[inl], y[inl])
    for _ in range(3):
        off = (x - p0[0]) * dl[1] - (y - p0[1]) * dl[0]
        inl = cand & (np.abs(off) < 1.5)
        if inl.sum() < 8:
            break
        p0, dl = fit_line(x[inl], y[inl])
    nrm = np.array([dl[1], -dl[0]])
    if nrm @ np.array([math.cos(math.radians(front_deg)), math.sin(math.radians(front_deg))]) < 0:
        nrm = -nrm
    line_deg = float(math.degrees(math.atan2(nrm[1], nrm[0])) % 360.0)
    if abs((line_deg - front_deg + 180.0) % 360.0 - 180.0) < 10.0:
        return line_deg
    return front_deg


def _front_feature(x, y, phi, rr, rad):
    """(front direction deg, departure from the circle on a 1-degree grid (360,) mm).

    The 30-degree sector where the outline departs most from the circle;
    then its two sides where the departure crosses half its peak (fine
    grid, linear interpolation), the front midway (a symmetric flat or
    notch then gives its axis without bias), and last the straight edge."""
    dep = np.abs(rr - rad)
    grid = np.arange(0.0, 360.0, 1.0)
    order = np.argsort(phi % 360.0)
    dg = np.interp(grid, (phi % 360.0)[order], dep[order], period=360.0)
    win = 30
    csum = np.convolve(np.r_[dg, dg[:win]], np.ones(win), "valid")[:360]
    k = int(np.argmax(csum))
    front = float(grid[(k + win // 2) % 360])
    fine = front + np.arange(-90.0, 90.0, 0.05)
    df = np.interp(fine % 360.0, (phi % 360.0)[order], dep[order], period=360.0)
    base_d = float(np.median(dg))
    pk = int(np.argmax(np.where(np.abs(fine - front) < 30, df, -np.inf)))
    i_lo, i_hi = half_crossings(df, pk, base_d + 0.5 * (df[pk] - base_d))
    if i_lo is not None and i_hi is not None:
        f_lo, f_hi = fine[0] + 0.05 * i_lo, fine[0] + 0.05 * i_hi
        front = float(((f_lo + f_hi) / 2) % 360.0)
        # the half-crossings' midpoint is biased where the rays leave part of
        # a notch's corners unseen: it only picks the edge's points
        front = _straight_edge_front(x, y, phi, rr, rad, front, 0.5 * (f_hi - f_lo) + 5.0, float(df[pk]))
    return front, dg


def body_on_plane(calib: CalibrationLike, outline_px: ArrayLike, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
                  front_half_width_deg: float = 50.0) -> dict | None:
    """The body outline on the robot-top plane (robot frame, mm).

    Parameters
    ----------
    calib : Calibration or Geometry
    outline_px : (N, 2) array_like
        The body outline's pixels (u, v).
    top_below_pinhole_mm : float
        The robot top's plane below the pinhole, mm.
    front_half_width_deg : float
        The sector each side of the front left out of the circle, degrees.

    Returns
    -------
    dict or None
        ``cx``, ``cy``, ``radius_mm``, ``rms_mm``: the circle through the
        outline without the front; ``front_deg`` (robot-frame degrees from +x
        towards +y) and ``front_mm`` (its mean distance from the centre) of
        the front feature; ``departure_mm``.  None with fewer than 20 points
        on the plane.
    """
    pts = np.asarray(outline_px, float)
    x, y = plane_from_pixel(calib, pts[:, 0], pts[:, 1], top_below_pinhole_mm)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 20:
        return None
    cx, cy = float(np.median(x)), float(np.median(y))
    front = 0.0
    for _ in range(3):
        cx, cy, rad, rms = _circle_without_front(x, y, cx, cy, front, front_half_width_deg)
        phi = np.degrees(np.arctan2(y - cy, x - cx))
        rr = np.hypot(x - cx, y - cy)
        front, dg = _front_feature(x, y, phi, rr, rad)
    near = np.abs((phi - front + 180.0) % 360.0 - 180.0) < 3.0
    front_mm = float(np.median(rr[near])) if near.any() else rad
    return {"cx": cx, "cy": cy, "radius_mm": rad, "rms_mm": rms, "front_deg": front, "front_mm": front_mm,
            "departure_mm": float(dg.max() - np.median(dg))}


def alpha_from_body(calib: Calibration, outline_px: ArrayLike, iterations: int = 4,
                    top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM) -> tuple[float, float] | None:
    """The sensor spin alpha (degrees) that puts the body's front feature on
    the robot's +x axis on the robot-top plane (secant search; the robot
    frame's x is the camera's +Z, MODEL.md step 7).  Returns (alpha_deg,
    residual_deg) or None."""
    rot = list(calib.camera.ccd_rotation_deg)

    def err(a):
        c = calib.with_values({"camera.ccd_rotation_deg": [float(a), rot[1], rot[2]]}, validate=False)
        b = body_on_plane(fast_geometry(c), outline_px, top_below_pinhole_mm)
        return None if b is None else (b["front_deg"] + 180.0) % 360.0 - 180.0

    a0 = rot[0]
    e0 = err(a0)
    if e0 is None:
        return None
    a1 = float(np.clip(a0 + 1.0, -29, 29))
    e1 = err(a1)
    for _ in range(iterations):
        if e1 is None or abs(e1) < 1e-3 or e1 == e0:
            break
        a2 = float(np.clip(a1 - e1 * (a1 - a0) / (e1 - e0), -29.0, 29.0))
        a0, e0 = a1, e1
        a1, e1 = a2, err(a2)
    return a1, (e1 if e1 is not None else math.nan)




def robot_in_image(calib: CalibrationLike, body_plane: dict, guess_uv: tuple,
                   top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM) -> tuple[list[float], float]:
    """Image of the robot centre and heading, on the robot-top plane: the
    pixels of (0, 0) and of the front (front_mm, 0), and the image angle
    from the first to the second.  Returns (centre_px, heading_deg)."""
    gu, gv = guess_uv
    u, v = pixel_from_plane(calib, [0.0, body_plane["front_mm"]], [0.0, 0.0], ([gu, gu], [gv, gv - 5.0]),
                            top_below_pinhole_mm)
    return [float(u[0]), float(v[0])], float(image_angle_deg(u[1] - u[0], v[1] - v[0]))



def spin_and_centre_from_body(calib: Calibration, features: Features,
                              top_below_pinhole_mm: float | None = None, spin: bool = True) -> Calibration:
    """The sensor spin and the robot centre once more from the body outline,
    through ``calib`` (a field-line fit's): the automatic mode found them
    through its own calibration, whose focal length, hmf and ground tilt were
    the base's (a single frame cannot give them to the field fit: they are
    the pose's heading and position).  ``features``: catamap.detect.features.Features;
    ``calib`` is returned unchanged without a body outline.  With ``spin``
    False the spin is kept (it came from the user or the motion) and only
    the centre is found again."""
    top = TOP_BELOW_PINHOLE_MM if top_below_pinhole_mm is None else float(top_below_pinhole_mm)
    body = getattr(features, "body", None)
    if not body or not body.get("outline_px"):
        return calib
    al = alpha_from_body(calib, body["outline_px"], top_below_pinhole_mm=top) if spin else None
    if al is not None and math.isfinite(al[1]) and abs(al[1]) < 1.0:
        calib = calib.with_values({"camera.ccd_rotation_deg[0]": float(al[0])})
    bp = body_on_plane(calib, body["outline_px"], top)
    if bp is not None and abs(bp["cx"]) < 1000 and abs(bp["cy"]) < 1000:
        ox, oy = calib.robot.center_offset_mm
        calib = calib.with_values({"robot.center_offset_mm": [ox + bp["cx"], oy + bp["cy"]]})
    return calib

