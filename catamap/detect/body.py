"""The robot body around the lens: its outline, its centre, and the heading
from its front feature (a notch or a flat)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from catamap.detect.errors import NoMirrorError
from catamap.detect.planes import as_planes, smooth
from catamap.detect.polar import (
    N_RAYS,
    circular_median,
    edge_strength,
    radial_derivative,
    ray_angles,
    ray_edges,
    subpixel_peak,
)
from catamap.util.fit2d import fit_circle_robust, image_angle_deg


def _snap_outward_runs(sm, centre, ang, rr, n_rays):
    """Rays that jumped outward to a stronger edge beyond the body (a white
    line in poor light) take the strongest edge within 4 px of the outline's
    wide circular median instead: that median keeps the body's steps (a
    median filter preserves monotone steps) and exposes those runs."""
    med = circular_median(rr, n_rays // 72)
    out = rr > med + 4.0
    if not out.any():
        return rr
    radii = np.arange(-4.0, 4.5, 0.5)
    a_o = np.radians(ang[out])[:, None]
    ro = med[out][:, None] + radii[None, :]
    mu = (centre[0] + ro * np.cos(a_o)).astype(np.float32)
    mv = (centre[1] - ro * np.sin(a_o)).astype(np.float32)
    so = np.stack([cv2.remap(p, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for p in sm])
    eo = edge_strength(radial_derivative(so, 0.5))
    eo[:, :2] = 0
    eo[:, -2:] = 0
    io = np.argmax(eo, axis=1)
    rr[out] = med[out] + radii[0] + (io + subpixel_peak(eo, io)) * 0.5
    return rr


def _outline(sm, centre, r0, r1, n_rays, first_fraction):
    """The outline about ``centre``: per ray the first strong edge in
    [r0, r1], misses filled, a circular median over 3 rays, outward runs
    snapped back.  Returns the points u, v and their radii, each (n_rays,)."""
    ang, rr, peak, ok, _ = ray_edges(sm, centre, r0, r1, n_rays=n_rays, first_fraction=first_fraction)
    rr = np.where(ok, rr, np.nan)
    if np.isnan(rr).mean() > 0.5:
        raise NoMirrorError("no robot body found around the lens")
    fill = np.where(np.isnan(rr), np.nanmedian(rr), rr)
    rr = circular_median(fill, 1)
    rr = _snap_outward_runs(sm, centre, ang, rr, n_rays)
    a = np.radians(ang)
    return centre[0] + rr * np.cos(a), centre[1] - rr * np.sin(a), rr


def _polygon_centroid(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Centroid of the area of a closed polygon (N,) (N,)."""
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    A = cross.sum() / 2
    return float(((x + x1) * cross).sum() / (6 * A)), float(((y + y1) * cross).sum() / (6 * A))


def _front(ou, ov, cx, cy):
    """Heading (degrees) and strength (px) of the front feature: the
    30-degree sector where the outline radius departs most from its circular
    median over 90 degrees; the heading is that departure's centroid angle."""
    rb = np.hypot(ou - cx, ov - cy)
    ab = image_angle_deg(ou - cx, ov - cy)
    order = np.argsort(ab)
    grid = ray_angles(N_RAYS)
    rg = np.interp(grid, ab[order], rb[order], period=360.0)
    mag = np.abs(rg - circular_median(rg, N_RAYS // 8))
    win = N_RAYS // 12
    csum = np.convolve(np.r_[mag, mag[:win]], np.ones(win), "valid")[:N_RAYS]
    k = int(np.argmax(csum))
    sel = (np.arange(k, k + win) % N_RAYS)
    wgt = mag[sel]
    t = np.radians(grid[sel])
    heading = float(math.degrees(math.atan2((wgt * np.sin(t)).sum(), (wgt * np.cos(t)).sum())) % 360.0)
    return heading, float(mag[sel].max()), rb


def find_body(image_or_planes: np.ndarray, rim: dict, lens: dict, max_fraction: float = 0.6,
              n_rays: int = 1440, radius_range_px: tuple[float, float] | None = None,
              first_fraction: float = 0.4) -> dict:
    """The robot body's outer line around the lens, its centre, and the
    heading from its front feature.

    Per ray from the lens centre, the first strong edge (at least
    ``first_fraction`` of the ray's strongest) beyond the lens (1.3 lens
    radii) and within ``max_fraction`` of the rim radius is the body's
    outline; a circular median removes isolated misses.  A second pass runs
    from the centre of the circle through that outline (the front feature
    rejected as outliers), so the rays meet both sides of a notch alike.
    The body centre is the centroid of the outline polygon's area.  The
    front feature is where the outline departs most from its own smooth
    shape; the heading is the centroid angle of that departure.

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

    Returns
    -------
    dict
        ``center_px``, ``heading_deg``, ``outline_px`` (n_rays lists [u, v]),
        ``radius_px`` (median outline radius) and ``front_strength`` (the
        departure in px; near 0 means no front feature).

    Raises
    ------
    NoMirrorError
        When more than half the rays find no edge.
    """
    sm = smooth(as_planes(image_or_planes), 1.0)
    lc = lens["center_px"]
    r1 = max_fraction * rim["radius_px"] if radius_range_px is None else radius_range_px[1]
    centre = lc
    for _ in range(2):
        r0 = 1.3 * lens["radius_px"] + 2 + math.hypot(centre[0] - lc[0], centre[1] - lc[1])
        if radius_range_px is not None:
            r0 = radius_range_px[0]
        ou, ov, rr = _outline(sm, centre, r0, r1, n_rays, first_fraction)
        cu_, cv_, _, _, _ = fit_circle_robust(ou[::4], ov[::4], scale=2.0)
        if math.hypot(cu_ - lc[0], cv_ - lc[1]) > 0.5 * np.median(rr):
            break
        centre = (cu_, cv_)
    cx, cy = _polygon_centroid(ou, ov)
    heading, strength, rb = _front(ou, ov, cx, cy)
    return {"center_px": [cx, cy], "heading_deg": heading,
            "outline_px": [[float(p), float(q)] for p, q in zip(ou, ov)],
            "radius_px": float(np.median(rb)), "front_strength": strength}
