"""The mirror's support posts: radial dark sectors between the body and the
rim, found coarsely on the angular profile and refined to sub-pixel edge
lines and a top."""

from __future__ import annotations

import warnings

import cv2
import numpy as np
from numpy.typing import ArrayLike

from catamap.detect.planes import as_planes
from catamap.detect.polar import circular_median, half_crossings, polar, ray_angles
from catamap.util.fit2d import fit_line, image_angle_deg, line_distance

# posts whose tops are found on the mirror (seen directly, not in the mirror) for their lines' meeting point to be
# the image of the axis's direction
MIN_POST_TOPS = 2


def _angle_gap_deg(a: float, b: float) -> float:
    """Signed difference a - b of two angles in degrees, in [-180, 180)."""
    return (a - b + 180.0) % 360.0 - 180.0


def _dark_runs(hot: np.ndarray, prof: np.ndarray, n_bins: int) -> list[dict]:
    """Angular runs of ``hot`` bins (circular) as posts: the middle and width
    between the half-depth crossings of ``prof`` (linear interpolation)."""
    if not hot.any() or hot.all():
        return []
    start = int(np.argmin(hot))  # a cold bin: rotate so no run wraps
    h = np.roll(hot, -start)
    p = np.roll(prof, -start)
    edges = np.flatnonzero(np.diff(np.r_[0, h.astype(int), 0]))
    runs = edges.reshape(-1, 2)
    posts = []
    step = 360.0 / n_bins
    for i0, i1 in runs:
        if i1 - i0 < 2:
            continue
        depth = float(np.max(p[i0:i1]))
        fl, fh = half_crossings(p, int(np.argmax(p[i0:i1])) + i0, 0.5 * depth)
        fl = -0.5 if fl is None else fl            # a run reaching the profile's end
        fh = n_bins - 0.5 if fh is None else fh
        # bin k covers [k, k+1) * step; crossing positions are bin centres
        a0 = (fl + 0.5 + start) * step
        a1 = (fh + 0.5 + start) * step
        posts.append({"angle_deg": float(((a0 + a1) / 2) % 360.0), "width_deg": float(a1 - a0),
                      "depth": depth})
    return posts


def _darkening(pl, c, radii, n_bins):
    """Per ray and radius, how much darker than its ring's circular median
    over 40 degrees the luminance is: (n_bins, n_radii), NaN outside the frame."""
    s_, inside = polar(pl[:1], c, radii, ray_angles(n_bins))
    Y = np.where(inside, s_[0], np.nan)
    with np.errstate(all="ignore"):
        ring_med = np.nanmedian(Y, axis=0)
    half = n_bins // 18
    base = np.stack([circular_median(np.where(np.isnan(Y[:, j]), ring_med[j], Y[:, j]), half)
                     for j in range(radii.size)], axis=1)
    return base - Y


def _cut_rays(dark, radii, R, thr):
    """A ray the frame cuts short of 0.9 rim radii sees a post only from its
    top (about 0.4 of the rim radius on the reference robot) outward: it is
    judged on its in-frame radii beyond 0.45 rim radii.  Returns the cut
    flags, and per ray the median darkening there and its fraction over
    half the threshold."""
    with np.errstate(invalid="ignore"):
        outer = radii >= 0.45 * R
        fin = np.isfinite(dark)
        cut = ~fin[:, radii >= 0.9 * R].any(axis=1) & (fin[:, outer].sum(axis=1) >= 8)
        d_out = np.where(outer[None, :] & cut[:, None], dark, np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)   # the rays that are not cut: all NaN
            prof_out = np.nan_to_num(np.nanmedian(d_out, axis=1))
        frac_out = np.sum(d_out > 0.5 * thr, axis=1) / np.maximum(1, np.sum(np.isfinite(d_out), axis=1))
    return cut, prof_out, frac_out


