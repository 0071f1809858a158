"""The body outline on the plane of the robot's top: the robot centre, the
front feature and, from it, the sensor spin alpha.

The body outline's pixels are traced to the mirror and their reflected rays
cut with the plane of the robot's top (square to the mirror axis,
``top_below_pinhole_mm`` below the pinhole along it: the top, the posts and
the mirror are one rigid part, and the ground's tilt is measured against
it), each point carried along the axis down to the ground
(:func:`plane_from_pixel`); a circle through those points, its
front modelled (:func:`catamap.detect.front.fit_front`), has its centre at
the robot centre, whose
robot-frame coordinates under the current calibration are the correction to
the robot centre offset (:func:`body_on_plane`).  The sensor spin alpha
that puts the front feature on the robot's +x axis is found by a secant
search (:func:`alpha_from_body`), only when the outline shows a front; the
user's front (an image angle) gives it by :func:`alpha_from_image_heading`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from catamap.calibrate.rim_lens import fast_geometry
from catamap.detect.features import Features
from catamap.detect.front import fit_front
from catamap.model import trace
from catamap.model.calibration import Calibration
from catamap.model.geometry import CalibrationLike
from catamap.model.mounting import turned_about_axis
from catamap.util.fit2d import fit_circle_robust, image_angle_deg, wrap_deg

TOP_BELOW_PINHOLE_MM = 250.0  # robot top below the pinhole (the renderer's default scene)
# how far a robot's top may lie from that when its depth is not given (one sigma): tops lie
# anywhere from just below the camera to half a metre (the independent renderer's, 80 mm)
TOP_DEPTH_SIGMA_MM = 100.0


def plane_from_pixel(calib: CalibrationLike, u: ArrayLike, v: ArrayLike,
                     top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
                     level: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame (x, y) (mm, the shape of ``u`` and ``v``) of the points
    where the reflected rays of pixels (u, v) cut the plane of the robot's
    top, each carried along the mirror axis down to the ground.

    The top is square to the mirror axis (the camera frame's +Y),
    ``top_below_pinhole_mm`` below the pinhole along it: a knock that tilts
    the ground against the mirror's mount tilts it against the top the
    mirror's posts stand on (read as parallel to the ground, a front turns
    by up to about the tilt about the robot's x axis; docs/decisions.md).
    ``level``: the other build, a top parallel to the ground (a mount
    knocked on a level chassis), ``top_below_pinhole_mm`` below the pinhole
    along the ground's normal.  By trace.mirror_rays_from_pixel; NaN where
    the ray misses."""
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    st, hit, d = trace.mirror_rays_from_pixel(calib, u, v)
    R, O = trace.robot_from_camera(calib)
    if level:
        return _level_plane(st, hit, d, R, O, top_below_pinhole_mm)
    with np.errstate(all="ignore"):       # the rays that miss carry NaN
        t = (-float(top_below_pinhole_mm) - hit[..., 1]) / d[..., 1]
        q = (hit + t[..., None] * d - O) @ R.T        # the top's point, robot frame
        s = q[..., 2] / R[2, 1]                       # its distance above the ground along the axis
    ok = (st == 0) & (t > 0) & np.isfinite(t)
    x = np.where(ok, q[..., 0] - s * R[0, 1], np.nan)
    y = np.where(ok, q[..., 1] - s * R[1, 1], np.nan)
    return x, y


def _level_plane(st, hit, d, R, O, top_below_pinhole_mm):
    """:func:`plane_from_pixel` with ``level``: the rays (status, camera-frame
    hit and direction) cut with the plane parallel to the ground."""
    P = (hit - O) @ R.T
    D = d @ R.T
    z_top = float((R @ (-O))[2]) - top_below_pinhole_mm
    with np.errstate(all="ignore"):
        t = (z_top - P[..., 2]) / D[..., 2]
    ok = (st == 0) & (t > 0) & np.isfinite(t)
    return np.where(ok, P[..., 0] + t * D[..., 0], np.nan), np.where(ok, P[..., 1] + t * D[..., 1], np.nan)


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


def outline_exclusion(outline_px: ArrayLike, centre_px: ArrayLike, angles_deg: ArrayLike,
                      half_width_deg: float = 3.0) -> np.ndarray:
    """Which outline points (N,) lie within ``half_width_deg`` of the image
    angles ``angles_deg`` about ``centre_px`` (the posts crossing the outline)."""
    o = np.asarray(outline_px, float)
    a = image_angle_deg(o[:, 0] - centre_px[0], o[:, 1] - centre_px[1])
    out = np.zeros(len(o), bool)
    for b in np.atleast_1d(np.asarray(angles_deg, float)):
        out |= np.abs((a - b + 180.0) % 360.0 - 180.0) < half_width_deg
    return out


