"""The robot body around the lens: its outline, its centre, and the heading
from its front feature (a flat, a notch or a bump) when it has one."""

from __future__ import annotations

import math

import cv2
import numpy as np

from catamap.detect.errors import NoMirrorError
from catamap.detect.front import fit_front
from catamap.detect.planes import GAMMA, as_planes, smooth
from catamap.detect.polar import (
    circular_median,
    edge_strength,
    radial_derivative,
    ray_angles,
    ray_edges,
    subpixel_peak,
    wide_runs,
)
from catamap.util.fit2d import fit_circle_robust, image_angle_deg

LINEAR_WINDOW_PX = 1.5   # the edge in linear light is sought this far from the encoded one ...
MIN_STEP_GREY = 4.0      # ... where the luminance steps by at least this much (encoded grey levels)
SNAP_PX = 4.0            # a ray this far beyond the outline's running median jumped outward ...
SNAP_WIDE_DEG = 60.0     # ... the wide median's window, for runs wider than the 10-degree one sees
SNAP_MIN_STRENGTH = 0.5  # ... snapped back by it only to an edge this strong (of the body's median edge)
SEEN_FRACTION = 0.25     # a ray whose edge at the outline is weaker than this share of the rays' median
                         # does not see the body's edge: another dark object (a robot) touches the body
MIN_SEEN_FRACTION = 0.25  # with fewer rays seeing it than this, every ray counts (nothing to tell apart)
HIDDEN_MIN_WIDTH_DEG = 5.0  # a hidden run at least this wide: narrower ones are the posts crossing the outline


