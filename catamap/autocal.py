"""Calibration parameters from image features, and the full automatic mode.

The chapter's base application reads the calibration's starting point from
one frame; this module turns :mod:`catamap.features` into calibration
values and runs the whole chain (features -> parameters -> map -> report).

Derivations (MODEL.md, "Parameters that the image itself gives"; lengths in
mm, su the pixel pitch, f = htf the focal length)

1. Thin lens (the chapter's first guess, :func:`thin_lens`): the rim's image
   diameter on the sensor B = 2 r_px su, the real rim diameter G = 2 R_rim,
   magnification m = G / B; with 1/f = 1/g + 1/b and G/B = g/b the
   lens-to-rim-plane distance is g = f (1 + m), and mtf = g - depth, depth
   the mirror's sag at the rim.
2. Exact rim and lens (:func:`solve_rim_lens`): the tracer's projection of
   the rim circle (``analysis.rim_in_image``) and of the lens's reflection
   predict the rim centre (u_r, v_r), the rim radius r and the lens centre
   (u_l, v_l) for any mtf, CCD offset (dx, dz) and mirror-axis offset (mcx,
   mcz).  Gauss-Newton solves these five observations for those five
   unknowns, htf kept (it comes from the lens calibration).  The rim centre
   and the lens centre move together under a CCD offset but by different
   amounts under a mirror-axis offset (the apex is 15.5 mm nearer the lens
   than the rim), which is what separates the two offsets.
3. Heading -> alpha (:func:`alpha_from_heading`): the image angle of the
   robot's front predicted by the calibration (the image of the robot-frame
   point (1 m, 0) seen from the image of the robot centre) is matched to the
   measured heading by a secant search on the sensor spin alpha.
4. Body -> robot centre (:func:`offset_from_body`): the body outline's pixels
   are traced to the mirror and their reflected rays cut with the plane of
   the robot's top (``top_below_pinhole_mm`` below the pinhole); a circle
   through those points, leaving out the front feature's sector, has its
   centre at the robot centre, whose robot-frame coordinates under the
   current calibration are the correction to (ox, oy).

The result is a :class:`ParameterSet`: dotted calibration keys -> value,
with the feature that determined each, the formula and, where known, the
residual.  A later field-line fit takes the set, keeps the rim and lens
observations as constraints (``constraints``), and refines the values.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import analysis, trace
from .features import Features, find_features, image_angle_deg, mask_from_features

SOLVED_KEYS = ("mirror.apex_height_mm", "camera.ccd_offset_mm[0]", "camera.ccd_offset_mm[1]",
               "mirror.axis_offset_mm[0]", "mirror.axis_offset_mm[1]")
# finite-difference steps for the keys above (mm)
_STEPS = {"mirror.apex_height_mm": 0.5, "camera.ccd_offset_mm[0]": 0.005, "camera.ccd_offset_mm[1]": 0.005,
          "mirror.axis_offset_mm[0]": 0.1, "mirror.axis_offset_mm[1]": 0.1}
TOP_BELOW_PINHOLE_MM = 90.0   # robot top below the pinhole (renderer's default)
LENS_TOP_MM = 3.0             # top of the white lens body above the pinhole


@dataclass
class Parameter:
    key: str
    value: float
    source: str       # which feature determined it
    formula: str
    initial: float | None = None


@dataclass
class ParameterSet:
    """Calibration values found from the image, for a later fit to refine.

    ``values``: dotted key -> Parameter; ``constraints``: the observations
    the values reproduce (name -> measured, predicted, unit) that a fit
    should keep; ``derived``: the chapter's thin-lens figures."""

    values: dict = field(default_factory=dict)
    constraints: dict = field(default_factory=dict)
    derived: dict = field(default_factory=dict)

    def set(self, key, value, source, formula, initial=None):
        self.values[key] = Parameter(key, float(value), source, formula,
                                     None if initial is None else float(initial))

    def as_changes(self) -> dict:
        """Dotted key -> value, for Calibration.with_values."""
        return {k: p.value for k, p in self.values.items()}

    def to_dict(self) -> dict:
        return {"values": {k: {"value": p.value, "initial": p.initial, "from": p.source, "formula": p.formula}
                           for k, p in self.values.items()},
                "constraints": self.constraints, "derived": self.derived}


# ---------------------------------------------------------------------------
# 1. thin lens
# ---------------------------------------------------------------------------