def body_on_plane(calib: CalibrationLike, outline_px: ArrayLike, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
                  exclude: ArrayLike | None = None, refine: bool = True, level: bool = False) -> dict | None:
    """The body outline on the robot-top plane (robot frame, mm), its circle
    and its front (:func:`catamap.detect.front.fit_front`, a circle base).

    Parameters
    ----------
    calib : Calibration or Geometry
    outline_px : (N, 2) array_like
        The body outline's pixels (u, v).
    top_below_pinhole_mm : float
        The robot top's plane below the pinhole, mm.
    exclude : (N,) bool array_like, optional
        Outline points left out of the front's fit (posts crossing it,
        :func:`outline_exclusion`).
    refine : bool
        Refine the front as its exact shape (False: the templates' fit, for
        figures that need no sub-degree front).
    level : bool
        Read the outline on a top parallel to the ground
        (:func:`plane_from_pixel`), not square to the mirror axis.

    Returns
    -------
    dict or None
        ``cx``, ``cy``, ``radius_mm``, ``rms_mm``: the circle through the
        outline, the front modelled; ``front_found``, ``front_kind``,
        ``front_strength`` (z), ``heading_sd_deg``; ``front_deg`` (robot-frame
        degrees from +x towards +y, [0, 360); 0 when no front is found) and
        ``front_mm`` (the front's distance from the centre); ``departure_mm``
        (the front's depth, inward positive); ``model_gap_deg``: how far the
        heading (the normal of the front's straight part) lies from the exact
        shape's beyond what their own spreads explain (None unless refined
        and found).  None with fewer
        than 20 points on the plane.
    """
    pts = np.asarray(outline_px, float)
    x, y = plane_from_pixel(calib, pts[:, 0], pts[:, 1], top_below_pinhole_mm, level)
    ok = np.isfinite(x) & np.isfinite(y)
    ex = np.zeros(len(pts), bool) if exclude is None else np.asarray(exclude, bool)
    if ok.sum() < 20:
        return None
    # start from a robust circle (the front its outliers): the joint fit then only refines the centre
    cx, cy, _, _, _ = fit_circle_robust(x[ok][::2], y[ok][::2], scale=3.0, iterations=2)
    for it in range(2):
        phi = np.degrees(np.arctan2(y - cy, x - cx))
        # the exact shape once, last: it fits the centre itself
        fr = fit_front(phi[ok], np.hypot(x - cx, y - cy)[ok], phi[ok & ex], 0.6, n_harmonics=1,
                       refine=refine and it == 1)
        # r(phi) = R + a cos(phi) + b sin(phi): the centre is off by (a, b)
        cx, cy = cx + fr["base"][1], cy + fr["base"][2]
    found = fr["front_found"]
    rad = fr["base"][0]
    gap = None
    if found and refine and fr["second_heading_deg"] is not None:
        # the two fits' headings apart by more than their own spreads explain
        d = (fr["heading_deg"] - fr["second_heading_deg"] + 180.0) % 360.0 - 180.0
        gap = math.sqrt(max(d * d - fr["second_heading_sd_deg"] ** 2 - fr["heading_sd_deg"] ** 2, 0.0))
    return {"cx": cx, "cy": cy, "radius_mm": rad, "rms_mm": fr["sigma"], "front_found": found,
            "front_kind": fr["front_kind"], "front_strength": fr["front_strength"],
            "heading_sd_deg": fr["heading_sd_deg"], "model_gap_deg": gap,
            "front_deg": float(fr["heading_deg"]) if found else 0.0,
            "front_mm": rad - fr["depth"] if found else rad, "departure_mm": fr["depth"] if found else 0.0}


