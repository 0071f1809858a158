"""The rim, the lens and the posts' vanishing point in the image, predicted by
a calibration and solved for the calibration keys they determine.

Thin lens (the chapter's first guess, :func:`thin_lens`): the rim's image
diameter on the sensor B = 2 r_px su, the real rim diameter G = 2 R_rim,
magnification m = G / B; with 1/f = 1/g + 1/b and G/B = g/b the
lens-to-rim-plane distance is g = f (1 + m), and mtf = g - depth, depth the
mirror's sag at the rim.

Exact rim and lens (:func:`solve_rim_lens`): the tracer's projection of the
rim circle (``analysis.rim_in_image``) and of the lens's reflection predict
the rim centre (u_r, v_r), the rim radius r and the lens centre (u_l, v_l)
for any mtf, CCD offset (dx, dz) and mirror-axis offset (mcx, mcz).
Gauss-Newton solves these five observations for those five unknowns, htf
kept (it comes from the lens calibration).  The rim centre and the lens
centre move together under a CCD offset but by different amounts under a
mirror-axis offset (the apex is 15.5 mm nearer the lens than the rim), which
is what separates the two offsets.  Posts parallel to the mirror axis add
where their images meet, which gives the sensor tilt (beta, gamma): for
posts seen directly, the vanishing point of the axis's direction; for posts
beyond the rim, seen in the mirror, the point near the axis's image where
their reflections meet, which the tilt and the mirror-axis offset move
apart from the lens centre.
"""

from __future__ import annotations

import numpy as np

from catamap.detect.posts import posts_seen
from catamap.maps import analysis
from catamap.model import project, trace
from catamap.model.calibration import Calibration
from catamap.model.geometry import CalibrationLike, Geometry
from catamap.model.project_scene import pixel_from_scene_point
from catamap.util.fit2d import fit_line, line_distance, wrap_deg

SOLVED_KEYS = ("mirror.apex_height_mm", "camera.ccd_offset_mm[0]", "camera.ccd_offset_mm[1]",
               "mirror.axis_offset_mm[0]", "mirror.axis_offset_mm[1]")
# solved too when the posts' meeting point measures them (tilt_vanishing_point: sensor tilt beta, gamma)
TILT_KEYS = ("camera.ccd_rotation_deg[1]", "camera.ccd_rotation_deg[2]")
# posts seen in the mirror stand beyond the rim at a distance the image does not give: their images'
# meeting point is predicted for lines at this many rim radii (it moves by under 0.7 px from 1.1 to 2.9)
MIRROR_POST_RADIUS_RIMS = 1.5
# the heights (mm below the apex) of the points traced on each such line: the part the mirror shows
_MIRROR_POST_SPAN_MM = (10.0, 140.0)
# finite-difference steps for the keys above (mm, degrees)
_STEPS = {"camera.ccd_rotation_deg[1]": 0.05, "camera.ccd_rotation_deg[2]": 0.05, "mirror.apex_height_mm": 0.5,
          "camera.ccd_offset_mm[0]": 0.005, "camera.ccd_offset_mm[1]": 0.005,
          "mirror.axis_offset_mm[0]": 0.1, "mirror.axis_offset_mm[1]": 0.1}
# a spin change beyond a knock's (MODEL.md: 5 degrees) is a camera mounted at a turn: the CCD
# offset and the sensor tilts, which act in the sensor's axes, are then solved anew under it
MOUNTING_SPIN_DEG = 10.0
LENS_TOP_MM = 3.0             # top of the white lens body above the pinhole



