"""Features of an omnidirectional frame: the mirror rim, the lens centre, the
robot body and its heading, the mirror's support posts, and the mask of the
pixels that real-time analysis must ignore.

Every feature is found on *radial profiles*: the image (luminance Y and the
chrominance Cb, Cr) is resampled on a polar grid about a centre, so a circle
about that centre becomes a straight line and its edge a peak of the radial
derivative.  Angles are image angles (degrees counter-clockwise from the
image's +u axis as displayed with v down: ``atan2(-(v - vc), u - uc)``, in
[0, 360)); pixels are (u, v) = (column, row), centres at whole numbers.

Public functions::

    find_features(image, calib=None)  -> Features (all of them, JSON-ready)
    find_rim(image, guess=None)       -> dict  centre, radius, ellipse, points
    find_lens(image, rim)             -> dict  centre, radius
    find_body(image, rim, lens)       -> dict  centre, heading, outline
    find_posts(image, rim, body)      -> list of dict  angle, width
    mask_from_features(size, feats)   -> (H, W) uint8, 1 usable / 0 ignore
    overlay(image, feats)             -> (H, W, 3) uint8 RGB drawing

A frame that shows no mirror raises :class:`NoMirrorError` (an InputError).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from catamap.util.fileio import InputError

N_RAYS = 720          # rays of the polar grid (0.5 degree apart)
N_SECTORS = 6         # independent angular sectors of the rim search (the chapter's six)


class NoMirrorError(InputError):
    """The frame shows no mirror rim (blank, a chessboard, noise, ...)."""


# ---------------------------------------------------------------------------
# Image planes and polar sampling
# ---------------------------------------------------------------------------

GAMMA = 2.2           # camera encoding undone before edges are located


def _linear_lut(gamma: float) -> np.ndarray:
    return (255.0 * (np.arange(256) / 255.0) ** gamma).astype(np.float32)


def planes(image: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """Luminance and chrominance planes, float32 (3, H, W): Y, Cb, Cr in
    grey levels (BT.601), from an RGB (H, W, 3) or grey (H, W) uint8 image.

    The camera's gamma encoding is undone first (value -> 255 (value/255)^gamma):
    optics blur edges in linear light, so a blurred step's half-way point,
    and its derivative's peak, lie at the true edge only in linear values;
    in encoded values the peak moves towards the dark side (0.2 px on the
    rendered rim)."""
    img = np.asarray(image)
    lut = _linear_lut(gamma) if gamma != 1.0 else np.arange(256, dtype=np.float32)
    if img.ndim == 2:
        y = lut[img] if img.dtype == np.uint8 else img.astype(np.float32)
        z = np.zeros_like(y)
        return np.stack([y, z, z])
    if img.ndim != 3 or img.shape[2] < 3:
        raise InputError(f"expected an RGB or grey image, got an array of shape {img.shape}")
    f = lut[img[..., :3]] if img.dtype == np.uint8 else img[..., :3].astype(np.float32)
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    y = 0.299 * r + 0.587 * g + 0.114 * b
    return np.stack([y, 0.564 * (b - y), 0.713 * (r - y)])


def smooth(planes_: np.ndarray, sigma: float = 1.0) -> np.ndarray:
    import cv2

    return np.stack([cv2.GaussianBlur(p, (0, 0), sigma) for p in planes_])


def image_angle_deg(du, dv):
    """Image angle (degrees, [0, 360)) of offsets (du, dv) with v down."""
    return np.degrees(np.arctan2(-np.asarray(dv, float), np.asarray(du, float))) % 360.0


def polar(planes_: np.ndarray, centre, radii, angles_deg) -> tuple[np.ndarray, np.ndarray]:
    """Sample planes on a polar grid about ``centre`` (bilinear).

    Returns the samples (P, n_angles, n_radii) and a boolean (n_angles,
    n_radii) that is True where the sample lies inside the frame."""
    import cv2

    P, H, W = planes_.shape
    a = np.radians(np.asarray(angles_deg, float))[:, None]
    r = np.asarray(radii, float)[None, :]
    mu = (centre[0] + r * np.cos(a)).astype(np.float32)
    mv = (centre[1] - r * np.sin(a)).astype(np.float32)
    inside = (mu >= 0) & (mu <= W - 1) & (mv >= 0) & (mv <= H - 1)
    out = np.stack([cv2.remap(p, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for p in planes_])
    return out, inside


def radial_derivative(samples: np.ndarray, step: float) -> np.ndarray:
    """d/dr of each plane along the last axis (central differences), per px."""
    d = np.zeros_like(samples)
    d[..., 1:-1] = (samples[..., 2:] - samples[..., :-2]) / (2 * step)
    return d


def edge_strength(d: np.ndarray, chroma_weight: float = 1.0) -> np.ndarray:
    """Edge strength from the radial derivatives of Y, Cb, Cr: |dY| plus the
    chrominance derivative's magnitude (so a colour edge of equal luminance,
    green carpet against a red robot, is seen too)."""
    return np.abs(d[0]) + chroma_weight * np.hypot(d[1], d[2])


def subpixel_peak(s: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Parabolic interpolation of the peak of rows of ``s`` at ``idx``:
    the offset in samples, in (-0.5, 0.5)."""
    n = s.shape[-1]
    i = np.clip(idx, 1, n - 2)
    rows = np.arange(s.shape[0])
    a, b, c = s[rows, i - 1], s[rows, i], s[rows, i + 1]
    den = a - 2 * b + c
    off = np.where(np.abs(den) > 1e-9, 0.5 * (a - c) / np.where(den == 0, 1, den), 0.0)
    return np.clip(off, -0.5, 0.5) + (i - idx)


# ---------------------------------------------------------------------------
# Circle and ellipse fits
# ---------------------------------------------------------------------------