def top_from_body_radius(calib: CalibrationLike, outline_px: ArrayLike, radius_mm: float,
                         exclude: ArrayLike | None = None, start_mm: float = TOP_BELOW_PINHOLE_MM,
                         iterations: int = 8) -> float | None:
    """The robot top's height below the pinhole (mm) at which the body
    outline's circle on the plane has radius ``radius_mm`` (the robot's
    measured radius): secant steps, the radius growing with the depth of
    the plane.  None when the outline does not reach the plane."""

    def err(t):
        b = body_on_plane(calib, outline_px, t, exclude)
        return None if b is None else b["radius_mm"] - radius_mm

    t0, t1 = float(start_mm), float(start_mm) * 0.8
    e0, e1 = err(t0), err(t1)
    for _ in range(iterations):
        if e0 is None or e1 is None or e1 == e0:
            return None
        if abs(e1) < 0.01:
            break
        t2 = float(np.clip(t1 - e1 * (t1 - t0) / (e1 - e0), 5.0, 2000.0))
        t0, e0 = t1, e1
        t1, e1 = t2, err(t2)
    return t1


# whether --hold-optics turns the camera and mirror together for the spin (see with_spin)
HOLD_OPTICS_TURNS = False


def with_spin(calib: Calibration, alpha_deg: float, turn: bool = False, validate: bool = False) -> Calibration:
    """``calib`` with the sensor spin ``alpha_deg``; with ``turn`` the camera
    and mirror are turned together about the axis instead, by the difference
    (:func:`catamap.model.mounting.turned_about_axis`): optics calibrated
    apart (boards) know their spin only up to such a turn."""
    a0 = calib.camera.ccd_rotation_deg[0]
    if turn:
        return turned_about_axis(calib, float(alpha_deg) - a0)
    rot = list(calib.camera.ccd_rotation_deg)
    return calib.with_values({"camera.ccd_rotation_deg": [float(alpha_deg), rot[1], rot[2]]}, validate=validate)


def _secant_alpha(calib: Calibration, err, iterations: int, slope: float | None = None,
                  tol_deg: float = 2e-3) -> tuple[float, float] | None:
    """The spin alpha (degrees) zeroing ``err(alpha)`` (degrees or None), by
    secant steps until |err| < ``tol_deg``; ``slope``, d err / d alpha if
    known, makes the first step Newton's."""
    rot = list(calib.camera.ccd_rotation_deg)

    a0 = rot[0]
    e0 = err(a0)
    if e0 is None:
        return None
    if abs(e0) < tol_deg:
        return a0, e0
    step = 1.0 if slope is None else -e0 / slope
    a1 = a0 + step
    e1 = err(a1)
    for _ in range(iterations):
        if e1 is None or abs(e1) < tol_deg or e1 == e0:
            break
        a2 = a1 - e1 * (a1 - a0) / (e1 - e0)
        a0, e0 = a1, e1
        a1, e1 = a2, err(a2)
    # the steps run unwrapped (a secant across +-180 would be 360 wide); the result is reduced
    return wrap_deg(a1), (e1 if e1 is not None else math.nan)


# the templates' fit reads the front's heading to about this (their 0.5-degree
# grid, interpolated); the exact shape's fit finishes from there
TEMPLATE_TOL_DEG = 0.05
EXACT_TOL_DEG = 2e-3


def _alpha_and_body(calib: Calibration, outline_px: ArrayLike, iterations: int, top_below_pinhole_mm: float,
                    exclude: ArrayLike | None, turn: bool) -> tuple[tuple[float, float] | None, dict | None]:
    """:func:`alpha_from_body`'s (alpha_deg, residual_deg) and the body on
    the plane (:func:`body_on_plane`, the exact front) at that alpha."""

    def body_at(a, refine):
        return body_on_plane(fast_geometry(with_spin(calib, a, turn)), outline_px, top_below_pinhole_mm, exclude,
                             refine=refine)

    def err_of(b):
        return None if b is None or not b["front_found"] else (b["front_deg"] + 180.0) % 360.0 - 180.0

    # the front on the plane turns with the sensor about one for one; the templates' fit
    # (fast) brings alpha close, the exact shape's (slow) finishes it by secant steps
    al = _secant_alpha(calib, lambda a: err_of(body_at(a, False)), iterations, slope=1.0, tol_deg=TEMPLATE_TOL_DEG)
    if al is None:
        return None, None
    a = al[0]
    b = body_at(a, True)
    e = err_of(b)
    slope, last = 1.0, None
    for _ in range(3):
        if e is None or abs(e) < EXACT_TOL_DEG:
            break
        if last is not None and e != last[1] and a != last[0]:
            # the exact front need not turn one for one (it refits the centre): the measured slope, bounded
            slope = float(np.clip((e - last[1]) / (a - last[0]), 0.5, 2.0))
        last = (a, e)
        a = a - e / slope
        b = body_at(a, True)
        e = err_of(b)
    return (wrap_deg(a), (e if e is not None else math.nan)), b