def thin_lens(rim_radius_px: float, calib: Calibration) -> dict:
    """The chapter's thin-lens first guess of mtf from the rim's image size.

    Parameters
    ----------
    rim_radius_px : float
        The rim's image radius, px.
    calib : Calibration
        Supplies the pixel pitch, the focal length, the rim radius and the
        mirror's depth.

    Returns
    -------
    dict
        ``B_mm`` = 2 r su (on the sensor), ``G_mm`` = 2 R_rim,
        ``magnification`` = G / B, ``g_mm`` = f (1 + m) (lens to rim plane),
        ``depth_mm`` and ``mtf_mm`` = g - depth.
    """
    su = float(np.mean(calib.camera.pixel_pitch_mm))
    f = calib.camera.focal_mm
    B = 2.0 * rim_radius_px * su
    G = 2.0 * calib.mirror.rim_radius_mm
    m = G / B
    g = f * (1.0 + m)
    depth = float(calib.profile().depth_mm)
    return {"B_mm": B, "G_mm": G, "magnification": m, "g_mm": g, "depth_mm": depth, "mtf_mm": g - depth}


def fast_geometry(calib: CalibrationLike) -> Geometry:
    """A Geometry for one evaluation of a fitting loop (exact lens
    correction, no polynomial fit, no cache key); a Geometry is passed on."""
    return calib if isinstance(calib, Geometry) else Geometry(calib, exact_lens=True)


def lens_image(calib: CalibrationLike, guess: tuple | None = None) -> tuple[float, float]:
    """The pixel (u, v) that sees the lens's own centre in the mirror.

    That is the pixel whose reflected ray passes through the lens axis at
    the lens top (``LENS_TOP_MM`` above the pinhole), where the white lens
    body's reflection is centred (to first order); not the apex's image
    when the mirror axis is offset (analysis.lens_centre_in_image).
    ``guess`` : a start pixel for the search.
    """
    return analysis.lens_centre_in_image(fast_geometry(calib), start=guess, lens_top_mm=LENS_TOP_MM)


def rim_circle(calib: CalibrationLike, n: int = 180) -> tuple[float, float, float]:
    """The rim circle a calibration predicts (analysis.rim_in_image with
    ``n`` points): centre u, v and radius, px."""
    r = analysis.rim_in_image(fast_geometry(calib), n)
    return r["center_px"][0], r["center_px"][1], r["radius_px"]


def predict_rim_lens(calib: CalibrationLike, n: int = 180, with_vanishing: bool = False,
                     lens_guess: tuple | None = None, mirror_posts_deg: tuple | None = None) -> np.ndarray:
    """What a calibration predicts: (5,) [rim u, rim v, rim radius, lens u,
    lens v] px, the rim by :func:`rim_circle`, the lens by
    :func:`lens_image`; ``with_vanishing`` appends [u, v] (7,) where the
    images of posts parallel to the mirror axis meet: posts seen directly
    (the vanishing point of +Y, the default), or with ``mirror_posts_deg``
    (their azimuths about the mirror axis, degrees from camera +Z towards
    +X) posts seen in the mirror (:func:`mirror_posts_meet`)."""
    g = fast_geometry(calib)
    cu, cv, r = rim_circle(g, n)
    lu, lv = lens_image(g, lens_guess)
    out = [cu, cv, r, lu, lv]
    if with_vanishing and mirror_posts_deg is not None:
        out += list(mirror_posts_meet(g, mirror_posts_deg) or (np.nan, np.nan))
    elif with_vanishing:
        pu, pv = project.pixel_from_camera_point(g, np.array([[0.0, 1e7, 0.0]]))
        out += [float(pu[0]), float(pv[0])]
    return np.array(out)