def thin_lens(rim_radius_px: float, calib) -> dict:
    """The chapter's thin-lens first guess of mtf from the rim's image size.

    B = 2 r su (mm on the sensor), G = 2 R_rim, m = G / B,
    g = f (1 + m) (lens to rim plane), mtf = g - depth."""
    su = float(np.mean(calib.camera.pixel_pitch_mm))
    f = calib.camera.focal_mm
    B = 2.0 * rim_radius_px * su
    G = 2.0 * calib.mirror.rim_radius_mm
    m = G / B
    g = f * (1.0 + m)
    depth = float(calib.profile().depth_mm)
    return {"B_mm": B, "G_mm": G, "magnification": m, "g_mm": g, "depth_mm": depth, "mtf_mm": g - depth}


# ---------------------------------------------------------------------------
# 2. rim and lens, exactly
# ---------------------------------------------------------------------------

def lens_image(calib, guess=None, iterations: int = 6) -> tuple[float, float]:
    """The pixel that sees the lens's own centre in the mirror: the pixel
    whose reflected ray passes through the lens axis at the lens top
    (``LENS_TOP_MM`` above the pinhole), found by Newton's method on
    ``trace.mirror_rays_from_pixel`` from the mirror apex's image.  The
    white lens body's reflection is centred there (to first order), not on
    the apex's image when the mirror axis is offset."""
    u, v = guess if guess is not None else analysis.lens_centre_in_image(calib)
    h = 0.5

    def miss(uu, vv):
        st, hit, d = trace.mirror_rays_from_pixel(calib, np.asarray(uu, float), np.asarray(vv, float))
        t = (LENS_TOP_MM - hit[..., 1]) / np.where(np.abs(d[..., 1]) > 1e-12, d[..., 1], 1e-12)
        p = hit + t[..., None] * d
        return p[..., 0], p[..., 2], st

    for _ in range(iterations):
        x, z, st = miss([u, u + h, u], [v, v, v + h])
        if np.any(st != 0):
            break
        J = np.array([[(x[1] - x[0]) / h, (x[2] - x[0]) / h], [(z[1] - z[0]) / h, (z[2] - z[0]) / h]])
        try:
            du, dv = np.linalg.solve(J, [-x[0], -z[0]])
        except np.linalg.LinAlgError:
            break
        u, v = u + du, v + dv
        if abs(du) + abs(dv) < 1e-4:
            break
    return float(u), float(v)


def predict_rim_lens(calib, n: int = 180) -> np.ndarray:
    """[rim u, rim v, rim radius, lens u, lens v] (px) that a calibration
    predicts: the rim by ``analysis.rim_in_image`` (circle fit of the
    projected rim), the lens by :func:`lens_image`."""
    rim = analysis.rim_in_image(calib, n=n)
    lu, lv = lens_image(calib)
    return np.array([rim["center_px"][0], rim["center_px"][1], rim["radius_px"], lu, lv])


def solve_rim_lens(calib, rim: dict, lens: dict | None, keys=SOLVED_KEYS, iterations: int = 4):
    """Gauss-Newton on the keys (default mtf, CCD offset, mirror-axis
    offset) so that the predicted rim circle and lens centre match the
    measured ones.  Without a lens centre, the mirror-axis offset is kept
    and the remaining three keys are solved from the rim alone.

    Returns (calibration, residual px array, iterations used)."""
    obs = [rim["center_px"][0], rim["center_px"][1], rim["radius_px"]]
    if lens is not None:
        obs += list(lens["center_px"])
    else:
        keys = tuple(k for k in keys if not k.startswith("mirror.axis_offset"))
    obs = np.asarray(obs, float)
    m = obs.size
    x = np.array([float(calib.get(k)) for k in keys])

    def f(xv):
        c = calib.with_values(dict(zip(keys, map(float, xv))))
        return c, predict_rim_lens(c)[:m]

    c, p = f(x)
    J = None
    it = 0
    for it in range(1, iterations + 1):
        r = obs - p
        if J is None or it == 3:
            # Jacobian by forward differences (recomputed once for accuracy)
            J = np.empty((m, x.size))
            for j, k in enumerate(keys):
                xj = x.copy()
                xj[j] += _STEPS.get(k, 1e-3)
                J[:, j] = (f(xj)[1] - p) / _STEPS.get(k, 1e-3)
        dx, *_ = np.linalg.lstsq(J, r, rcond=None)
        x = x + dx
        # keep inside physical bounds (calibration validation would refuse)
        x = np.array([np.clip(v, -19.0, 19.0) if "offset" in k else max(v, 1.0) for k, v in zip(keys, x)])
        c, p = f(x)
        if np.max(np.abs(obs - p)) < 0.01:
            break
    return c, obs - p, it


# ---------------------------------------------------------------------------
# 3. heading -> alpha
# ---------------------------------------------------------------------------