def alpha_from_body(calib: Calibration, outline_px: ArrayLike, iterations: int = 4,
                    top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
                    exclude: ArrayLike | None = None, turn: bool = False) -> tuple[float, float] | None:
    """The sensor spin alpha (degrees) that puts the body's front feature on
    the robot's +x axis on the robot-top plane (secant search; the robot
    frame's x is the camera's +Z, MODEL.md step 7).  Returns (alpha_deg,
    residual_deg), or None when the outline shows no front (the spin is then
    not the body's to give).  ``turn``: see :func:`with_spin`."""
    return _alpha_and_body(calib, outline_px, iterations, top_below_pinhole_mm, exclude, turn)[0]


def image_heading(calib: CalibrationLike, guess_uv: tuple, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
                  centre_mm: tuple[float, float] = (0.0, 0.0), reach_mm: float = 150.0) -> float:
    """Image angle (degrees) of the robot's +x axis under ``calib``: from the
    pixel of ``centre_mm`` on the robot-top plane to that of a point
    ``reach_mm`` ahead of it; ``guess_uv`` a pixel near the centre's image."""
    gu, gv = guess_uv
    u, v = pixel_from_plane(calib, [centre_mm[0], centre_mm[0] + reach_mm], [centre_mm[1], centre_mm[1]],
                            ([gu, gu], [gv, gv - 5.0]), top_below_pinhole_mm)
    return float(image_angle_deg(u[1] - u[0], v[1] - v[0]))


def alpha_from_image_heading(calib: Calibration, heading_deg: float, guess_uv: tuple,
                             top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
                             iterations: int = 6, turn: bool = False) -> tuple[float, float] | None:
    """The sensor spin alpha (degrees) that puts the robot's front at image
    angle ``heading_deg`` (the user's front, README's image degrees), by
    secant steps on :func:`image_heading`.  Returns (alpha_deg, residual_deg) or None.
    ``turn``: see :func:`with_spin`."""

    def err(a):
        c = with_spin(calib, a, turn)
        h = image_heading(fast_geometry(c), guess_uv, top_below_pinhole_mm)
        return None if not math.isfinite(h) else (h - heading_deg + 180.0) % 360.0 - 180.0

    return _secant_alpha(calib, err, iterations)




def robot_in_image(calib: CalibrationLike, body_plane: dict, guess_uv: tuple,
                   top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM) -> tuple[list[float], float]:
    """Image of the robot centre and heading, on the robot-top plane: the
    pixels of (0, 0) and of the front (front_mm, 0), and the image angle
    from the first to the second.  Returns (centre_px, heading_deg)."""
    gu, gv = guess_uv
    u, v = pixel_from_plane(calib, [0.0, body_plane["front_mm"]], [0.0, 0.0], ([gu, gu], [gv, gv - 5.0]),
                            top_below_pinhole_mm)
    return [float(u[0]), float(v[0])], float(image_angle_deg(u[1] - u[0], v[1] - v[0]))



def post_exclusion(features: Features) -> np.ndarray | None:
    """The body outline's points left out of its front's fit: those the posts
    cross (:func:`outline_exclusion` about the lens centre) and those whose
    rays do not see the body's edge (``outline_seen``: another robot touches
    it); None without a body, or when nothing is left out."""
    body, posts = features.body, features.posts
    if not body or not body.get("outline_px"):
        return None
    out = np.zeros(len(body["outline_px"]), bool)
    if posts and features.lens is not None:
        out |= outline_exclusion(body["outline_px"], features.lens["center_px"],
                                 [p["angle_deg"] for p in posts if "angle_deg" in p])
    seen = body.get("outline_seen")
    if seen is not None and len(seen) == out.size:
        out |= ~np.asarray(seen, bool)
    return out if out.any() else None