def mirror_posts_meet(calib: CalibrationLike, azimuths_deg: tuple) -> tuple[float, float] | None:
    """Where the reflections of posts beyond the rim meet in the image, (u, v) px.

    Each post is a line parallel to the mirror axis, MIRROR_POST_RADIUS_RIMS
    rim radii from it at its azimuth (degrees from camera +Z towards +X);
    points of it between _MIRROR_POST_SPAN_MM below the apex are projected
    through the mirror (``project_scene.pixel_from_scene_point``), a line is
    fitted to each post's pixels, and the lines' least-squares intersection
    is returned (as :func:`posts_vanishing_point`); None if fewer than three
    posts are seen.  A line parallel to the axis reflects within its plane
    through the axis when the pinhole is on the axis, so the point is near
    the lens centre; the pinhole's offset from the axis moves it away.
    """
    g = fast_geometry(calib)
    mcx, mcz = g.calib.mirror.axis_offset_mm
    h = g.calib.mirror.apex_height_mm
    rho = MIRROR_POST_RADIUS_RIMS * g.calib.mirror.rim_radius_mm
    ys = h - np.linspace(*_MIRROR_POST_SPAN_MM, 8)
    a = np.radians(np.asarray(azimuths_deg, float))[:, None]
    pts = np.stack(np.broadcast_arrays(mcx + rho * np.sin(a), ys[None, :], mcz + rho * np.cos(a)), -1)
    u, v, st = pixel_from_scene_point(g, pts)
    lines = [{"line_px": np.r_[fit_line(uu[ok], vv[ok])]} for uu, vv, ok in zip(u, v, st == 0) if ok.sum() >= 3]
    return posts_vanishing_point(lines)


def posts_vanishing_point(posts: list) -> tuple[float, float] | None:
    """Where the posts' centre lines meet, (u, v) px.

    Least squares over the lines' perpendicular distances: posts parallel
    to the lens axis are straight lines through the image of that axis's
    direction.  None with fewer than three refined posts (``line_px`` =
    x0, y0, dx, dy) or nearly parallel lines.
    """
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


def tilt_vanishing_point(posts: list | None, lens: dict | None) -> tuple[float, float] | None:
    """The posts' vanishing point when it measures the sensor tilt (three
    refined posts, seen directly or in the mirror, and a lens centre;
    :func:`solve_rim_lens` adds TILT_KEYS then), else None;
    :func:`posts_seen` says how they are seen."""
    if not posts or lens is None or posts_seen(posts) is None:
        return None
    return posts_vanishing_point(posts)


def posts_miss_px(posts: list, point: tuple) -> float:
    """The largest distance (px) from ``point`` to a refined post's centre
    line (how well the lines meet; bench/posts_meet.py)."""
    return max((float(line_distance(point[0], point[1], p["line_px"][:2], p["line_px"][2:]))
                for p in posts if "line_px" in p), default=0.0)


def mirror_post_azimuths(calib: CalibrationLike, posts: list) -> tuple:
    """The azimuths (degrees from camera +Z towards +X) about the mirror axis
    of posts seen in the mirror: where each post line's centre point meets
    the mirror (its reflection lies in nearly the plane through the axis)."""
    g = fast_geometry(calib)
    pts = np.array([p["line_px"][:2] for p in posts if "line_px" in p], float).reshape(-1, 2)
    st, hit, _ = trace.mirror_rays_from_pixel(g, pts[:, 0], pts[:, 1])
    mcx, mcz = g.calib.mirror.axis_offset_mm
    return tuple(float(np.degrees(np.arctan2(x - mcx, z - mcz))) for (x, _, z), s in zip(hit, st) if s == 0)


def _observations(rim: dict, lens: dict | None, posts: list | None, keys: tuple) -> tuple:
    """(observations px, the keys they determine, the posts' vanishing point or None)."""
    obs = [rim["center_px"][0], rim["center_px"][1], rim["radius_px"]]
    if lens is not None:
        obs += list(lens["center_px"])
    else:
        keys = tuple(k for k in keys if not k.startswith("mirror.axis_offset"))
    vp = tilt_vanishing_point(posts, lens)
    if vp is not None:
        obs += [vp[0], vp[1]]
        keys = tuple(keys) + TILT_KEYS
    return np.asarray(obs, float), keys, vp


def vanishing_azimuths(calib: CalibrationLike, posts: list | None) -> tuple | None:
    """``mirror_posts_deg`` for :func:`predict_rim_lens`: the posts'
    azimuths when they are seen in the mirror, else None."""
    return mirror_post_azimuths(calib, posts) if posts_seen(posts) == "mirror" else None