def _add_cut_posts(posts, cut, prof, prof_out, frac_out, thr, n_bins):
    """Posts the whole-ray test missed because the frame cuts them: their
    runs on the cut rays' outer radii, where they do not overlap one."""
    hot_cut = cut & (prof_out > thr) & (frac_out > 0.6)
    for q in _dark_runs(hot_cut, np.where(cut, np.maximum(prof, prof_out), prof), n_bins):
        if all(abs(_angle_gap_deg(q["angle_deg"], o["angle_deg"])) > 0.5 * (q["width_deg"] + o["width_deg"])
               for o in posts):
            posts.append(q)


def find_posts(image_or_planes: np.ndarray, rim: dict, inner_radius_px: float, n_bins: int = 1440,
               max_posts: int = 3) -> list[dict]:
    """The mirror's support posts, coarsely.

    The luminance is sampled on ``n_bins`` rays from the rim centre between
    ``inner_radius_px`` (at least 0.15 rim radii) and 0.95 of the rim
    radius; per ray, the median over radius of the darkening is its profile.
    A post is an angular run darker than the surrounding ground (the ring's
    circular median over 40 degrees) by more than 6 robust sigma and 15 grey
    levels, on at least 60 % of its radii; its edges are where the darkening
    crosses half its depth, with linear interpolation.

    Parameters
    ----------
    image_or_planes : ndarray
        uint8 image (H, W, 3) or (H, W), or float32 planes (P, H, W) (Y first).
    rim : dict
        ``center_px`` and ``radius_px`` in pixels.
    inner_radius_px : float
    n_bins : int
        Rays (angular bins).
    max_posts : int

    Returns
    -------
    list of dict
        Up to ``max_posts`` posts, the strongest, sorted by angle:
        ``angle_deg`` (the run's middle), ``width_deg`` and ``depth`` (grey
        levels).
    """
    pl = as_planes(image_or_planes)
    R = rim["radius_px"]
    radii = np.linspace(max(inner_radius_px, 0.15 * R), 0.95 * R, 48)
    dark = _darkening(pl, rim["center_px"], radii, n_bins)
    with np.errstate(all="ignore"):
        prof = np.nanmedian(dark, axis=1)
    prof = np.nan_to_num(prof)
    sig = 1.4826 * np.median(np.abs(prof - np.median(prof))) + 0.5
    thr = max(6 * sig, 15.0)
    with np.errstate(invalid="ignore"):
        # of the radii inside the frame (a post may leave it)
        frac = np.sum(dark > 0.5 * thr, axis=1) / np.maximum(1, np.sum(np.isfinite(dark), axis=1))
    cut, prof_out, frac_out = _cut_rays(dark, radii, R, thr)
    posts = _dark_runs((prof > thr) & (frac > 0.6), prof, n_bins)
    if len(posts) < max_posts:
        _add_cut_posts(posts, cut, prof, prof_out, frac_out, thr, n_bins)
    posts.sort(key=lambda q: -q["depth"] * q["width_deg"])
    posts = posts[:max_posts]
    posts.sort(key=lambda q: q["angle_deg"])
    return posts


def _cross_sections(Y, c, radii, angs):
    """Per radius inside the frame, the post's cross-section: its two
    half-depth crossings (angles), the ground level (median of the outer
    fifths) and the dark level; rows (radius, left, right, ground, dark)."""
    s_, inside = polar(Y[None], c, radii, angs)
    prof = s_[0].T  # (radii, angles)
    n = angs.size
    k = n // 5
    rows = []
    for j in range(radii.size):
        if not inside[:, j].all():
            continue
        p = prof[j]
        base = float(np.median(np.r_[p[:k], p[-k:]]))
        dark = base - p
        i = int(np.argmax(dark))
        depth = dark[i]
        if depth < 10:
            continue
        fl, fh = half_crossings(dark, i, 0.5 * depth)
        if fl is None or fh is None:
            continue
        al = np.interp(fl, np.arange(n), angs)
        ah = np.interp(fh, np.arange(n), angs)
        rows.append((radii[j], al, ah, base, base - depth))
    return rows