def spin_and_centre_from_body(calib: Calibration, features: Features,
                              top_below_pinhole_mm: float | None = None,
                              front_deg: float | None = None, spin: bool = True,
                              turn: bool = False) -> Calibration:
    """The sensor spin and the robot centre once more from the body outline,
    through ``calib`` (a field-line fit's): the automatic mode found them
    through its own calibration, whose focal length, hmf and ground tilt were
    the base's (a single frame cannot give them to the field fit: they are
    the pose's heading and position).  ``features``: catamap.detect.features.Features;
    ``front_deg``: the user's front (image degrees), which the spin follows
    instead of the body's.  Without a front found (and none given) the spin
    is left as it is (held at 0 by :func:`parameters_from_features`); with
    ``spin`` False it is kept too (it came from the user's heading or the
    motion) and only the centre is found again; with ``turn`` the spin turns
    the camera and mirror together (:func:`with_spin`).  ``calib`` is
    returned unchanged without a body outline."""
    top = TOP_BELOW_PINHOLE_MM if top_below_pinhole_mm is None else float(top_below_pinhole_mm)
    body = getattr(features, "body", None)
    if not body or not body.get("outline_px"):
        return calib
    ex = post_exclusion(features)
    bp = None
    if not spin:
        al = None
    elif front_deg is not None:
        al = alpha_from_image_heading(calib, float(front_deg), tuple(body["center_px"]), top, turn=turn)
    else:
        al, bp = _alpha_and_body(calib, body["outline_px"], 4, top, ex, turn)
    if al is not None and math.isfinite(al[1]) and abs(al[1]) < 1.0:
        calib = with_spin(calib, al[0], turn, validate=True)
    else:
        bp = None       # the body was read at a spin not taken
    if bp is None:
        bp = body_on_plane(calib, body["outline_px"], top, ex)
    if bp is not None and abs(bp["cx"]) < 1000 and abs(bp["cy"]) < 1000:
        ox, oy = calib.robot.center_offset_mm
        calib = calib.with_values({"robot.center_offset_mm": [ox + bp["cx"], oy + bp["cy"]]})
    return calib


def _front_seen(features: Features, top_below_pinhole_mm: float | None) -> tuple | None:
    """(body, top_below_pinhole_mm, post exclusion) of features whose body shows a front, else None."""
    body = getattr(features, "body", None)
    if not body or not body.get("outline_px") or not body.get("front_found", True):
        return None
    top = TOP_BELOW_PINHOLE_MM if top_below_pinhole_mm is None else float(top_below_pinhole_mm)
    return body, top, post_exclusion(features)


def top_plane_gap_deg(calib: CalibrationLike, features: Features,
                      top_below_pinhole_mm: float | None = None) -> float | None:
    """How far (deg) the body's front turns when the top is read parallel to
    the ground instead of square to the mirror axis (:func:`plane_from_pixel`),
    through ``calib``: the spin's uncertainty from not knowing which of the
    two builds the robot is (0.5 to 1.1 times the ground's tilt about the
    robot's x axis, the more the nearer the top is to the mirror).  None
    without a front."""
    seen = _front_seen(features, top_below_pinhole_mm)
    if seen is None:
        return None
    body, top, ex = seen
    g = fast_geometry(calib)
    fronts = [body_on_plane(g, body["outline_px"], top, ex, level=lv) for lv in (False, True)]
    if any(b is None or not b["front_found"] for b in fronts):
        return None
    return float(wrap_deg(fronts[1]["front_deg"] - fronts[0]["front_deg"]))


def front_spin_spread(calibs: list[Calibration], features: Features,
                      top_below_pinhole_mm: float | None = None, gap_deg: float | None = None) -> float | None:
    """The sensor spin's uncertainty (deg) from the body's front read
    through several calibrations (an unknown mirror's generic start and its
    fit, say): the front's own spread (:func:`body_on_plane`'s
    ``heading_sd_deg`` and ``model_gap_deg`` through the last) combined with the largest
    disagreement between the spins read through each and the last's with
    the top's other build (:func:`top_plane_gap_deg`, or ``gap_deg`` when
    already read; docs/decisions.md, "An unknown mirror's verdict"); None
    without a front."""
    seen = _front_seen(features, top_below_pinhole_mm)
    if seen is None:
        return None
    body, top, ex = seen
    spins = []
    for c in calibs:
        al = alpha_from_body(c.with_values({"camera.ccd_rotation_deg[0]": 0.0}), body["outline_px"],
                             top_below_pinhole_mm=top, exclude=ex)
        if al is None or not math.isfinite(al[0]):
            return None
        spins.append(float(al[0]))
    bp = body_on_plane(calibs[-1], body["outline_px"], top, ex)
    sd = math.hypot(bp.get("heading_sd_deg") or 0.0, bp.get("model_gap_deg") or 0.0) if bp is not None else 0.0
    gap = top_plane_gap_deg(calibs[-1], features, top) if gap_deg is None else gap_deg
    if gap is not None:
        spins.append(spins[-1] - gap)       # the last one's, had the top been level (its front turns back)
    widest = max(abs(wrap_deg(a - b)) for a in spins for b in spins)
    return math.hypot(sd, widest)