def predicted_heading_deg(calib, reach_mm: float = 1000.0) -> float:
    """Image angle of the robot's front that a calibration predicts: from the
    image of the robot centre to the image of the ground point ``reach_mm``
    ahead (robot frame x)."""
    u, v, st = trace.pixel_from_ground(calib, np.array([0.0, reach_mm]), np.array([0.0, 0.0]))
    return float(image_angle_deg(u[1] - u[0], v[1] - v[0]))


def alpha_from_heading(calib, heading_deg: float, iterations: int = 5) -> tuple[float, float]:
    """The sensor spin alpha (degrees) for which the predicted heading equals
    the measured one (secant search).  Returns (alpha_deg, residual_deg)."""
    rot = list(calib.camera.ccd_rotation_deg)

    def err(a):
        c = calib.with_values({"camera.ccd_rotation_deg": [a, rot[1], rot[2]]})
        return (predicted_heading_deg(c) - heading_deg + 180.0) % 360.0 - 180.0

    a0 = rot[0]
    e0 = err(a0)
    a1 = a0 - e0 if abs(e0) < 25 else a0 + 1.0
    a1 = float(np.clip(a1, -29.0, 29.0))
    e1 = err(a1)
    for _ in range(iterations):
        if abs(e1) < 1e-4 or e1 == e0:
            break
        a2 = float(np.clip(a1 - e1 * (a1 - a0) / (e1 - e0), -29.0, 29.0))
        a0, e0 = a1, e1
        a1, e1 = a2, err(a2)
    return a1, e1


# ---------------------------------------------------------------------------
# 4. body -> robot centre offset
# ---------------------------------------------------------------------------

def body_points_mm(calib, outline_px, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM):
    """Robot-frame (x, y) (mm) of the body outline: each outline pixel's
    reflected ray (trace.mirror_rays_from_pixel) cut with the horizontal
    plane of the robot's top."""
    pts = np.asarray(outline_px, float)
    st, hit, d = trace.mirror_rays_from_pixel(calib, pts[:, 0], pts[:, 1])
    R, O = trace.robot_from_camera(calib)
    P = (hit - O) @ R.T
    D = d @ R.T
    pin_z = float((R @ (-O))[2])
    z_top = pin_z - top_below_pinhole_mm
    with np.errstate(all="ignore"):
        t = (z_top - P[:, 2]) / D[:, 2]
    q = P + t[:, None] * D
    ok = (st == 0) & (t > 0) & np.isfinite(t)
    return q[ok, 0], q[ok, 1]


def offset_from_body(calib, body: dict, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
                     front_half_width_deg: float = 50.0):
    """(ox, oy) in mm: the current offset plus the robot-frame centre of the
    circle through the body outline on the robot-top plane, leaving out the
    front feature's sector (+-``front_half_width_deg`` about the front as
    seen from the first centre).  Returns (ox, oy, circle radius mm, rms)."""
    from .features import fit_circle_robust

    x, y = body_points_mm(calib, body["outline_px"], top_below_pinhole_mm)
    if x.size < 20:
        return None
    cx, cy = float(np.mean(x)), float(np.mean(y))
    # the front feature is where the outline comes nearest the centre
    for _ in range(2):
        phi = np.degrees(np.arctan2(y - cy, x - cx))
        rr = np.hypot(x - cx, y - cy)
        keep = np.abs((phi + 180.0) % 360.0 - 180.0) > front_half_width_deg
        cx, cy, rad, inl, rms = fit_circle_robust(x[keep], y[keep], scale=3.0)
    ox0, oy0 = calib.robot.center_offset_mm
    return ox0 + cx, oy0 + cy, rad, rms


# ---------------------------------------------------------------------------
# all parameters
# ---------------------------------------------------------------------------

