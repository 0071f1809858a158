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

from catamap.detect.features import Features, find_features
from catamap.detect.mask import mask_from_features
from catamap.detect.polar import half_crossings
from catamap.maps import analysis
from catamap.model import project, trace
from catamap.model.geometry import Geometry
from catamap.util.fit2d import image_angle_deg

SOLVED_KEYS = ("mirror.apex_height_mm", "camera.ccd_offset_mm[0]", "camera.ccd_offset_mm[1]",
               "mirror.axis_offset_mm[0]", "mirror.axis_offset_mm[1]")
# solved too when the three posts' tops are seen (sensor tilt beta, gamma)
TILT_KEYS = ("camera.ccd_rotation_deg[1]", "camera.ccd_rotation_deg[2]")
# finite-difference steps for the keys above (mm, degrees)
_STEPS = {"camera.ccd_rotation_deg[1]": 0.05, "camera.ccd_rotation_deg[2]": 0.05, "mirror.apex_height_mm": 0.5, "camera.ccd_offset_mm[0]": 0.005, "camera.ccd_offset_mm[1]": 0.005,
          "mirror.axis_offset_mm[0]": 0.1, "mirror.axis_offset_mm[1]": 0.1}
TOP_BELOW_PINHOLE_MM = 250.0  # robot top below the pinhole (the renderer's default scene)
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

def lens_image(calib, guess=None) -> tuple[float, float]:
    """The pixel that sees the lens's own centre in the mirror: the pixel
    whose reflected ray passes through the lens axis at the lens top
    (``LENS_TOP_MM`` above the pinhole), where the white lens body's
    reflection is centred (to first order), not on the apex's image when
    the mirror axis is offset (analysis.lens_centre_in_image)."""
    return analysis.lens_centre_in_image(fast_geometry(calib), start=guess, lens_top_mm=LENS_TOP_MM)


def fast_geometry(calib):
    """A Geometry for one evaluation of a fitting loop (exact lens
    correction, no polynomial fit, no cache key); a Geometry is passed on."""
    return calib if isinstance(calib, Geometry) else Geometry(calib, exact_lens=True)


def rim_circle(calib, n: int = 180) -> tuple[float, float, float]:
    """The rim circle a calibration predicts (analysis.rim_in_image with
    ``n`` points): centre u, v and radius, px."""
    r = analysis.rim_in_image(fast_geometry(calib), n)
    return r["center_px"][0], r["center_px"][1], r["radius_px"]


def predict_rim_lens(calib, n: int = 180, with_vanishing: bool = False, lens_guess=None) -> np.ndarray:
    """[rim u, rim v, rim radius, lens u, lens v] (px) that a calibration
    predicts: the rim by :func:`rim_circle`, the lens by :func:`lens_image`;
    ``with_vanishing`` adds [u, v] of the vanishing point of lines parallel
    to the lens axis (+Y), where the images of the vertical posts meet."""
    g = fast_geometry(calib)
    cu, cv, r = rim_circle(g, n)
    lu, lv = lens_image(g, lens_guess)
    out = [cu, cv, r, lu, lv]
    if with_vanishing:
        pu, pv = project.pixel_from_camera_point(g, np.array([[0.0, 1e7, 0.0]]))
        out += [float(pu[0]), float(pv[0])]
    return np.array(out)


def posts_vanishing_point(posts: list) -> tuple | None:
    """Where the posts' centre lines meet (least squares over the lines'
    perpendicular distances): posts parallel to the lens axis are straight
    lines through the image of that axis's direction.  None with fewer than
    three refined posts or nearly parallel lines."""
    lines = [p["line_px"] for p in posts if "line_px" in p]
    if len(lines) < 3:
        return None
    A = np.zeros((2, 2))
    b = np.zeros(2)
    for x0, y0, dx, dy in lines:
        nrm = np.array([-dy, dx])
        A += np.outer(nrm, nrm)
        b += nrm * (nrm @ np.array([x0, y0]))
    if np.linalg.cond(A) > 1e4:
        return None
    u, v = np.linalg.solve(A, b)
    return float(u), float(v)