def ransac_circle(u, v, tol_px: float, trials: int = 600, seed: int = 0):
    """The circle through three of the points that has the most points
    within ``tol_px`` (fixed seed: the result is repeatable)."""
    rng = np.random.default_rng(seed)
    n = u.size
    i = rng.integers(0, n, size=(trials, 3))
    x1, y1, x2, y2, x3, y3 = u[i[:, 0]], v[i[:, 0]], u[i[:, 1]], v[i[:, 1]], u[i[:, 2]], v[i[:, 2]]
    d = 2 * (x1 * (y2 - y3) + x2 * (y3 - y1) + x3 * (y1 - y2))
    ok = np.abs(d) > 1e-6
    d = np.where(ok, d, 1.0)
    s1, s2, s3 = x1 ** 2 + y1 ** 2, x2 ** 2 + y2 ** 2, x3 ** 2 + y3 ** 2
    cu = (s1 * (y2 - y3) + s2 * (y3 - y1) + s3 * (y1 - y2)) / d
    cv = (s1 * (x3 - x2) + s2 * (x1 - x3) + s3 * (x2 - x1)) / d
    r = np.hypot(x1 - cu, y1 - cv)
    res = np.abs(np.hypot(u[None, :] - cu[:, None], v[None, :] - cv[:, None]) - r[:, None])
    score = np.where(ok, (res < tol_px).sum(axis=1), -1)
    k = int(np.argmax(score))
    return float(cu[k]), float(cv[k]), float(r[k])


def fit_circle_robust(u, v, scale: float = 0.7, iterations: int = 4, ransac_px: float = 0.0):
    """Geometric circle fit with a Huber loss after an algebraic start, and
    rejection of points farther than max(1.5 px, 3 robust sigma).

    With ``ransac_px``, the start is :func:`ransac_circle` instead (for
    edge points with many outliers).  Returns (cu, cv, r, inlier boolean
    array, rms residual px)."""
    from scipy.optimize import least_squares

    from catamap.maps.analysis import fit_circle

    u = np.asarray(u, float)
    v = np.asarray(v, float)
    keep = np.ones(u.size, bool)
    if ransac_px:
        cu, cv, r = ransac_circle(u, v, ransac_px)
    else:
        cu, cv, r = fit_circle(u, v)
    for _ in range(iterations):
        res = np.hypot(u - cu, v - cv) - r
        sig = 1.4826 * np.median(np.abs(res[keep] - np.median(res[keep])))
        keep = np.abs(res) < max(1.5, 3.0 * sig)
        if keep.sum() < 8:
            break
        sol = least_squares(lambda p: np.hypot(u[keep] - p[0], v[keep] - p[1]) - p[2],
                            (cu, cv, r), loss="huber", f_scale=scale)
        cu, cv, r = sol.x
    res = np.hypot(u - cu, v - cv) - r
    rms = float(np.sqrt(np.mean(res[keep] ** 2))) if keep.any() else math.inf
    return float(cu), float(cv), float(abs(r)), keep, rms


def fit_ellipse(u, v):
    """Ellipse through points (OpenCV's least squares): ``center_px``,
    ``semi_axes_px`` [a, b] with a >= b, and ``angle_deg``, the image angle
    of the a axis (counter-clockwise from +u as displayed, in [0, 180));
    None with fewer than 20 points."""
    import cv2

    if len(u) < 20:
        return None
    (eu, ev), (w, h), ang = cv2.fitEllipse(np.c_[u, v].astype(np.float32))
    if w >= h:
        a, b, th = 0.5 * w, 0.5 * h, ang
    else:
        a, b, th = 0.5 * h, 0.5 * w, ang + 90.0
    # OpenCV's angle turns +u towards +v (clockwise as displayed)
    return {"center_px": [float(eu), float(ev)], "semi_axes_px": [float(a), float(b)],
            "angle_deg": float((-th) % 180.0)}


# ---------------------------------------------------------------------------
# Mirror rim
# ---------------------------------------------------------------------------

def dark_threshold(Y: np.ndarray) -> float:
    """Grey level below which a pixel counts as the dark mount around the
    mirror: a quarter of the way from the darkest pixels (2nd percentile) to
    the median (of encoded values)."""
    lo, med = np.percentile(Y[::2, ::2], [2, 50])
    return float(lo + (med - lo) / 4)


def guess_rim(Y: np.ndarray) -> tuple[float, float, float]:
    """A first rim circle from the image alone: the mirror's interior is
    brighter than the dark mount around it.  With a threshold between the
    darkest pixels and the median (a third of the way up), each ray from the
    bright region's centroid ends at its outermost bright pixel; the rays
    that end inside the frame (not at its border) are fitted with a robust
    circle.  When the mirror fills the frame, the frame's centre and
    half-diagonal."""
    import cv2

    H, W = Y.shape
    fallback = ((W - 1) / 2, (H - 1) / 2, 0.5 * math.hypot(W, H))
    yb = cv2.GaussianBlur(Y, (0, 0), 2)
    t = dark_threshold(yb)
    bright = yb > t
    if bright.mean() < 0.05 or float(np.percentile(yb, 50)) < 2 * t:
        return fallback
    vv, uu = np.nonzero(bright)
    c = (float(uu.mean()), float(vv.mean()))
    radii = np.arange(0, math.hypot(W, H), 1.0)
    ang = np.arange(360) + 0.5
    s_, inside = polar(yb[None].astype(np.float32), c, radii, ang)
    b = (s_[0] > t) & inside
    last = np.where(b.any(axis=1), b.shape[1] - 1 - np.argmax(b[:, ::-1], axis=1), 0)
    n_in = inside.sum(axis=1)  # samples before the ray leaves the frame
    ok = (last > 5) & (last < n_in - 3)
    if ok.sum() < 20:
        return fallback
    a = np.radians(ang[ok])
    pu = c[0] + radii[last[ok]] * np.cos(a)
    pv = c[1] - radii[last[ok]] * np.sin(a)
    cu, cv, r, _, _ = fit_circle_robust(pu, pv, scale=3.0, iterations=4)
    if not (0 <= cu < W and 0 <= cv < H) or r > 2 * math.hypot(W, H) or r < 0.1 * min(W, H):
        return fallback
    return cu, cv, r