def parameters_from_features(base, feats: Features, solve_alpha: bool = True) -> tuple:
    """The ParameterSet and the calibration the features give, starting from
    ``base`` (whose other keys are kept).  Order: thin lens (reported), exact
    rim + lens solve, alpha from the heading, the rim + lens solve again
    (alpha moves the offsets' image), the robot centre from the body."""
    ps = ParameterSet()
    rim = feats.rim
    lens = feats.lens
    tl = thin_lens(rim["radius_px"], base)
    ps.derived["thin_lens"] = tl
    ps.set("mirror.apex_height_mm", tl["mtf_mm"], "rim radius",
           "mtf = f (1 + G/B) - depth, B = 2 r su, G = 2 R_rim (thin lens)", base.mirror.apex_height_mm)
    c = base.with_values({"mirror.apex_height_mm": float(np.clip(tl["mtf_mm"], 20.0, 1000.0))})
    c, res, _ = solve_rim_lens(c, rim, lens)
    body = feats.body
    alpha_res = None
    if solve_alpha and body is not None and body.get("front_strength", 0) > 1.0:
        alpha, alpha_res = alpha_from_heading(c, body["heading_deg"])
        rot = list(c.camera.ccd_rotation_deg)
        c = c.with_values({"camera.ccd_rotation_deg": [alpha, rot[1], rot[2]]})
        c, res, _ = solve_rim_lens(c, rim, lens)
        ps.set("camera.ccd_rotation_deg[0]", alpha, "body heading",
               "alpha such that the predicted image angle of the robot's front equals the heading",
               base.camera.ccd_rotation_deg[0])
    names = ["rim u", "rim v", "rim radius", "lens u", "lens v"]
    for key in SOLVED_KEYS:
        if lens is None and key.startswith("mirror.axis_offset"):
            continue
        src = {"mirror.apex_height_mm": "rim radius", "camera.ccd_offset_mm[0]": "rim centre",
               "camera.ccd_offset_mm[1]": "rim centre", "mirror.axis_offset_mm[0]": "lens centre - rim centre",
               "mirror.axis_offset_mm[1]": "lens centre - rim centre"}[key]
        ps.set(key, c.get(key), src, "Gauss-Newton: predicted rim circle and lens centre = measured",
               base.get(key))
    pred = predict_rim_lens(c)
    obs = [rim["center_px"][0], rim["center_px"][1], rim["radius_px"]] + (list(lens["center_px"]) if lens else [])
    for i, o in enumerate(obs):
        ps.constraints[names[i]] = {"measured_px": float(o), "predicted_px": float(pred[i])}
    if alpha_res is not None:
        ps.constraints["heading"] = {"measured_deg": body["heading_deg"],
                                     "predicted_deg": predicted_heading_deg(c)}
    if body is not None:
        off = offset_from_body(c, body)
        if off is not None:
            ox, oy, rad, rms = off
            if abs(ox) < 1000 and abs(oy) < 1000:
                c = c.with_values({"robot.center_offset_mm": [ox, oy]})
                ps.set("robot.center_offset_mm[0]", ox, "body outline",
                       "centre of the circle through the outline on the robot-top plane", base.robot.center_offset_mm[0])
                ps.set("robot.center_offset_mm[1]", oy, "body outline",
                       "centre of the circle through the outline on the robot-top plane", base.robot.center_offset_mm[1])
                ps.derived["body_radius_mm"] = rad
                ps.derived["body_circle_rms_mm"] = rms
    return ps, c


# ---------------------------------------------------------------------------
# the full automatic mode
# ---------------------------------------------------------------------------

@dataclass
class CalibrationResult:
    calib: object
    features: Features
    parameters: ParameterSet
    mask: np.ndarray
    dmap: object | None
    timings_ms: dict
    sections: list = field(default_factory=list)   # extra report sections (title, html)


def calibrate(image: np.ndarray, base, progress=None, compute_map: bool = True,
              field_model=None) -> CalibrationResult:
    """Features, parameters, mask and map from one frame (the chapter's full
    automatic mode).  ``progress(step, fraction)`` is called between steps.
    With ``field_model``, :func:`catamap.selfcal.refine` refines the result
    (raises ImportError if that module does not exist)."""
    from .distance_map import compute_map as _compute_map

    prog = progress or (lambda step, frac: None)
    t = {}
    t0 = time.perf_counter()
    prog("features", 0.0)
    feats = find_features(image, base)
    t["features"] = (time.perf_counter() - t0) * 1000
    prog("parameters", 0.35)
    t1 = time.perf_counter()
    ps, calib = parameters_from_features(base, feats)
    t["parameters"] = (time.perf_counter() - t1) * 1000
    mask = mask_from_features(calib.image_size, feats.to_dict())
    sections = []
    if field_model is not None:
        from . import selfcal  # ImportError when the field-line fit is not there yet

        prog("field-line fit", 0.6)
        t2 = time.perf_counter()
        calib, section = selfcal.refine(image, calib, feats, field_model, prog)
        sections.append(section)
        t["field_fit"] = (time.perf_counter() - t2) * 1000
    dmap = None
    if compute_map:
        prog("map", 0.8)
        t3 = time.perf_counter()
        dmap = _compute_map(calib, mask=mask)
        t["map"] = (time.perf_counter() - t3) * 1000
    t["total"] = (time.perf_counter() - t0) * 1000
    prog("done", 1.0)
    return CalibrationResult(calib, feats, ps, mask, dmap, t, sections)