def solve_rim_lens(calib, rim: dict, lens: dict | None, keys=SOLVED_KEYS, iterations: int = 6,
                   posts: list | None = None, jacobian: dict | None = None):
    """Gauss-Newton on the keys (default mtf, CCD offset, mirror-axis
    offset) so that the predicted rim circle and lens centre match the
    measured ones.  Without a lens centre, the mirror-axis offset is kept
    and the remaining three keys are solved from the rim alone.

    ``jacobian``: a dict to reuse (and receive) the Jacobian between calls
    (forward differences once, then Broyden's update).

    Returns (calibration, residual px array, iterations used)."""
    obs = [rim["center_px"][0], rim["center_px"][1], rim["radius_px"]]
    if lens is not None:
        obs += list(lens["center_px"])
    else:
        keys = tuple(k for k in keys if not k.startswith("mirror.axis_offset"))
    vp = posts_vanishing_point(posts) if (posts and lens is not None) else None
    if vp is not None:
        obs += [vp[0], vp[1]]
        keys = tuple(keys) + TILT_KEYS
    obs = np.asarray(obs, float)
    m = obs.size
    x = np.array([float(calib.get(k)) for k in keys])

    lens_guess = [tuple(lens["center_px"])] if lens is not None else [None]

    def f(xv):
        c = calib.with_values(dict(zip(keys, map(float, xv))), validate=False)
        return c, predict_rim_lens(fast_geometry(c), with_vanishing=vp is not None, lens_guess=lens_guess[0])[:m]

    c, p = f(x)
    it = 0
    J = None
    if jacobian is not None and jacobian.get("keys") == tuple(keys):
        J = jacobian["J"]
    if J is None:
        # forward differences, once; Broyden's update afterwards
        J = np.empty((m, x.size))
        for j, k in enumerate(keys):
            xj = x.copy()
            xj[j] += _STEPS.get(k, 1e-3)
            J[:, j] = (f(xj)[1] - p) / _STEPS.get(k, 1e-3)
    for it in range(1, iterations + 1):
        r = obs - p
        if np.max(np.abs(r)) < 0.005:
            break
        dx, *_ = np.linalg.lstsq(J, r, rcond=None)
        xn = x + dx
        # keep inside physical bounds (calibration validation would refuse)
        xn = np.array([np.clip(v, -19.0, 19.0) if ("offset" in k or "rotation" in k) else max(v, 1.0)
                       for k, v in zip(keys, xn)])
        cn, pn = f(xn)
        s_ = xn - x
        if s_ @ s_ > 0:
            J = J + np.outer((pn - p) - J @ s_, s_) / (s_ @ s_)
        x, c, p = xn, cn, pn
    if jacobian is not None:
        jacobian["keys"], jacobian["J"] = tuple(keys), J
    c = calib.with_values(dict(zip(keys, map(float, x))))  # validated
    return c, obs - p, it


# ---------------------------------------------------------------------------
# 3. and 4. the body on the plane of the robot's top: alpha, robot centre
# ---------------------------------------------------------------------------

def plane_from_pixel(calib, u, v, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM):
    """Robot-frame (x, y) (mm) where the reflected rays of pixels (u, v) cut
    the horizontal plane of the robot's top (``top_below_pinhole_mm`` below
    the pinhole), by trace.mirror_rays_from_pixel.  NaN where the ray misses."""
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


def pixel_from_plane(calib, x, y, guess_uv, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
                     iterations: int = 8):
    """Pixels whose reflected rays reach robot-frame points (x, y) on the
    robot-top plane: Newton's method on :func:`plane_from_pixel` from
    ``guess_uv`` (arrays of the points' shape)."""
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