def _polar_point(c, r, a):
    t = np.radians(a)
    return c[0] + r * np.cos(t), c[1] - r * np.sin(t)


def _top_along(Y, p0, d, t_start, t_stop, half_w, thr):
    """Walking inward along the centre line from ``t_start``, where the post
    ends (the first sample brighter than ``thr``, interpolated), moved back
    out by ``half_w`` (the centre of its rounded end): (t, found)."""
    ts = t_start - np.arange(0.0, t_stop, 0.25)
    su = (p0[0] + ts * d[0]).astype(np.float32)[None]
    sv = (p0[1] + ts * d[1]).astype(np.float32)[None]
    yl = cv2.remap(Y, su, sv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
    bright = np.flatnonzero(yl > thr)
    if not bright.size:
        return t_start, False
    b = int(bright[0])
    # interpolate the crossing between samples b-1 (dark) and b (bright)
    f = (thr - yl[b - 1]) / (yl[b] - yl[b - 1]) if b > 0 else 0.0
    t_end = ts[max(b - 1, 0)] - 0.25 * f
    return t_end + half_w, True


def _angle_and_width(top, d, half_w, centre) -> tuple[float, float]:
    """A post's image angle (degrees) about ``centre``, and the angle between
    its two edges at its top (``half_w`` px each side across direction ``d``)."""
    perp = np.r_[-d[1], d[0]]
    e1, e2 = top + half_w * perp, top - half_w * perp
    ang = float(image_angle_deg(top[0] - centre[0], top[1] - centre[1]))
    a1 = image_angle_deg(e1[0] - centre[0], e1[1] - centre[1])
    a2 = image_angle_deg(e2[0] - centre[0], e2[1] - centre[1])
    return ang, float(abs(_angle_gap_deg(a1, a2)))


def _line_inliers(u: np.ndarray, v: np.ndarray, rounds: int = 2) -> np.ndarray:
    """(N,) bool: the cross-sections' centre points that lie on one line.

    A section where something else crosses the post (a field line beside
    the end of a post seen in the mirror, the ground beyond its end) gives a
    centre point off the post; it is dropped when its distance from the
    total least-squares line is beyond 3 robust sigma (and 0.5 px), and the
    line fitted again."""
    keep = np.ones(u.size, bool)
    for _ in range(rounds):
        r = line_distance(u, v, *fit_line(u[keep], v[keep]))
        new = r <= max(0.5, 3.0 * 1.4826 * float(np.median(r[keep])))
        if new.sum() < 6 or (new == keep).all():
            break
        keep = new
    return keep


def _line(p, d) -> list[float]:
    return [float(p[0]), float(p[1]), float(d[0]), float(d[1])]


def refine_post(Y: np.ndarray, rim: dict, post: dict, inner_radius_px: float,
                lens_center: ArrayLike | None = None) -> dict | None:
    """A post's centre line, edges and top, sub-pixel.

    Cross-sections at 40 radii between ``inner_radius_px`` and 0.9 of the rim
    radius (about the rim centre): per radius, the ground level (median of
    the cross-section's outer fifths), the darkening, and its half-depth
    crossings (linear interpolation) give the left and right edges; the
    centre points and both edges are fitted with lines (a vertical post is
    a straight line in the image).  The post's top (where it meets the
    mirror) is found along the centre line going inward, not past the body
    (a top that touches it has no bright gap): the first point that is no
    longer dark, moved back out by the post's half width (the centre of its
    rounded end).

    Parameters
    ----------
    Y : ndarray, float32, (H, W)
        Smoothed luminance.
    rim : dict
        ``center_px`` and ``radius_px`` in pixels.
    post : dict
        A coarse post (:func:`find_posts`): ``angle_deg``, ``width_deg``.
    inner_radius_px : float
    lens_center : (u, v) in pixels, optional
        The centre of ``angle_deg`` (default the rim centre).

    Returns
    -------
    dict or None
        ``angle_deg`` (the top's image angle about ``lens_center``),
        ``width_deg`` (between the two edges there), ``top_px``,
        ``top_found``, ``half_width_px``, ``line_px``, ``left_edge_px``,
        ``right_edge_px`` (each [u, v, du, dv], unit direction outward),
        ``ground_level``, ``dark_level`` and ``depth``; None for a post too
        faint.
    """
    c = rim["center_px"]
    half = post["width_deg"] / 2 + 3.0
    angs = post["angle_deg"] + np.linspace(-half, half, 361)
    rows = _cross_sections(Y, c, np.linspace(inner_radius_px, 0.9 * rim["radius_px"], 40), angs)
    if len(rows) < 6:
        return None
    rr, al, ah, base, darkv = map(np.asarray, zip(*rows))
    lu, lv = _polar_point(c, rr, al)
    hu, hv = _polar_point(c, rr, ah)
    mu, mv = (lu + hu) / 2, (lv + hv) / 2
    keep = _line_inliers(mu, mv)
    rr, lu, lv, hu, hv, mu, mv, base, darkv = (a[keep] for a in (rr, lu, lv, hu, hv, mu, mv, base, darkv))
    p0, d = fit_line(mu, mv)        # d points outward
    pl0, dl = fit_line(lu, lv)
    ph0, dh = fit_line(hu, hv)
    half_w = 0.5 * float(np.median(np.hypot(hu - lu, hv - lv)[:5]))
    ground = float(np.median(base))
    level = float(np.median(darkv))
    tq = (np.r_[mu[0], mv[0]] - p0) @ d
    t_top, top_found = _top_along(Y, p0, d, tq, max(1.0, rr[0] - 0.9 * inner_radius_px), half_w,
                                  0.5 * (ground + level))
    top = p0 + t_top * d
    ang, width = _angle_and_width(top, d, half_w, lens_center if lens_center is not None else c)
    return {"angle_deg": ang, "width_deg": width, "top_px": [float(top[0]), float(top[1])],
            "top_found": top_found, "half_width_px": half_w, "line_px": _line(p0, d),
            "left_edge_px": _line(pl0, dl), "right_edge_px": _line(ph0, dh),
            "ground_level": ground, "dark_level": level, "depth": post.get("depth", ground - level)}


def posts_seen(posts: list | None) -> str | None:
    """How the refined posts are seen: "direct" with MIN_POST_TOPS or more
    of their tops found on the mirror, "mirror" with none, else None.

    Posts that stand between the lens and the mirror are seen directly and
    end on the mirror; their lines meet at the image of the axis's
    direction.  Posts beyond the rim are seen only in the mirror and run to
    the body with no top on it; their reflections meet near the lens
    centre (``rim_lens.mirror_posts_meet``).  One top found is neither."""
    if not posts:
        return None
    tops = sum(bool(p.get("top_found")) for p in posts)
    return "direct" if tops >= MIN_POST_TOPS else ("mirror" if tops == 0 else None)


def post_angles_about(posts: list[dict], centre: ArrayLike) -> list[dict]:
    """The posts with ``angle_deg`` and ``width_deg`` recomputed about another
    centre (e.g. the lens centre a calibration gives).

    Parameters
    ----------
    posts : list of dict
        Posts as :func:`refine_post` returns them (coarse ones are copied
        unchanged).
    centre : (u, v) in pixels

    Returns
    -------
    list of dict, copies
    """
    out = []
    for p in posts:
        q = dict(p)
        if "top_px" in p:
            q["angle_deg"], q["width_deg"] = _angle_and_width(np.asarray(p["top_px"]), np.asarray(p["line_px"][2:]),
                                                              p["half_width_px"], centre)
        out.append(q)
    return out
