"""Radial profiles: planes resampled on a polar grid about a centre, so a
circle about that centre is a straight line and its edge a peak of the radial
derivative; and the 1-D tools that locate edges and dark runs on them.

Angles are image angles (see :mod:`catamap.util.fit2d`); radii in pixels.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike

N_RAYS = 720          # rays of the polar grid (0.5 degree apart)


def ray_angles(n_rays: int) -> np.ndarray:
    """Image angles (n_rays,) in degrees of rays centred in equal sectors."""
    return (np.arange(n_rays) + 0.5) * (360.0 / n_rays)


def polar(planes_: np.ndarray, centre: ArrayLike, radii: ArrayLike,
          angles_deg: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Sample planes on a polar grid about ``centre`` (bilinear).

    Parameters
    ----------
    planes_ : ndarray, float32, (P, H, W)
    centre : (u, v) in pixels
    radii : array_like, (n_radii,), pixels
    angles_deg : array_like, (n_angles,), image angles in degrees

    Returns
    -------
    samples : ndarray, float32, (P, n_angles, n_radii)
        Border pixels replicated outside the frame.
    inside : ndarray of bool, (n_angles, n_radii)
        True where the sample lies inside the frame.
    """
    P, H, W = planes_.shape
    a = np.radians(np.asarray(angles_deg, float))[:, None]
    r = np.asarray(radii, float)[None, :]
    mu = (centre[0] + r * np.cos(a)).astype(np.float32)
    mv = (centre[1] - r * np.sin(a)).astype(np.float32)
    inside = (mu >= 0) & (mu <= W - 1) & (mv >= 0) & (mv <= H - 1)
    out = np.stack([cv2.remap(p, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for p in planes_])
    return out, inside


def radial_derivative(samples: np.ndarray, step: float) -> np.ndarray:
    """d/dr along the last axis (central differences, 0 at both ends).

    Parameters
    ----------
    samples : ndarray, (..., n_radii)
    step : float
        Radius step of the samples in pixels.

    Returns
    -------
    ndarray, same shape, per pixel
    """
    d = np.zeros_like(samples)
    d[..., 1:-1] = (samples[..., 2:] - samples[..., :-2]) / (2 * step)
    return d


def edge_strength(d: np.ndarray, chroma_weight: float = 1.0) -> np.ndarray:
    """Edge strength from the radial derivatives of Y, Cb, Cr: |dY| plus the
    chrominance derivative's magnitude (so a colour edge of equal luminance,
    green carpet against a red robot, is seen too).

    Parameters
    ----------
    d : ndarray, (3, ...)
        Radial derivatives of Y, Cb, Cr.
    chroma_weight : float

    Returns
    -------
    ndarray, (...)
    """
    return np.abs(d[0]) + chroma_weight * np.hypot(d[1], d[2])


def subpixel_peak(s: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Parabolic interpolation of the peak of each row of ``s``.

    Parameters
    ----------
    s : ndarray, (n_rows, n)
    idx : ndarray of int, (n_rows,)
        The peak's sample per row.

    Returns
    -------
    ndarray, (n_rows,)
        The offset from ``idx`` in samples, within (-0.5, 0.5) of the
        nearest interior sample.
    """
    n = s.shape[-1]
    i = np.clip(idx, 1, n - 2)
    rows = np.arange(s.shape[0])
    a, b, c = s[rows, i - 1], s[rows, i], s[rows, i + 1]
    den = a - 2 * b + c
    off = np.where(np.abs(den) > 1e-9, 0.5 * (a - c) / np.where(den == 0, 1, den), 0.0)
    return np.clip(off, -0.5, 0.5) + (i - idx)


def _first_strong_maximum(e: np.ndarray, fraction: float, typical: bool = False) -> np.ndarray:
    """Per row, the first local maximum above ``fraction`` of the row's
    strongest (the strongest where there is none); with ``typical``, of the
    row's strongest or the rows' median strongest, whichever is less (a row
    that also crosses a much stronger edge beyond, a white line, keeps the
    first edge as strong as the others' first)."""
    top = e.max(axis=1, keepdims=True)
    seen = top[top > 0]     # rays with an edge at all (not wholly outside the frame)
    if typical and seen.size:
        top = np.minimum(top, np.median(seen))
    thr = fraction * top
    locmax = (e >= np.roll(e, 1, axis=1)) & (e >= np.roll(e, -1, axis=1)) & (e > thr)
    return np.where(locmax.any(axis=1), np.argmax(locmax, axis=1), np.argmax(e, axis=1))


def ray_edges(sm: np.ndarray, centre: ArrayLike, r0: float, r1: float, n_rays: int = N_RAYS,
              step: float = 0.5, first_fraction: float | None = None, typical: bool = False
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per ray, the radius of the strongest edge in [r0, r1] (or, with
    ``first_fraction``, of the first edge stronger than that fraction of the
    ray's strongest), sub-pixel.

    Parameters
    ----------
    sm : ndarray, float32, (3, H, W)
        Smoothed Y, Cb, Cr planes.
    centre : (u, v) in pixels
    r0, r1 : float
        Radius window in pixels.
    n_rays : int
    step : float
        Radius step in pixels.
    first_fraction : float, optional

    Returns
    -------
    angles : ndarray, (n_rays,), degrees
    radius : ndarray, (n_rays,), pixels
    strength : ndarray, (n_rays,)
    ok : ndarray of bool, (n_rays,)
        The edge is inside the frame and not at the window's ends.
    samples : ndarray, (3, n_rays, n_radii)
    """
    ang = ray_angles(n_rays)
    radii = np.arange(r0, r1 + step, step)
    s_, inside = polar(sm, centre, radii, ang)
    e = edge_strength(radial_derivative(s_, step))
    e[:, :2] = 0
    e[:, -2:] = 0
    e[~inside] = 0
    idx = np.argmax(e, axis=1) if first_fraction is None else _first_strong_maximum(e, first_fraction, typical)
    rows = np.arange(n_rays)
    peak = e[rows, idx]
    rr = radii[0] + (idx + subpixel_peak(e, idx)) * step
    ok = inside[rows, idx] & (idx > 1) & (idx < radii.size - 2)
    return ang, rr, peak, ok, s_


def half_crossings(p: np.ndarray, i: int, half: float) -> tuple[float | None, float | None]:
    """Where a profile falls to ``half`` each side of its peak.

    Parameters
    ----------
    p : ndarray, (n,)
    i : int
        The peak's sample.
    half : float
        The level, in the profile's units.

    Returns
    -------
    low, high : float or None
        Sub-sample positions (linear interpolation); None for a side that
        stays above ``half`` to the profile's end.
    """
    lo = i
    while lo > 0 and p[lo - 1] > half:
        lo -= 1
    hi = i
    while hi < p.size - 1 and p[hi + 1] > half:
        hi += 1
    fl = lo - 1 + (half - p[lo - 1]) / (p[lo] - p[lo - 1]) if lo > 0 else None
    fh = hi + (p[hi] - half) / (p[hi] - p[hi + 1]) if hi < p.size - 1 else None
    return fl, fh


def circular_median(x: np.ndarray, half: int) -> np.ndarray:
    """Running median over ``2 half + 1`` samples of a periodic signal (n,)."""
    from scipy.ndimage import median_filter  # deferred: scipy.ndimage costs 0.15 s at start-up

    return median_filter(x, size=2 * half + 1, mode="wrap")


def wide_runs(mask: np.ndarray, min_width_deg: float) -> np.ndarray:
    """The runs of a periodic boolean signal (n,) over 360 degrees that are
    wider than ``min_width_deg``; the narrower runs are dropped."""
    m = np.asarray(mask, bool)
    if not m.any() or m.all():
        return m.copy()
    start = int(np.argmin(m))          # a sample outside every run: no run wraps past it
    rolled = np.roll(m, -start)
    edges = np.flatnonzero(np.diff(np.r_[0, rolled.astype(int), 0])).reshape(-1, 2)
    keep = np.zeros(m.size, bool)
    for i0, i1 in edges:
        if (i1 - i0) * 360.0 / m.size > min_width_deg:
            keep[i0:i1] = True
    return np.roll(keep, start)