def _forward_jacobian(f, x: np.ndarray, p: np.ndarray, keys: tuple) -> np.ndarray:
    """(m, n) forward differences of ``f`` at ``x`` (predictions ``p``), steps by key."""
    J = np.empty((p.size, x.size))
    for j, k in enumerate(keys):
        xj = x.copy()
        xj[j] += _STEPS.get(k, 1e-3)
        J[:, j] = (f(xj)[1] - p) / _STEPS.get(k, 1e-3)
    return J


def _within_bounds(keys: tuple, x: np.ndarray) -> np.ndarray:
    """Keep a step inside the physical bounds (calibration validation would refuse)."""
    return np.array([np.clip(v, -19.0, 19.0) if ("offset" in k or "rotation" in k) else max(v, 1.0)
                     for k, v in zip(keys, x)])


def solve_rim_lens(calib: Calibration, rim: dict, lens: dict | None, keys: tuple = SOLVED_KEYS,
                   iterations: int = 6, posts: list | None = None,
                   jacobian: dict | None = None) -> tuple[Calibration, np.ndarray, int]:
    """Gauss-Newton on ``keys`` so that the predicted rim circle and lens
    centre (and the posts' vanishing point) match the measured ones.

    Parameters
    ----------
    calib : Calibration
        The start; its other keys are kept.
    rim, lens : dict
        The features (``center_px``, ``radius_px``); without a lens centre
        the mirror-axis offset is kept and the rest solved from the rim alone.
    keys : tuple of str
        Default: mtf, CCD offset, mirror-axis offset.
    posts : list of dict, optional
        Refined posts; three or more add the sensor tilt (TILT_KEYS).
    jacobian : dict, optional
        Reused (and received) between calls: forward differences once, then
        Broyden's update.

    Returns
    -------
    (Calibration, (m,) residual px, iterations used)
    """
    obs, keys, vp = _observations(rim, lens, posts, keys)
    m = obs.size
    x = np.array([float(calib.get(k)) for k in keys])
    lens_guess = tuple(lens["center_px"]) if lens is not None else None
    azimuths = vanishing_azimuths(calib, posts) if vp is not None else None

    def f(xv):
        c = calib.with_values(dict(zip(keys, map(float, xv))), validate=False)
        p = predict_rim_lens(fast_geometry(c), with_vanishing=vp is not None, lens_guess=lens_guess,
                             mirror_posts_deg=azimuths)[:m]
        # a geometry that does not show three of the posts keeps them where measured
        return c, np.where(np.isfinite(p), p, obs)

    c, p = f(x)
    it = 0
    # the CCD offset and the tilts act in the sensor's axes: a Jacobian from another spin is turned
    spin = float(calib.camera.ccd_rotation_deg[0])
    reuse = jacobian is not None and jacobian.get("keys") == tuple(keys) and \
        abs(wrap_deg(jacobian.get("spin_deg", spin) - spin)) <= MOUNTING_SPIN_DEG
    J = jacobian["J"] if reuse else None
    if J is None:
        J = _forward_jacobian(f, x, p, keys)
    for _ in range(iterations):
        it += 1
        r = obs - p
        if np.max(np.abs(r)) < 0.005:
            break
        dx, *_ = np.linalg.lstsq(J, r, rcond=None)
        xn = _within_bounds(keys, x + dx)
        cn, pn = f(xn)
        s_ = xn - x
        if s_ @ s_ > 0:
            J = J + np.outer((pn - p) - J @ s_, s_) / (s_ @ s_)
        x, c, p = xn, cn, pn
    if jacobian is not None:
        jacobian["keys"], jacobian["J"], jacobian["spin_deg"] = tuple(keys), J, spin
    c = calib.with_values(dict(zip(keys, map(float, x))))  # validated
    return c, obs - p, it