def body_on_plane(calib, outline_px, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
                  front_half_width_deg: float = 50.0) -> dict | None:
    """The body outline on the robot-top plane (robot frame, mm): the circle
    through it leaving out the front sector (``front_half_width_deg`` each
    side of the front; centre cx, cy, radius), and the front feature: the
    30-degree sector where the outline departs most from that circle, its
    weighted mean direction (``front_deg``, robot-frame degrees from +x
    towards +y) and its mean distance from the centre (``front_mm``)."""
    from catamap.util.fit2d import fit_circle_robust

    pts = np.asarray(outline_px, float)
    x, y = plane_from_pixel(calib, pts[:, 0], pts[:, 1], top_below_pinhole_mm)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 20:
        return None
    cx, cy = float(np.median(x)), float(np.median(y))
    front = 0.0
    for _ in range(3):
        phi = np.degrees(np.arctan2(y - cy, x - cx))
        keep = np.abs((phi - front + 180.0) % 360.0 - 180.0) > front_half_width_deg
        if keep.sum() < 10:
            keep[:] = True
        cx, cy, rad, inl, rms = fit_circle_robust(x[keep][::2], y[keep][::2], scale=3.0, iterations=2)
        phi = np.degrees(np.arctan2(y - cy, x - cx))
        rr = np.hypot(x - cx, y - cy)
        dep = np.abs(rr - rad)
        grid = np.arange(0.0, 360.0, 1.0)
        order = np.argsort(phi % 360.0)
        dg = np.interp(grid, (phi % 360.0)[order], dep[order], period=360.0)
        win = 30
        csum = np.convolve(np.r_[dg, dg[:win]], np.ones(win), "valid")[:360]
        k = int(np.argmax(csum))
        front = float(grid[(k + win // 2) % 360])
        # the feature's two sides: where the departure crosses half its
        # peak (fine grid, linear interpolation); the front is midway (a
        # symmetric flat or notch then gives its axis without bias)
        fine = front + np.arange(-90.0, 90.0, 0.05)
        df = np.interp(fine % 360.0, (phi % 360.0)[order], dep[order], period=360.0)
        base_d = float(np.median(dg))
        pk = int(np.argmax(np.where(np.abs(fine - front) < 30, df, -np.inf)))
        i_lo, i_hi = half_crossings(df, pk, base_d + 0.5 * (df[pk] - base_d))
        if i_lo is not None and i_hi is not None:
            f_lo, f_hi = fine[0] + 0.05 * i_lo, fine[0] + 0.05 * i_hi
            front = float(((f_lo + f_hi) / 2) % 360.0)
            # the flat (or the notch's bottom) is a straight edge square to
            # the front: the normal of a robust line through it is the
            # front's direction, and needs no centre.  The half-crossings'
            # midpoint does: the rays from the image centre leave part of a
            # notch's corners unseen, unequally when misaligned, which
            # biased it by +0.5 to 1.4 degrees on rendered knocked robots
            # (docs/features.md); it only picks the points here.
            from catamap.util.fit2d import fit_line

            hw = 0.5 * (f_hi - f_lo) + 5.0
            peak = float(df[pk])
            cand = (np.abs((phi - front + 180.0) % 360.0 - 180.0) < hw) & (np.abs(rr - rad) > 0.3 * peak)
            if cand.sum() >= 8:
                inl = cand
                p0, dl = fit_line(x[inl], y[inl])
                for _ in range(3):
                    off = (x - p0[0]) * dl[1] - (y - p0[1]) * dl[0]
                    inl = cand & (np.abs(off) < 1.5)
                    if inl.sum() < 8:
                        break
                    p0, dl = fit_line(x[inl], y[inl])
                nrm = np.array([dl[1], -dl[0]])
                if nrm @ np.array([math.cos(math.radians(front)), math.sin(math.radians(front))]) < 0:
                    nrm = -nrm
                line_deg = float(math.degrees(math.atan2(nrm[1], nrm[0])) % 360.0)
                if abs((line_deg - front + 180.0) % 360.0 - 180.0) < 10.0:   # else not a straight edge
                    front = line_deg
    near = np.abs((phi - front + 180.0) % 360.0 - 180.0) < 3.0
    front_mm = float(np.median(rr[near])) if near.any() else rad
    return {"cx": cx, "cy": cy, "radius_mm": rad, "rms_mm": rms, "front_deg": front, "front_mm": front_mm,
            "departure_mm": float(dg.max() - np.median(dg))}


def alpha_from_body(calib, outline_px, iterations: int = 4, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM):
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


def robot_in_image(calib, body_plane: dict, guess_uv, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM):
    """Image of the robot centre and heading, on the robot-top plane: the
    pixels of (0, 0) and of the front (front_mm, 0), and the image angle
    from the first to the second.  Returns (centre_px, heading_deg)."""
    gu, gv = guess_uv
    u, v = pixel_from_plane(calib, [0.0, body_plane["front_mm"]], [0.0, 0.0], ([gu, gu], [gv, gv - 5.0]),
                            top_below_pinhole_mm)
    return [float(u[0]), float(v[0])], float(image_angle_deg(u[1] - u[0], v[1] - v[0]))


# ---------------------------------------------------------------------------
# all parameters
# ---------------------------------------------------------------------------

def parameters_from_features(base, feats: Features, solve_alpha: bool = True,
                             top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM) -> tuple:
    """The ParameterSet and the calibration the features give, starting from
    ``base`` (whose other keys are kept).  Order: thin lens (reported and
    the start of mtf), the exact rim + lens (+ posts' vanishing point) solve,
    alpha from the body's front on the robot-top plane, the solve again
    (alpha moves the offsets' image), the robot centre from the body.

    Also fills ``ps.derived`` with the image positions the calibration
    implies: the lens centre (the apex's image), the robot centre and the
    heading, and the posts' angles about that lens centre."""
    ps = ParameterSet()
    rim, lens, body, posts = feats.rim, feats.lens, feats.body, feats.posts
    tl = thin_lens(rim["radius_px"], base)
    ps.derived["thin_lens"] = tl
    c = base.with_values({"mirror.apex_height_mm": float(np.clip(tl["mtf_mm"], 20.0, 1000.0))})
    jac: dict = {}
    c, res, _ = solve_rim_lens(c, rim, lens, posts=posts, jacobian=jac)
    has_front = body is not None and body.get("outline_px")
    if solve_alpha and has_front:
        al = alpha_from_body(c, body["outline_px"], top_below_pinhole_mm=top_below_pinhole_mm)
        if al is not None and math.isfinite(al[1]) and abs(al[1]) < 1.0:
            rot = list(c.camera.ccd_rotation_deg)
            c = c.with_values({"camera.ccd_rotation_deg": [al[0], rot[1], rot[2]]})
            c, res, _ = solve_rim_lens(c, rim, lens, posts=posts, jacobian=jac)
            ps.set("camera.ccd_rotation_deg[0]", al[0], "body front",
                   "alpha putting the body's front feature on the robot's +x axis (robot-top plane)",
                   base.camera.ccd_rotation_deg[0])
            ps.constraints["front angle"] = {"measured_deg": 0.0, "residual_deg": float(al[1])}
    sources = {"mirror.apex_height_mm": "rim radius", "camera.ccd_offset_mm[0]": "rim centre",
               "camera.ccd_offset_mm[1]": "rim centre", "mirror.axis_offset_mm[0]": "lens centre - rim centre",
               "mirror.axis_offset_mm[1]": "lens centre - rim centre",
               "camera.ccd_rotation_deg[1]": "posts' vanishing point", "camera.ccd_rotation_deg[2]": "posts' vanishing point"}
    vp = posts_vanishing_point(posts) if (posts and lens is not None) else None
    for key in SOLVED_KEYS + (TILT_KEYS if vp is not None else ()):
        if lens is None and key.startswith("mirror.axis_offset"):
            continue
        formula = ("thin lens start mtf = f (1 + G/B) - depth, then " if key == "mirror.apex_height_mm" else "") + \
            "Gauss-Newton: predicted rim circle, lens centre" + (", posts' vanishing point" if vp else "") + " = measured"
        ps.set(key, c.get(key), sources[key], formula, base.get(key))
    pred = predict_rim_lens(c, with_vanishing=vp is not None, lens_guess=tuple(lens["center_px"]) if lens else None)
    names = ["rim u", "rim v", "rim radius", "lens u", "lens v", "posts vanishing u", "posts vanishing v"]
    obs = [rim["center_px"][0], rim["center_px"][1], rim["radius_px"]] + (list(lens["center_px"]) if lens else [])
    if vp is not None and lens is not None:
        obs += list(vp)
    for i, o in enumerate(obs):
        ps.constraints[names[i]] = {"measured_px": float(o), "predicted_px": float(pred[i])}
    if has_front:
        bp = body_on_plane(c, body["outline_px"], top_below_pinhole_mm)
        if bp is not None and abs(bp["cx"]) < 1000 and abs(bp["cy"]) < 1000:
            ox0, oy0 = c.robot.center_offset_mm
            ox, oy = ox0 + bp["cx"], oy0 + bp["cy"]
            c = c.with_values({"robot.center_offset_mm": [ox, oy]})
            for i, val in enumerate((ox, oy)):
                ps.set(f"robot.center_offset_mm[{i}]", val, "body outline",
                       "centre of the circle through the outline on the robot-top plane (front left out)",
                       base.robot.center_offset_mm[i])
    derive_image_positions(c, feats, ps, top_below_pinhole_mm)
    return ps, c


def derive_image_positions(calib, feats: Features, ps: ParameterSet,
                           top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM) -> None:
    """Fill ``ps.derived`` with the image positions a calibration implies:
    the lens centre (the apex's image), the robot centre and heading on the
    robot-top plane (from the body outline), and the posts' angles about
    that lens centre.  Called again after a field-line fit."""
    body, posts = feats.body, feats.posts
    if body is not None and body.get("outline_px"):
        bp = body_on_plane(calib, body["outline_px"], top_below_pinhole_mm)
        if bp is not None:
            ps.derived["body_on_top_plane"] = bp
            try:
                rc, hd = robot_in_image(calib, bp, body["center_px"], top_below_pinhole_mm)
                ps.derived["robot_center_px"] = rc
                ps.derived["heading_deg"] = hd
            except Exception:  # noqa: BLE001 - a report figure, not a result
                pass
    ps.derived["lens_center_px"] = list(analysis.lens_centre_in_image(calib))
    if posts:
        from catamap.detect.posts import post_angles_about

        ps.derived["posts"] = post_angles_about(posts, ps.derived["lens_center_px"])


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
              field_model=None, top_below_pinhole_mm: float = TOP_BELOW_PINHOLE_MM,
              extra_images=(), hold_lens: bool = False) -> CalibrationResult:
    """Features, parameters, mask and map from one frame (the chapter's full
    automatic mode).  ``progress(step, fraction)`` is called between steps.
    With ``field_model``, :func:`catamap.selfcal.refine` refines the result
    (raises ImportError if that module does not exist), jointly over
    ``extra_images`` (frames of the same robot from other poses) if given,
    holding the base's focal length and radial correction with
    ``hold_lens`` (the base comes from a lens calibration)."""
    from catamap.maps.distance_map import compute_map as _compute_map

    prog = progress or (lambda step, frac: None)
    t = {}
    t0 = time.perf_counter()
    prog("features", 0.0)
    feats = find_features(image, base)
    t["features"] = (time.perf_counter() - t0) * 1000
    prog("parameters", 0.35)
    t1 = time.perf_counter()
    ps, calib = parameters_from_features(base, feats, top_below_pinhole_mm=top_below_pinhole_mm)
    t["parameters"] = (time.perf_counter() - t1) * 1000
    mask = mask_from_features(calib.image_size, features_dict(feats, ps))
    sections = []
    if field_model is not None:
        from catamap.calibrate import selfcal  # ImportError when the field-line fit is not there yet

        prog("field-line fit", 0.6)
        t2 = time.perf_counter()
        calib, section = selfcal.refine(image, calib, feats, field_model, prog, extra_images=extra_images,
                                        hold_lens=hold_lens, top_below_pinhole_mm=top_below_pinhole_mm)
        sections.append(section)
        # the image positions through the refined calibration
        derive_image_positions(calib, feats, ps, top_below_pinhole_mm)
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


# ---------------------------------------------------------------------------
# FEATURES.json through a calibration, and the report
# ---------------------------------------------------------------------------

def features_dict(feats: Features, ps: ParameterSet | None = None) -> dict:
    """The FEATURES.json document.  With a ParameterSet (from a calibration),
    ``lens.center_px`` is the mirror apex's image the calibration implies
    (the measured reflection centre kept as ``lens.reflection_center_px``),
    ``body.center_px`` and ``body.heading_deg`` are the robot centre's image
    and heading on the robot-top plane (the outline-only values kept as
    ``body.outline_center_px`` and ``body.outline_heading_deg``) and the
    posts' angles are about that lens centre."""
    d = feats.to_dict()
    if ps is None:
        d["derived_through_calibration"] = False
        return d
    dv = ps.derived
    if d.get("lens") and "lens_center_px" in dv:
        d["lens"]["reflection_center_px"] = d["lens"]["center_px"]
        d["lens"]["center_px"] = [round(float(x), 4) for x in dv["lens_center_px"]]
    if d.get("body") and "robot_center_px" in dv:
        d["body"]["outline_center_px"] = d["body"]["center_px"]
        d["body"]["outline_heading_deg"] = d["body"]["heading_deg"]
        d["body"]["center_px"] = [round(float(x), 4) for x in dv["robot_center_px"]]
        d["body"]["heading_deg"] = round(float(dv["heading_deg"]) % 360.0, 4)
    if dv.get("posts"):
        from catamap.detect.features import jsonable

        d["posts"] = jsonable(dv["posts"])
    d["derived_through_calibration"] = True
    return d


def build_report(result: CalibrationResult, image: np.ndarray, image_name: str, base_name: str):
    """The HTML report of the full automatic mode: overlay, features,
    parameters (base -> found, and from which feature), constraints,
    the map's figures and the timings."""
    from catamap.maps.distance_map import preview_rgb
    from catamap.report.html import Report
    from catamap.report.overlay import overlay

    feats = result.features
    ps = result.parameters
    rep = Report(f"catamap calibrate: {image_name}")
    rep.paragraph(f"Base calibration: {base_name}. Total time {result.timings_ms['total']:.0f} ms "
                  f"(features {result.timings_ms['features']:.0f}, parameters {result.timings_ms['parameters']:.0f}"
                  + (f", map {result.timings_ms['map']:.0f}" if "map" in result.timings_ms else "") + " ms).")
    rep.section("Features")
    rep.image(overlay(image, feats, result.mask),
              "green: rim circle (yellow dots: its edge points); cyan: lens; yellow: body outline; "
              "red: heading; magenta: posts; darkened: masked pixels")
    d = features_dict(feats, ps)
    rim = d["rim"]
    rows = [["rim centre (u, v) px", f"{rim['center_px'][0]:.2f}, {rim['center_px'][1]:.2f}"],
            ["rim radius px", f"{rim['radius_px']:.2f}"],
            ["rim inside the frame", f"{100 * rim['visible_fraction']:.0f} %"],
            ["rim edges found on", f"{100 * rim['support_fraction']:.0f} % of its visible length (rms {rim['rms_px']:.2f} px)"]]
    if d.get("lens"):
        rows.append(["lens centre (apex image) px", f"{d['lens']['center_px'][0]:.2f}, {d['lens']['center_px'][1]:.2f}"])
    if d.get("body"):
        rows.append(["robot centre (image) px", f"{d['body']['center_px'][0]:.2f}, {d['body']['center_px'][1]:.2f}"])
        rows.append(["heading (image angle)", f"{d['body']['heading_deg']:.2f} deg"])
    for i, p in enumerate(d.get("posts") or []):
        rows.append([f"post {i + 1}", f"{p['angle_deg']:.2f} deg, {p['width_deg']:.2f} deg wide"])
    rep.table(["feature", "value"], rows)
    rep.section("Parameters from the features")
    prow = []
    for k, p in ps.values.items():
        prow.append([k, p.initial if p.initial is not None else "", p.value, p.source, p.formula])
    rep.table(["key", "base", "found", "from", "how"], prow)
    tl = ps.derived.get("thin_lens")
    if tl:
        rep.paragraph(f"Thin lens (the chapter's first guess): B = 2 r su = {tl['B_mm']:.3f} mm, G = {tl['G_mm']:.1f} mm, "
                      f"G/B = {tl['magnification']:.2f}, g = f (1 + G/B) = {tl['g_mm']:.1f} mm, "
                      f"mtf = g - depth = {tl['mtf_mm']:.1f} mm (exact solve: "
                      f"{result.calib.mirror.apex_height_mm:.2f} mm).")
    crow = []
    for name, c in ps.constraints.items():
        if "measured_px" in c:
            crow.append([name, c["measured_px"], c["predicted_px"], c["measured_px"] - c["predicted_px"]])
    if crow:
        rep.paragraph("Observations that the calibration reproduces (a later fit should keep them):")
        rep.table(["observation", "measured px", "predicted px", "residual px"], crow)
    rep.paragraph("Kept from the base calibration (the image cannot give them): focal length, lens distortion, "
                  "mirror shape, mirror height hmf, ground tilt.")
    for title, html_text in result.sections:
        rep.section(title)
        rep.html(html_text)
    if result.dmap is not None:
        rep.section("Distance map")
        dm = result.dmap
        rrows = []
        for R in (1000.0, 2000.0, 3000.0, 5000.0):
            s = dm.resolution_at(R)
            rrows.append([f"{R / 1000:.0f} m", s["median"] if s["count"] else "not in view", s["count"]])
        rep.paragraph(f"{100 * dm.valid.mean():.1f} % of the pixels valid.")
        rep.table(["radius", "resolution mm/px (median)", "pixels"], rrows)
        rep.image(preview_rgb(dm), "map preview: hue by ground azimuth, rings every 0.5 m")
    return rep


def with_provenance(result: CalibrationResult, image_name: str, base_name: str):
    """The found calibration with an ``autocal`` section recording, for each
    key the image gave, its value and the feature it came from (kept
    verbatim by catamap.calib; a later fit reads it to know what to refine)."""
    import dataclasses

    c = result.calib
    extra = dict(c.extra)
    extra["autocal"] = {
        "image": image_name, "base": base_name,
        "keys": {k: {"value": round(p.value, 6), "from": p.source} for k, p in result.parameters.values.items()},
    }
    return dataclasses.replace(c, extra=extra)