def find_rim(image_or_planes, guess=None, windows=None, n_rays: int = N_RAYS, planes_enc=None) -> dict:
    """The mirror's outer rim: the chapter's radial-derivative search, then
    better.

    From a first circle (``guess`` = (u, v, r) px, e.g. from the calibration's
    ``analysis.rim_in_image``; else :func:`guess_rim`), every ray of the
    polar grid looks for the strongest edge of luminance and chrominance
    within a window about the current circle; sub-pixel positions by
    parabolic interpolation; rays whose edge leaves the frame are dropped
    (the rim of the reference robot is cut at the top and bottom).  The
    first, wide search takes the edge beyond which the ray stays dark (the
    mount), in encoded values ``planes_enc`` if given; the narrow ones use
    linear values (see :func:`planes`).  The rim
    is then fitted (robust geometric circle) and the search repeated with a
    narrower window, three times as in the chapter.  Edge points are
    rejected when weak, or off the fit by more than 3 robust sigma; the six
    angular sectors each must keep edges for the rim to count as seen.

    Returns ``center_px``, ``radius_px``, ``visible_fraction`` (of the fitted
    circle inside the frame), ``support_fraction`` (of the in-frame rays
    with an inlier edge), ``rms_px``, ``ellipse`` (or None), ``sectors``
    (inliers per sector) and the inlier edge points ``u``, ``v``.

    Raises NoMirrorError when no consistent rim is found.
    """
    pl = image_or_planes if (isinstance(image_or_planes, np.ndarray) and image_or_planes.ndim == 3
                             and image_or_planes.shape[0] == 3 and image_or_planes.dtype == np.float32) \
        else planes(image_or_planes)
    P, H, W = pl.shape
    Y = pl[0]
    if float(Y.std()) < 2.0:
        raise NoMirrorError("no mirror in the image: it is blank (no contrast)")
    # the wide search and the checks in encoded values (a dark mount against
    # a dim mirror is a weak edge in linear light), the narrow ones in linear
    pe = planes_enc if planes_enc is not None else pl
    Ye = pe[0]
    cu, cv, r = guess if guess is not None else guess_rim(Ye)
    dark_t = dark_threshold(Ye)
    sm_lin = smooth(pl, 1.0)
    sm_enc = smooth(pe, 1.0) if planes_enc is not None else sm_lin
    ang = (np.arange(n_rays) + 0.5) * (360.0 / n_rays)
    step = 0.5
    if windows is None:
        windows = (max(25.0, 0.12 * r), 8.0, 4.0) if guess is not None else (max(40.0, 0.35 * r), 12.0, 5.0, 3.0)
    pts = None
    for w in windows:
        first = w == windows[0]
        sm = sm_enc if first else sm_lin
        radii = np.arange(max(2.0, r - w), r + w + step, step)
        s_, inside = polar(sm, (cu, cv), radii, ang)
        d = radial_derivative(s_, step)
        e = edge_strength(d)
        e[:, :2] = 0
        e[:, -2:] = 0
        # a sample that leaves the frame belongs to no edge; a ray whose edge
        # region touches the frame border is dropped below
        e[~inside] = 0
        if first:
            # noise level: the median edge strength over the wide window
            noise = float(np.median(e[inside])) if inside.any() else 0.0
            # wide search: the rim is the edge beyond which the ray stays
            # dark (the mount) to the end of the window or the frame; inner
            # field lines may be stronger, and a bright far wall may lie
            # between a dark ring of the scene and the rim
            yr = np.where(inside, s_[0], -np.inf)
            beyond = np.maximum.accumulate(yr[:, ::-1], axis=1)[:, ::-1]
            beyond = np.r_["1", beyond[:, 3:], np.full((n_rays, 3), -np.inf)]
            dark_after = (beyond < dark_t) & np.r_["1", inside[:, 3:], np.zeros((n_rays, 3), bool)]
            ed = np.where(dark_after, e, 0)
            if np.sum(ed.max(axis=1) > 0) >= 24:
                e = ed
            idx = np.argmax(e, axis=1)
        else:
            idx = np.argmax(e, axis=1)
        peak = e[np.arange(n_rays), idx]
        off = subpixel_peak(e, idx)
        rr = radii[0] + (idx + off) * step
        lo = np.clip(idx - 3, 0, radii.size - 1)
        hi = np.clip(idx + 3, 0, radii.size - 1)
        ok = inside[np.arange(n_rays), lo] & inside[np.arange(n_rays), hi] & (idx > 1) & (idx < radii.size - 2)
        if first:
            ok &= peak > max(1.5 * noise, 0.5)
        else:
            ok &= peak > 0
        if ok.any():
            ok &= peak > 0.25 * np.median(peak[ok])
        if ok.sum() < 12:
            raise NoMirrorError("no mirror rim found in the image (no consistent circular edge)")
        a = np.radians(ang)
        pu = cu + rr * np.cos(a)
        pv = cv - rr * np.sin(a)
        ncu, ncv, nr, keep, rms = fit_circle_robust(pu[ok], pv[ok], ransac_px=2.0 if first else 0.0)
        inl = np.zeros(n_rays, bool)
        inl[np.flatnonzero(ok)[keep]] = True
        pts = (pu, pv, inl, ok, peak, noise)
        cu, cv, r = ncu, ncv, nr
        if not (np.isfinite(r) and r > 0.05 * min(W, H) and r < 3 * math.hypot(W, H)):
            raise NoMirrorError("no mirror rim found in the image (the edge points fit no circle)")
    pu, pv, inl, ok, peak, noise = pts
    # rays of the final circle that are inside the frame
    a = np.radians(ang)
    fu = cu + r * np.cos(a)
    fv = cv - r * np.sin(a)
    in_frame = (fu >= 1) & (fu <= W - 2) & (fv >= 1) & (fv <= H - 2)
    sector = (ang // (360.0 / N_SECTORS)).astype(int)
    sectors = [int(np.sum(inl & (sector == k))) for k in range(N_SECTORS)]
    seen_sectors = [k for k in range(N_SECTORS) if np.any(in_frame & (sector == k))]
    support = float(min(1.0, inl.sum() / max(1, in_frame.sum())))
    res = np.hypot(pu[inl] - cu, pv[inl] - cv) - r
    rms = float(np.sqrt(np.mean(res ** 2)))
    # contrast across the circle: a rim separates the mirror from its mount
    # on (nearly) every ray with the same sign; a chessboard or noise does not
    band = np.array([-6.0, -4.0, 4.0, 6.0])
    s_, ins2 = polar(sm_enc[:1], (cu, cv), r + band, ang)
    con = s_[0, :, :2].mean(axis=1) - s_[0, :, 2:].mean(axis=1)
    good = in_frame & ins2.all(axis=1)
    sign_agree = float(max(np.mean(con[good] > 0), np.mean(con[good] < 0))) if good.any() else 0.0
    # edge strength at the final circle, in encoded values, against the noise
    s_, ins3 = polar(sm_enc, (cu, cv), r + np.arange(-4.0, 4.5, 0.5), ang)
    e3 = edge_strength(radial_derivative(s_, 0.5))[:, 1:-1].max(axis=1)
    strength = float(np.median(e3[inl]) / max(noise, 1e-6)) if inl.any() else 0.0
    seen_ok = sum(1 for k in seen_sectors if sectors[k] >= 3)
    # (the edge strength is reported, not tested: a dim rim against a black
    # mount, as on the carpet frame, is weak beside bright scene edges)
    if support < 0.45 or rms > 1.5 or sign_agree < 0.75 or seen_ok < min(3, len(seen_sectors)):
        raise NoMirrorError(
            "no mirror rim found in the image: the best circle "
            f"(centre ({cu:.0f}, {cv:.0f}) px, radius {r:.0f} px) has edges on {100 * support:.0f} % of its "
            f"visible length (need 45 %), residual {rms:.2f} px (need <= 1.5), the same contrast on "
            f"{100 * sign_agree:.0f} % (need 75 %), {seen_ok} of {len(seen_sectors)} visible sectors with "
            f"edges (need {min(3, len(seen_sectors))})")
    ell = fit_ellipse(pu[inl], pv[inl]) if inl.sum() >= 40 else None
    return {"center_px": [cu, cv], "radius_px": r, "visible_fraction": float(in_frame.mean()),
            "support_fraction": support, "rms_px": rms, "contrast_agreement": sign_agree,
            "edge_snr": strength, "ellipse": ell, "sectors": sectors,
            "u": pu[inl], "v": pv[inl]}


# ---------------------------------------------------------------------------
# Lens centre
# ---------------------------------------------------------------------------

def _ray_edges(sm, centre, r0, r1, n_rays=N_RAYS, step=0.5, first_fraction=None):
    """Per ray, the radius of the strongest edge in [r0, r1] (or, with
    ``first_fraction``, the first edge stronger than that fraction of the
    ray's strongest), sub-pixel; with its strength and an in-frame flag."""
    ang = (np.arange(n_rays) + 0.5) * (360.0 / n_rays)
    radii = np.arange(r0, r1 + step, step)
    s_, inside = polar(sm, centre, radii, ang)
    e = edge_strength(radial_derivative(s_, step))
    e[:, :2] = 0
    e[:, -2:] = 0
    e[~inside] = 0
    if first_fraction is None:
        idx = np.argmax(e, axis=1)
    else:
        # first local maximum above the threshold
        thr = first_fraction * e.max(axis=1, keepdims=True)
        locmax = (e >= np.roll(e, 1, axis=1)) & (e >= np.roll(e, -1, axis=1)) & (e > thr)
        idx = np.where(locmax.any(axis=1), np.argmax(locmax, axis=1), np.argmax(e, axis=1))
    rows = np.arange(n_rays)
    peak = e[rows, idx]
    rr = radii[0] + (idx + subpixel_peak(e, idx)) * step
    ok = inside[rows, idx] & (idx > 1) & (idx < radii.size - 2)
    return ang, rr, peak, ok, s_


def find_lens(image_or_planes, rim: dict, max_fraction: float = 0.3) -> dict:
    """The lens centre: the camera's lens body seen at the mirror's centre
    (painted white on the chapter's robot; the dark camera hole on others).

    Radial profiles from the rim centre find, per ray, the strongest edge
    within ``max_fraction`` of the rim radius; a robust circle through them
    gives a new centre, and the search is repeated twice about it with a
    window of +-25 % of the radius.  Returns ``center_px``, ``radius_px``,
    ``rms_px`` and ``support_fraction``."""
    pl = image_or_planes if (isinstance(image_or_planes, np.ndarray) and image_or_planes.ndim == 3
                             and image_or_planes.dtype == np.float32) else planes(image_or_planes)
    sm = smooth(pl, 1.0)
    c = tuple(rim["center_px"])
    R = rim["radius_px"]
    r0, r1 = 3.0, max_fraction * R
    cu, cv, r = c[0], c[1], None
    keep = None
    for it in range(3):
        # the first pass tries the strongest edge per ray and the first
        # strong one, and keeps the better circle: a field line running up
        # to the robot's body (the robot standing on it) gives an edge as
        # strong as the lens's within the window, farther out
        best = None
        for first in ((None, 0.5) if it == 0 else (None,)):
            ang, rr, peak, ok, _ = _ray_edges(sm, (cu, cv), r0, r1, n_rays=360, first_fraction=first)
            ok &= peak > 0.3 * np.median(peak[ok]) if ok.any() else ok
            if ok.sum() < 20:
                continue
            a = np.radians(ang)
            pu, pv = cu + rr * np.cos(a), cv - rr * np.sin(a)
            fit = fit_circle_robust(pu[ok], pv[ok])
            score = fit[4] / max(float(fit[3].mean()), 1e-3)   # rms over support
            if best is None or score < best[0]:
                best = (score, fit)
        if best is None:
            raise NoMirrorError("no lens found at the mirror's centre")
        cu, cv, r, keep, rms = best[1]
        r0, r1 = max(2.0, 0.75 * r), 1.25 * r + 2
    return {"center_px": [cu, cv], "radius_px": r, "rms_px": rms,
            "support_fraction": float(keep.mean()) if keep is not None else 0.0}


# ---------------------------------------------------------------------------
# Robot body and heading
# ---------------------------------------------------------------------------

def _circular_median(x: np.ndarray, half: int) -> np.ndarray:
    from scipy.ndimage import median_filter

    return median_filter(x, size=2 * half + 1, mode="wrap")


def lens_is_bright(planes_enc: np.ndarray, lens: dict) -> bool:
    """Whether the lens blob is brighter than its surroundings (the white lens
    body of the chapter's robot) rather than darker (a camera hole, or the
    robot's own dark top filling the mirror's centre)."""
    c, r = lens["center_px"], lens["radius_px"]
    s_in, ok_in = polar(planes_enc[:1], c, np.linspace(0.1 * r, 0.6 * r, 6), np.arange(0, 360, 10.0))
    s_out, ok_out = polar(planes_enc[:1], c, np.linspace(1.2 * r, 1.6 * r, 6), np.arange(0, 360, 10.0))
    return float(np.median(s_in[0][ok_in])) > float(np.median(s_out[0][ok_out]))


def find_body(image_or_planes, rim: dict, lens: dict, max_fraction: float = 0.6, n_rays: int = 1440,
              radius_range_px=None, first_fraction: float = 0.4) -> dict:
    """The robot body's outer line around the lens, its centre, and the
    heading from its front feature.

    Per ray from the lens centre, the first strong edge (at least 40 % of the
    ray's strongest) beyond the lens (1.3 lens radii) and within
    ``max_fraction`` of the rim radius is the body's outline; a circular
    median over 5 degrees removes isolated misses.  The body centre is the
    centroid of the outline polygon's area.  The front feature is where the
    outline departs most from its own smooth shape: the outline radius
    about the centre, minus its circular median over 90 degrees, is largest
    in magnitude over a compact sector; the heading is the centroid angle of
    that departure.  Returns ``center_px``, ``heading_deg``, ``outline_px``
    (list of [u, v]), ``radius_px`` (median outline radius) and
    ``front_strength`` (the departure in px; near 0 means no front feature).
    The outline has one point per ray (``n_rays``, 0.25 degree apart by
    default: the front feature's sides are located to a fraction of that).
    """
    pl = image_or_planes if (isinstance(image_or_planes, np.ndarray) and image_or_planes.ndim == 3
                             and image_or_planes.dtype == np.float32) else planes(image_or_planes)
    sm = smooth(pl, 1.0)
    lc = lens["center_px"]
    r1 = max_fraction * rim["radius_px"]
    # two passes: from the lens centre, then from the centre of the circle
    # through that outline (the front feature rejected as outliers), so the
    # rays meet both sides of a notch alike
    if radius_range_px is not None:
        r1 = radius_range_px[1]
    centre = lc
    for _ in range(2):
        r0 = 1.3 * lens["radius_px"] + 2 + math.hypot(centre[0] - lc[0], centre[1] - lc[1])
        if radius_range_px is not None:
            r0 = radius_range_px[0]
        ang, rr, peak, ok, _ = _ray_edges(sm, centre, r0, r1, n_rays=n_rays, first_fraction=first_fraction)
        rr = np.where(ok, rr, np.nan)
        if np.isnan(rr).mean() > 0.5:
            raise NoMirrorError("no robot body found around the lens")
        fill = np.where(np.isnan(rr), np.nanmedian(rr), rr)
        rr = _circular_median(fill, 1)
        # rays that jumped outward to a stronger edge beyond the body (a
        # white line in poor light): a wide circular median keeps the body's
        # steps (a median filter preserves monotone steps) and exposes those
        # runs; they take the strongest edge within 4 px of it instead
        med = _circular_median(rr, n_rays // 72)
        out = rr > med + 4.0
        if out.any():
            ang_o = ang[out]
            radii = np.arange(-4.0, 4.5, 0.5)
            a_o = np.radians(ang_o)[:, None]
            ro = med[out][:, None] + radii[None, :]
            import cv2

            mu = (centre[0] + ro * np.cos(a_o)).astype(np.float32)
            mv = (centre[1] - ro * np.sin(a_o)).astype(np.float32)
            so = np.stack([cv2.remap(p, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for p in sm])
            eo = edge_strength(radial_derivative(so, 0.5))
            eo[:, :2] = 0
            eo[:, -2:] = 0
            io = np.argmax(eo, axis=1)
            rr[out] = med[out] + radii[0] + (io + subpixel_peak(eo, io)) * 0.5
        a = np.radians(ang)
        ou, ov = centre[0] + rr * np.cos(a), centre[1] - rr * np.sin(a)
        cu_, cv_, _, _, _ = fit_circle_robust(ou[::4], ov[::4], scale=2.0)
        if math.hypot(cu_ - lc[0], cv_ - lc[1]) > 0.5 * np.median(rr):
            break
        centre = (cu_, cv_)
    # polygon area centroid
    x, y = ou, ov
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    A = cross.sum() / 2
    cx = float(((x + x1) * cross).sum() / (6 * A))
    cy = float(((y + y1) * cross).sum() / (6 * A))
    # outline radius about the body centre, and its departure from smooth
    rb = np.hypot(ou - cx, ov - cy)
    ab = image_angle_deg(ou - cx, ov - cy)
    order = np.argsort(ab)
    grid = (np.arange(N_RAYS) + 0.5) * (360.0 / N_RAYS)
    rg = np.interp(grid, ab[order], rb[order], period=360.0)
    dep = rg - _circular_median(rg, N_RAYS // 8)
    mag = np.abs(dep)
    # the front feature: the 30-degree sector of largest departure
    win = N_RAYS // 12
    csum = np.convolve(np.r_[mag, mag[:win]], np.ones(win), "valid")[:N_RAYS]
    k = int(np.argmax(csum))
    sel = (np.arange(k, k + win) % N_RAYS)
    wgt = mag[sel]
    t = np.radians(grid[sel])
    heading = float(math.degrees(math.atan2((wgt * np.sin(t)).sum(), (wgt * np.cos(t)).sum())) % 360.0)
    return {"center_px": [cx, cy], "heading_deg": heading,
            "outline_px": [[float(p), float(q)] for p, q in zip(ou, ov)],
            "radius_px": float(np.median(rb)), "front_strength": float(mag[sel].max())}


# ---------------------------------------------------------------------------
# Posts
# ---------------------------------------------------------------------------

def find_posts(image_or_planes, rim: dict, inner_radius_px: float, n_bins: int = 1440,
               max_posts: int = 3) -> list[dict]:
    """The mirror's support posts: radial dark sectors between the body and
    the rim.

    The luminance is sampled on ``n_bins`` rays from the rim centre between
    ``inner_radius_px`` and 0.95 of the rim radius; per ray, the median over
    radius is its profile.  A post is an angular run darker than the
    surrounding ground (the profile's circular median over 40 degrees) by
    more than 6 robust sigma and 15 grey levels, on at least 60 % of its
    radii; its edges are where the darkening crosses half its depth, with
    linear interpolation.  Returns up to ``max_posts`` posts, strongest
    first then sorted by angle: ``angle_deg`` (the run's middle),
    ``width_deg`` and ``depth`` (grey levels)."""
    pl = image_or_planes if (isinstance(image_or_planes, np.ndarray) and image_or_planes.ndim == 3
                             and image_or_planes.dtype == np.float32) else planes(image_or_planes)
    c = rim["center_px"]
    R = rim["radius_px"]
    r0 = max(inner_radius_px, 0.15 * R)
    radii = np.linspace(r0, 0.95 * R, 48)
    ang = (np.arange(n_bins) + 0.5) * (360.0 / n_bins)
    s_, inside = polar(pl[:1], c, radii, ang)
    Y = np.where(inside, s_[0], np.nan)
    # per radius: the darkening relative to the ring's circular median
    with np.errstate(all="ignore"):
        ring_med = np.nanmedian(Y, axis=0)
    half = n_bins // 18
    base = np.stack([_circular_median(np.where(np.isnan(Y[:, j]), ring_med[j], Y[:, j]), half)
                     for j in range(radii.size)], axis=1)
    dark = base - Y
    with np.errstate(all="ignore"):
        prof = np.nanmedian(dark, axis=1)
    prof = np.nan_to_num(prof)
    sig = 1.4826 * np.median(np.abs(prof - np.median(prof))) + 0.5
    thr = max(6 * sig, 15.0)
    with np.errstate(invalid="ignore"):
        # of the radii inside the frame (a post may leave it)
        frac = np.sum(dark > 0.5 * thr, axis=1) / np.maximum(1, np.sum(np.isfinite(dark), axis=1))
        # a ray the frame cuts short of 0.9 rim radii sees a post only from
        # its top (about 0.4 of the rim radius on the reference robot)
        # outward: judge it on its in-frame radii beyond 0.45 rim radii
        outer = radii >= 0.45 * R
        fin = np.isfinite(dark)
        cut = ~fin[:, radii >= 0.9 * R].any(axis=1) & (fin[:, outer].sum(axis=1) >= 8)
        d_out = np.where(outer[None, :] & cut[:, None], dark, np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)   # the rays that are not cut: all NaN
            prof_out = np.nan_to_num(np.nanmedian(d_out, axis=1))
        frac_out = np.sum(d_out > 0.5 * thr, axis=1) / np.maximum(1, np.sum(np.isfinite(d_out), axis=1))
    hot = (prof > thr) & (frac > 0.6)
    posts = _dark_runs(hot, prof, n_bins)
    if len(posts) < max_posts:
        # posts the whole-ray test missed because the frame cuts them: their
        # runs on the cut rays' outer radii, where they do not overlap one
        hot_cut = cut & (prof_out > thr) & (frac_out > 0.6)
        for q in _dark_runs(hot_cut, np.where(cut, np.maximum(prof, prof_out), prof), n_bins):
            if all(abs((q["angle_deg"] - o["angle_deg"] + 180.0) % 360.0 - 180.0) > 0.5 * (q["width_deg"] + o["width_deg"])
                   for o in posts):
                posts.append(q)
    posts.sort(key=lambda q: -q["depth"] * q["width_deg"])
    posts = posts[:max_posts]
    posts.sort(key=lambda q: q["angle_deg"])
    return posts


def half_crossings(p: np.ndarray, i: int, half: float):
    """Sub-sample positions, each side of the peak ``p[i]``, where the
    profile ``p`` falls to ``half`` (linear interpolation); None for a side
    that stays above it to the profile's end."""
    lo = i
    while lo > 0 and p[lo - 1] > half:
        lo -= 1
    hi = i
    while hi < p.size - 1 and p[hi + 1] > half:
        hi += 1
    fl = lo - 1 + (half - p[lo - 1]) / (p[lo] - p[lo - 1]) if lo > 0 else None
    fh = hi + (p[hi] - half) / (p[hi] - p[hi + 1]) if hi < p.size - 1 else None
    return fl, fh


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


def _fit_line(u, v):
    """Total least-squares line: (point, unit direction), direction pointing
    from the first towards the last point."""
    P = np.c_[u, v]
    c = P.mean(axis=0)
    _, _, vt = np.linalg.svd(P - c, full_matrices=False)
    d = vt[0]
    if (P[-1] - P[0]) @ d < 0:
        d = -d
    return c, d


def refine_post(Y: np.ndarray, rim: dict, post: dict, inner_radius_px: float, lens_center=None) -> dict | None:
    """A post's centre line, edges and top, sub-pixel.

    Cross-sections at 40 radii between ``inner_radius_px`` and 0.9 of the rim
    radius (about the rim centre): per radius, the ground level (median of
    the cross-section's outer fifths), the darkening, and its half-depth
    crossings (linear interpolation) give the left and right edges; the
    centre points and both edges are fitted with lines (a vertical post is
    a straight line in the image).  The post's top (where it meets the
    mirror) is found along the centre line going inward: the first point
    that is no longer dark, moved back out by the post's half width (the
    centre of its rounded end).  ``angle_deg`` is the top's image angle
    about ``lens_center`` (default the rim centre), ``width_deg`` the angle
    between the two edges there.  Returns None for a post too faint."""
    c = rim["center_px"]
    R = rim["radius_px"]
    a0, w0 = post["angle_deg"], post["width_deg"]
    radii = np.linspace(inner_radius_px, 0.9 * R, 40)
    half = w0 / 2 + 3.0
    angs = a0 + np.linspace(-half, half, 361)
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
    if len(rows) < 6:
        return None
    rr, al, ah, base, darkv = map(np.asarray, zip(*rows))

    def pt(r, a):
        t = np.radians(a)
        return c[0] + r * np.cos(t), c[1] - r * np.sin(t)

    lu, lv = pt(rr, al)
    hu, hv = pt(rr, ah)
    mu, mv = (lu + hu) / 2, (lv + hv) / 2
    p0, d = _fit_line(mu, mv)        # d points outward
    pl0, dl = _fit_line(lu, lv)
    ph0, dh = _fit_line(hu, hv)
    half_w = 0.5 * float(np.median(np.hypot(hu - lu, hv - lv)[:5]))
    # the top: walk inward along the centre line from the innermost section
    ground = float(np.median(base))
    level = float(np.median(darkv))
    thr = 0.5 * (ground + level)
    tq = (np.r_[mu[0], mv[0]] - p0) @ d
    # (not past the body: a top that touches it has no bright gap)
    ts = tq - np.arange(0.0, max(1.0, rr[0] - 0.9 * inner_radius_px), 0.25)
    su = (p0[0] + ts * d[0]).astype(np.float32)[None]
    sv = (p0[1] + ts * d[1]).astype(np.float32)[None]
    import cv2

    yl = cv2.remap(Y, su, sv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
    bright = np.flatnonzero(yl > thr)
    if bright.size:
        b = int(bright[0])
        # interpolate the crossing between samples b-1 (dark) and b (bright)
        f = (thr - yl[b - 1]) / (yl[b] - yl[b - 1]) if b > 0 else 0.0
        t_end = ts[max(b - 1, 0)] - 0.25 * f
        t_top = t_end + half_w
        top_found = True
    else:
        t_top = tq
        top_found = False
    top = p0 + t_top * d
    lc = lens_center if lens_center is not None else c
    perp = np.r_[-d[1], d[0]]
    e1, e2 = top + half_w * perp, top - half_w * perp
    ang = float(image_angle_deg(top[0] - lc[0], top[1] - lc[1]))
    a1 = image_angle_deg(e1[0] - lc[0], e1[1] - lc[1])
    a2 = image_angle_deg(e2[0] - lc[0], e2[1] - lc[1])
    width = float(abs((a1 - a2 + 180.0) % 360.0 - 180.0))
    return {"angle_deg": ang, "width_deg": width, "top_px": [float(top[0]), float(top[1])],
            "top_found": top_found, "half_width_px": half_w,
            "line_px": [float(p0[0]), float(p0[1]), float(d[0]), float(d[1])],
            "left_edge_px": [float(pl0[0]), float(pl0[1]), float(dl[0]), float(dl[1])],
            "right_edge_px": [float(ph0[0]), float(ph0[1]), float(dh[0]), float(dh[1])],
            "ground_level": ground, "dark_level": level, "depth": post.get("depth", ground - level)}


def post_angles_about(posts: list, centre) -> list:
    """The posts with ``angle_deg`` and ``width_deg`` recomputed about another
    centre (e.g. the lens centre a calibration gives)."""
    out = []
    for p in posts:
        q = dict(p)
        if "top_px" in p:
            top = np.asarray(p["top_px"])
            d = np.asarray(p["line_px"][2:])
            perp = np.r_[-d[1], d[0]] * p["half_width_px"]
            q["angle_deg"] = float(image_angle_deg(top[0] - centre[0], top[1] - centre[1]))
            a1 = image_angle_deg(top[0] + perp[0] - centre[0], top[1] + perp[1] - centre[1])
            a2 = image_angle_deg(top[0] - perp[0] - centre[0], top[1] - perp[1] - centre[1])
            q["width_deg"] = float(abs((a1 - a2 + 180.0) % 360.0 - 180.0))
        out.append(q)
    return out


# ---------------------------------------------------------------------------
# Mask
# ---------------------------------------------------------------------------

def mask_from_features(size, feats: dict, rim_margin_px: float = 0.0, post_margin_deg: float = 0.5,
                       body_margin_px: float = 0.0) -> np.ndarray:
    """The usable-pixel mask (H, W) uint8: 1 usable, 0 ignore.

    0 outside the rim circle (less ``rim_margin_px``), inside the lens circle
    and the body outline (plus ``body_margin_px``), and on the posts: the
    strip between each refined post's edge lines from its round top outward
    (a post not refined: its sector, widened by ``post_margin_deg``)."""
    import cv2

    W, H = size
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float32)
    rim = feats["rim"]
    cu, cv = rim["center_px"]
    inside = np.hypot(uu - cu, vv - cv) <= rim["radius_px"] - rim_margin_px
    m = inside.astype(np.uint8)
    lens = feats.get("lens")
    if lens:
        lu, lv = lens["center_px"]
        m[np.hypot(uu - lu, vv - lv) <= lens["radius_px"] + body_margin_px] = 0
    body = feats.get("body")
    if body and body.get("outline_px"):
        poly = np.round(np.asarray(body["outline_px"], float) * 16).astype(np.int32)
        cv2.fillPoly(m, [poly], 0, lineType=cv2.LINE_8, shift=4)
        if body_margin_px > 0:
            cv2.polylines(m, [poly], True, 0, thickness=max(1, int(round(2 * body_margin_px))), shift=4)
    posts = feats.get("posts") or []
    ang = None
    for p in posts:
        if "left_edge_px" in p and "top_px" in p:
            # the strip between the post's two edge lines, from its top out
            # past the rim, and the round end at the top
            top = np.asarray(p["top_px"], float)
            far = 2.0 * rim["radius_px"]
            corners = []
            for key, sgn in (("left_edge_px", 1), ("right_edge_px", -1)):
                x0, y0, dx, dy = p[key]
                q0 = np.array([x0, y0])
                d = np.array([dx, dy])
                t0 = (top - q0) @ d
                corners.append((q0 + t0 * d, q0 + (t0 + far) * d))
            poly = np.array([corners[0][0], corners[0][1], corners[1][1], corners[1][0]])
            cv2.fillPoly(m, [np.round(poly * 16).astype(np.int32)], 0, lineType=cv2.LINE_8, shift=4)
            cv2.circle(m, (int(round(top[0] * 16)), int(round(top[1] * 16))),
                       int(round(p["half_width_px"] * 16)), 0, -1, cv2.LINE_8, 4)
        else:
            if ang is None:
                ang = image_angle_deg(uu - cu, vv - cv)
            d = (ang - p["angle_deg"] + 180.0) % 360.0 - 180.0
            m[np.abs(d) <= p["width_deg"] / 2 + post_margin_deg] = 0
    return m


# ---------------------------------------------------------------------------
# All together
# ---------------------------------------------------------------------------

@dataclass
class Features:
    """Everything found in one frame, in the FEATURES.json layout."""

    image_size_px: tuple[int, int]
    rim: dict
    lens: dict
    body: dict | None
    posts: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        rim = {k: self.rim[k] for k in ("center_px", "radius_px", "visible_fraction", "support_fraction",
                                        "rms_px", "ellipse", "sectors")}
        out = {"image_size_px": [int(self.image_size_px[0]), int(self.image_size_px[1])],
               "angle_convention": "image degrees counter-clockwise from +u as displayed (v down), [0, 360)",
               "rim": rim, "lens": dict(self.lens)}
        out["body"] = dict(self.body) if self.body else None
        out["posts"] = [dict(p) for p in self.posts]
        out["notes"] = list(self.notes)
        return _jsonable(out)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(round(float(x), 4))
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


def rim_guess_from_calib(calib, size) -> tuple[float, float, float] | None:
    """The rim circle a calibration predicts (analysis.rim_in_image), if the
    calibration is for this image size."""
    from catamap.maps.analysis import rim_in_image

    if calib is None or tuple(calib.image_size) != tuple(size):
        return None
    r = rim_in_image(calib)
    return (r["center_px"][0], r["center_px"][1], r["radius_px"])


def _rim_from_either_guess(pl, pe, guess):
    """The rim from the calibration's circle, and from the image's own guess
    when that fails or fits poorly: a knock within MODEL.md's ranges moves
    the rim's image by up to about 50 px in radius and 32 px in centre,
    beyond the calibration guess's first window.  The better fit wins."""
    tries = []
    first_error = None
    for g in ((guess, None) if guess is not None else (None,)):
        try:
            rim = find_rim(pl, g, planes_enc=pe)
        except NoMirrorError as exc:
            first_error = first_error or exc
            continue
        tries.append(rim)
        if rim["rms_px"] <= 0.5 and rim["support_fraction"] >= 0.8:
            break   # a clean fit: no need for the other guess
    if not tries:
        raise first_error
    return min(tries, key=lambda r: r["rms_px"] / max(r["support_fraction"], 1e-3))


def find_features(image: np.ndarray, calib=None, posts: bool = True, body: bool = True) -> Features:
    """Rim, lens, body, heading and posts of one RGB (or grey) frame.

    ``calib`` (optional) gives the first rim circle; without it the rim is
    guessed from the image.  Raises NoMirrorError if there is no mirror."""
    H, W = image.shape[:2]
    pl = planes(image)
    pe = planes(image, gamma=1.0)
    guess = rim_guess_from_calib(calib, (W, H))
    rim = _rim_from_either_guess(pl, pe, guess)
    lens = find_lens(pl, rim)
    notes = []
    bd = None
    if body:
        try:
            # encoded values: a dark body against the carpet is a weak edge
            # in linear light beside the white lines
            if lens_is_bright(pe, lens):
                bd = find_body(pe, rim, lens)
                lens = dict(lens, visible=True)
            else:
                # no white lens: the dark blob at the centre is the robot's
                # own top (or the camera hole); its outline is the body's
                bd = find_body(pe, rim, lens, radius_range_px=(3.0, 1.6 * lens["radius_px"]))
                lens = dict(lens, visible=False)
                notes.append("no white lens body at the mirror's centre: the dark central blob is taken "
                             "as the robot's outline; the lens centre is that blob's centre")
        except NoMirrorError as exc:
            notes.append(str(exc))
    pts = []
    if posts:
        inner = bd["radius_px"] * 1.1 if bd else lens["radius_px"] * 2
        coarse = find_posts(pe, rim, inner)
        Ys = smooth(pl[:1], 0.7)[0]
        inner_refine = max(inner, 0.25 * rim["radius_px"])  # clear of the centre's clutter
        for p in coarse:
            q = refine_post(Ys, rim, p, inner_refine, lens["center_px"])
            pts.append(q if q is not None else p)
    return Features((W, H), rim, lens, bd, pts, notes)


# ---------------------------------------------------------------------------
# Overlay
# ---------------------------------------------------------------------------

def overlay(image: np.ndarray, feats, mask: np.ndarray | None = None) -> np.ndarray:
    """A drawing of the features on the image for a person to check: rim
    (green circle and its edge points), lens (cyan), body outline (yellow)
    and centre, heading (red arrow), posts (magenta rays), masked pixels
    darkened."""
    import cv2

    d = feats.to_dict() if hasattr(feats, "to_dict") else feats
    img = np.asarray(image)
    out = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB) if img.ndim == 2 else img[..., :3].copy()
    if mask is not None:
        out[mask == 0] = (out[mask == 0] * 0.45).astype(np.uint8)
    S = 16  # fixed-point shift 4

    def P(u, v):
        return (int(round(u * S)), int(round(v * S)))

    rim = d["rim"]
    cu, cv = rim["center_px"]
    R = rim["radius_px"]
    rim_pts = getattr(feats, "rim", {})
    if isinstance(rim_pts, dict) and "u" in rim_pts:
        for u, v in zip(rim_pts["u"][::2], rim_pts["v"][::2]):
            out[int(round(np.clip(v, 0, out.shape[0] - 1))), int(round(np.clip(u, 0, out.shape[1] - 1)))] = (255, 255, 0)
    cv2.circle(out, P(cu, cv), int(round(R * S)), (0, 255, 0), 1, cv2.LINE_AA, 4)
    cv2.drawMarker(out, (int(round(cu)), int(round(cv))), (0, 255, 0), cv2.MARKER_CROSS, 12, 1)
    lens = d.get("lens")
    if lens:
        lu, lv = lens["center_px"]
        cv2.circle(out, P(lu, lv), int(round(lens["radius_px"] * S)), (0, 255, 255), 1, cv2.LINE_AA, 4)
        cv2.drawMarker(out, (int(round(lu)), int(round(lv))), (0, 255, 255), cv2.MARKER_TILTED_CROSS, 8, 1)
    body = d.get("body")
    if body:
        poly = np.round(np.asarray(body["outline_px"]) * S).astype(np.int32)
        cv2.polylines(out, [poly], True, (255, 255, 0), 1, cv2.LINE_AA, 4)
        bu, bv = body["center_px"]
        h = math.radians(body["heading_deg"])
        L = 1.6 * body["radius_px"]
        cv2.arrowedLine(out, P(bu, bv), P(bu + L * math.cos(h), bv - L * math.sin(h)), (255, 0, 0), 2,
                        cv2.LINE_AA, 4, 0.2)
    for p in d.get("posts") or []:
        if "left_edge_px" in p and "top_px" in p:
            top = np.asarray(p["top_px"])
            for key in ("left_edge_px", "right_edge_px"):
                x0, y0, dx, dy = p[key]
                t0 = (top - np.array([x0, y0])) @ np.array([dx, dy])
                a = np.array([x0, y0]) + t0 * np.array([dx, dy])
                b = a + 1.2 * R * np.array([dx, dy])
                cv2.line(out, P(*a), P(*b), (255, 0, 255), 1, cv2.LINE_AA, 4)
            cv2.circle(out, P(*top), int(round(p["half_width_px"] * S)), (255, 0, 255), 1, cv2.LINE_AA, 4)
            continue
        for a in (p["angle_deg"] - p["width_deg"] / 2, p["angle_deg"] + p["width_deg"] / 2):
            t = math.radians(a)
            cv2.line(out, P(cu + 0.2 * R * math.cos(t), cv - 0.2 * R * math.sin(t)),
                     P(cu + R * math.cos(t), cv - R * math.sin(t)), (255, 0, 255), 1, cv2.LINE_AA, 4)
    return out