def _edges_near(sm, centre, ang, r_about):
    """Per ray (angles ``ang``, degrees), the strongest edge within
    SNAP_PX of ``r_about``: (radius, strength, whether it is a peak inside
    the window rather than the window's end on an edge beyond)."""
    radii = np.arange(-SNAP_PX, SNAP_PX + 0.5, 0.5)
    a_o = np.radians(ang)[:, None]
    ro = r_about[:, None] + radii[None, :]
    mu = (centre[0] + ro * np.cos(a_o)).astype(np.float32)
    mv = (centre[1] - ro * np.sin(a_o)).astype(np.float32)
    so = np.stack([cv2.remap(p, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for p in sm])
    e = edge_strength(radial_derivative(so, 0.5))
    eo = e.copy()
    eo[:, :2] = 0
    eo[:, -2:] = 0
    io = np.argmax(eo, axis=1)
    rows = np.arange(len(io))
    inner = (io >= 3) & (io <= radii.size - 4)
    here = e[rows, io]
    peak = inner & (here >= e[rows, np.maximum(io - 1, 0)]) & (here >= e[rows, np.minimum(io + 1, radii.size - 1)])
    r = r_about + radii[0] + (io + subpixel_peak(eo, io)) * 0.5
    return r, eo[rows, io], peak


def _snap_outward_runs(sm, centre, ang, rr, peak, n_rays):
    """Rays that jumped outward to a stronger edge beyond the body (a white
    line in poor light) take the strongest edge within SNAP_PX of the
    outline's circular median instead.  First against a median over 10
    degrees, which keeps the body's steps (a median filter preserves
    monotone steps) and exposes narrow runs; then against one over
    SNAP_WIDE_DEG, for runs too wide for the first (a line that runs
    beside the body), only where an edge as strong as the body's own lies
    there (a bump's rays, outward too, have none near the median); then
    the narrow pass again, for a run's remains beside a front's corner."""
    rr = _snap_narrow(sm, centre, ang, rr, n_rays)
    med = circular_median(rr, int(round(n_rays * SNAP_WIDE_DEG / 720.0)))
    out = rr > med + SNAP_PX
    if out.any():
        r_new, strength, is_peak = _edges_near(sm, centre, ang[out], med[out])
        body = float(np.nanmedian(peak[~out])) if np.isfinite(peak[~out]).any() else 0.0
        take = is_peak & (strength >= SNAP_MIN_STRENGTH * body)
        rr[np.flatnonzero(out)[take]] = r_new[take]
        # what is left of a wide run beside a front's corner is a narrow one now
        rr = _snap_narrow(sm, centre, ang, rr, n_rays)
    return rr


def _snap_narrow(sm, centre, ang, rr, n_rays):
    med = circular_median(rr, n_rays // 72)
    out = rr > med + SNAP_PX
    if out.any():
        rr = rr.copy()
        rr[out] = _edges_near(sm, centre, ang[out], med[out])[0]
    return rr


def _outline(sm, centre, r0, r1, n_rays, first_fraction, typical):
    """The outline about ``centre``: per ray the first strong edge in
    [r0, r1] (``typical``: as strong as the rays' typical strongest, see
    :func:`catamap.detect.polar.ray_edges`), misses filled, a circular
    median over 3 rays, outward runs snapped back.  Returns the points u, v
    and their radii, each (n_rays,)."""
    ang, rr, peak, ok, _ = ray_edges(sm, centre, r0, r1, n_rays=n_rays, first_fraction=first_fraction,
                                     typical=typical)
    rr = np.where(ok, rr, np.nan)
    if np.isnan(rr).mean() > 0.5:
        raise NoMirrorError("no robot body found around the lens")
    fill = np.where(np.isnan(rr), np.nanmedian(rr), rr)
    rr = circular_median(fill, 1)
    rr = _snap_outward_runs(sm, centre, ang, rr, np.where(ok, peak, np.nan), n_rays)
    return (*_points(centre, rr), rr)


def _in_linear_light(y_enc, centre, rr, gamma=GAMMA):
    """The outline's radii (n_rays,) moved to where each ray's luminance
    crosses the middle of its two sides' levels in linear light.

    The edge is found in encoded values, where the dark body's edge is
    strong; but optics blur a step in linear light, so its derivative in
    encoded values peaks towards the dark side by a part of the blur.  The
    sides' levels are medians 2 to 3 px either side of ``rr`` (``y_enc``,
    the unsmoothed encoded luminance, (H, W)); their linear mean, encoded
    again, is the level whose crossing within LINEAR_WINDOW_PX of ``rr`` is
    the edge.  Rays whose sides differ by less than MIN_STEP_GREY, or that
    cross it nowhere in the window, keep ``rr``."""
    offsets = np.arange(-3.0, 3.125, 0.125)
    a = np.radians(ray_angles(rr.size))[:, None]
    ro = rr[:, None] + offsets[None, :]
    mu = (centre[0] + ro * np.cos(a)).astype(np.float32)
    mv = (centre[1] - ro * np.sin(a)).astype(np.float32)
    prof = cv2.remap(y_enc, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    lo = np.median(prof[:, offsets <= -2.0], axis=1)
    hi = np.median(prof[:, offsets >= 2.0], axis=1)
    lin = 0.5 * ((np.clip(lo, 0, 255) / 255.0) ** gamma + (np.clip(hi, 0, 255) / 255.0) ** gamma)
    level = 255.0 * lin ** (1.0 / gamma)
    d = prof - level[:, None]
    cross = (np.sign(d[:, :-1]) != np.sign(d[:, 1:])) & (d[:, :-1] != d[:, 1:])
    mid = 0.5 * (offsets[:-1] + offsets[1:])
    cross &= np.abs(mid)[None, :] <= LINEAR_WINDOW_PX
    dist = np.where(cross, np.abs(mid)[None, :], np.inf)
    k = np.argmin(dist, axis=1)
    rows = np.arange(len(rr))
    d0, d1 = d[rows, k], d[rows, k + 1]
    t = d0 / np.where(d0 != d1, d0 - d1, 1.0)
    moved = rr + offsets[k] + t * (offsets[1] - offsets[0])
    ok = np.isfinite(dist[rows, k]) & (np.abs(hi - lo) >= MIN_STEP_GREY)
    return np.where(ok, moved, rr)


def _points(centre, rr):
    """The outline's pixels (u, v) of radii rr (n_rays,) on the rays about ``centre``."""
    a = np.radians(ray_angles(rr.size))
    return centre[0] + rr * np.cos(a), centre[1] - rr * np.sin(a)


def _seen(sm, centre, rr) -> np.ndarray:
    """Which rays (n_rays,) see the body's edge at their outline radius ``rr``:
    all but runs wider than HIDDEN_MIN_WIDTH_DEG with no edge within SNAP_PX
    at least SEEN_FRACTION as strong as the rays' median.  Where another dark
    object touches the body there is none, and the ray's outline is the
    circle's, not a measurement."""
    _, strength, _ = _edges_near(sm, centre, ray_angles(rr.size), rr)
    hidden = strength < SEEN_FRACTION * float(np.median(strength))
    if hidden.all():
        return np.ones(rr.size, bool)
    # only runs wider than a post: the posts' crossings are the posts' mask's
    hidden = wide_runs(hidden, HIDDEN_MIN_WIDTH_DEG)
    return ~hidden if hidden.mean() <= 1.0 - MIN_SEEN_FRACTION else np.ones(rr.size, bool)


def _circle_radii(centre, circle, n_rays) -> np.ndarray:
    """Radii (n_rays,) along the rays about ``centre`` to the circle (u, v, R), v down."""
    a = np.radians(ray_angles(n_rays))
    dx, dy = circle[0] - centre[0], -(circle[1] - centre[1])
    uc = np.cos(a) * dx + np.sin(a) * dy
    return uc + np.sqrt(np.maximum(circle[2] ** 2 - (dx * dx + dy * dy - uc * uc), 0.0))


def hidden_angles_deg(body: dict, centre_px) -> list:
    """Image angles (degrees) about ``centre_px`` of the outline's points
    whose rays do not see the body's edge (``outline_seen``), for a front's
    mask; [] when every ray sees it."""
    seen = body.get("outline_seen")
    if seen is None or all(seen):
        return []
    o = np.asarray(body["outline_px"], float)[~np.asarray(seen, bool)]
    return [float(a) for a in image_angle_deg(o[:, 0] - centre_px[0], o[:, 1] - centre_px[1])]


def _polygon_centroid(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Centroid of the area of a closed polygon (N,) (N,)."""
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    A = cross.sum() / 2
    return float(((x + x1) * cross).sum() / (6 * A)), float(((y + y1) * cross).sum() / (6 * A))


def front_of_outline(outline_px: np.ndarray, centre: tuple[float, float],
                     mask_deg: list | tuple = (), mask_half_width_deg: float = 3.0) -> dict:
    """The front feature of an image outline, by :func:`catamap.detect.front.fit_front`.

    Parameters
    ----------
    outline_px : (N, 2) array_like
        The outline's pixels (u, v).
    centre : (u, v)
        A centre near the body's, px; the fit's circle recentres it twice.
    mask_deg : sequence of float
        Image angles left out (the posts crossing the outline), degrees.
    mask_half_width_deg : float

    Returns
    -------
    dict
        ``center_px`` (the fitted circle's centre, the front modelled),
        ``front_found``, ``heading_deg`` (image degrees; 90, the top of the
        image, when no front is found, MODEL.md's convention at zero spin),
        ``front_kind``, ``front_strength`` (z), ``heading_sd_deg`` (None when
        not found), ``front_depth_px`` and ``circle_radius_px`` (the fitted
        circle's).
    """
    o = np.asarray(outline_px, float)
    cu, cv = float(centre[0]), float(centre[1])
    for it in range(2):
        phi = image_angle_deg(o[:, 0] - cu, o[:, 1] - cv)
        # the exact shape once, last: it fits the centre itself
        fr = fit_front(phi, np.hypot(o[:, 0] - cu, o[:, 1] - cv), mask_deg, mask_half_width_deg, n_harmonics=1,
                       refine=it == 1)
        # r(phi) = R + a cos(phi) + b sin(phi): the centre is off by (a, b), v up
        cu, cv = cu + fr["base"][1], cv - fr["base"][2]
    found = fr["front_found"]
    return {"center_px": [cu, cv], "front_found": found,
            "heading_deg": fr["heading_deg"] if found else 90.0,
            "heading_source": "front" if found else "none found: the top of the image (MODEL.md)",
            "front_kind": fr["front_kind"], "front_strength": fr["front_strength"],
            "front_runner_up_strength": fr["runner_up_strength"],
            "heading_sd_deg": fr["heading_sd_deg"], "front_depth_px": fr["depth"] if found else 0.0,
            "circle_radius_px": fr["base"][0]}


def find_body(image_or_planes: np.ndarray, rim: dict, lens: dict, max_fraction: float = 0.6,
              n_rays: int = 1440, radius_range_px: tuple[float, float] | None = None,
              first_fraction: float = 0.4, mask_deg: list | tuple = (),
              edge_gamma: float | None = None) -> dict:
    """The robot body's outer line around the lens, its centre, and the
    heading from its front feature.

    Per ray from the lens centre, the first strong edge (``first_fraction``
    of the ray's strongest, or of the rays' median strongest if less; in the
    dark blob's search, ``radius_range_px``, of the ray's own) beyond the
    lens (1.3 lens radii) and within ``max_fraction`` of the rim radius is
    the body's outline; a circular median removes isolated misses.  A second pass runs
    from the centre of the circle through that outline (the front feature
    rejected as outliers), so the rays meet both sides of a notch alike.
    The front is a flat, notch or bump template fitted with a smooth base
    (:func:`catamap.detect.front.fit_front`), taken only when significant
    against the base alone; the body centre is the base circle's centre.

    Parameters
    ----------
    image_or_planes : ndarray
        uint8 image (H, W, 3) or (H, W), or float32 planes (3, H, W).
    rim, lens : dict
        ``center_px`` and ``radius_px`` of each, in pixels.
    max_fraction : float
        Outer search radius as a fraction of the rim radius.
    n_rays : int
        Rays of the outline (0.25 degree apart by default: the front
        feature's sides are located to a fraction of that).
    radius_range_px : (r0, r1) in pixels, optional
        Replaces the search's radius window.
    first_fraction : float
        The share of the ray's (or the rays' typical) strongest edge that its first edge must have.
    mask_deg : sequence of float
        Image angles of posts crossing the outline, left out of the front's fit.
    edge_gamma : float, optional
        The encoding's exponent of ``image_or_planes`` (encoded values):
        each ray's edge, found in them, is then located in linear light
        through it (:func:`_in_linear_light`).  None keeps the edges found.

    Returns
    -------
    dict
        :func:`front_of_outline`'s keys (``center_px``, ``front_found``,
        ``heading_deg``, ``front_kind``, ``front_strength``,
        ``heading_sd_deg``, ...), ``outline_px`` (n_rays lists [u, v], the
        edges in linear light when ``edge_gamma`` is given),
        ``mask_outline_px`` (the same rays' edges in ``image_or_planes``, for
        the mask), ``outline_seen`` (n_rays bools: False on runs of rays that
        see no edge of the body, another dark object against it; the outline
        there is the circle through the rest, left out of the front's fit)
        and ``radius_px`` (the outline's median radius about its area's centroid).

    Raises
    ------
    NoMirrorError
        When more than half the rays find no edge.
    """
    sm = smooth(as_planes(image_or_planes), 1.0)
    y_enc = None if edge_gamma is None else np.ascontiguousarray(as_planes(image_or_planes)[0])
    lc = lens["center_px"]
    r1 = max_fraction * rim["radius_px"] if radius_range_px is None else radius_range_px[1]
    centre = lc
    for _ in range(2):
        r0 = 1.3 * lens["radius_px"] + 2 + math.hypot(centre[0] - lc[0], centre[1] - lc[1])
        if radius_range_px is not None:
            r0 = radius_range_px[0]
        # around a white lens a ray may also cross a white line beyond the body: the typical bar
        ou, ov, rr = _outline(sm, centre, r0, r1, n_rays, first_fraction, typical=radius_range_px is None)
        ray_centre = centre
        seen = _seen(sm, centre, rr)
        cu_, cv_, rad_, _, _ = fit_circle_robust(ou[seen][::4], ov[seen][::4], scale=2.0)
        if math.hypot(cu_ - lc[0], cv_ - lc[1]) > 0.5 * np.median(rr):
            break
        centre = (cu_, cv_)
    return _body_record(ray_centre, rr, seen, (cu_, cv_, rad_), y_enc, edge_gamma, mask_deg)


def _body_record(ray_centre, rr, seen, circle, y_enc, edge_gamma, mask_deg) -> dict:
    """find_body's dict from the outline's radii ``rr`` on the rays about
    ``ray_centre``, which rays see the body and the circle (u, v, R) through
    those that do."""
    if not seen.all():
        # the hidden rays' outline: the circle through the seen ones (for the mask), not measured
        rr = np.where(seen, rr, _circle_radii(ray_centre, circle, rr.size))
    ou, ov = _points(ray_centre, rr)
    # the geometry (front, centre) from the edges in linear light; the mask keeps the encoded outline
    lu, lv = (ou, ov) if y_enc is None else _points(ray_centre, _in_linear_light(y_enc, ray_centre, rr, edge_gamma))
    lu, lv = np.where(seen, lu, ou), np.where(seen, lv, ov)
    centre = circle[:2]
    outline = {"outline_px": [[float(p), float(q)] for p, q in zip(lu, lv)], "outline_seen": [bool(x) for x in seen]}
    fr = front_of_outline(np.c_[lu, lv], centre, list(mask_deg) + hidden_angles_deg(outline, centre))
    fr.update(outline)
    fr["mask_outline_px"] = [[float(p), float(q)] for p, q in zip(ou, ov)]
    # the posts' search starts beyond this radius (about the area's centroid, as it was measured with)
    pcx, pcy = _polygon_centroid(ou, ov)
    fr["radius_px"] = float(np.median(np.hypot(ou - pcx, ov - pcy)))
    return fr
