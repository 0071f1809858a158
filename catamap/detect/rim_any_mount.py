"""The mirror's rim when what lies beyond it is not dark: a grey or lit
mount, a housing, a gradient of light.  :mod:`catamap.detect.rim` finds the
edge beyond which the ray turns dark; here nothing assumes the sign of the
contrast.

1. The centres: every strong edge pixel votes along its gradient line (both
   ways, at half resolution); a circle's edges all vote through its centre,
   a straight line's along itself.
2. The radii: about that centre, the share of rays with a strong radial edge
   at each radius; its peaks are the circles about the centre (the rim, the
   robot's body, the lens, a mount's outer edge).
3. Each peak is searched as :func:`catamap.detect.rim.find_rim` does, with
   no dark test, and kept when the scene lies inside it and the mount
   outside: the band just inside varies from ray to ray (lines, walls,
   robots) more than the band just outside (:func:`scene_inside_ratio`),
   and the frame beyond it has few edges (:func:`outside_edge_share`).
   The body's outline has its dark top inside; a mount's outer edge has the
   mount inside.  Of the circles kept, the one with the smoothest outside
   is the rim: a circle inside it has the rim's own edge beyond it.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from catamap.detect.errors import NoMirrorError
from catamap.detect.polar import polar, ray_angles

SCENE_RATIO_MIN = 1.5   # a rim's inside band varies this many times more than its outside band
OUTSIDE_EDGE_SHARE_MAX = 0.5   # the frame beyond a rim has at most this share of the edges within it
RIM_MIN_FRACTION = 0.25  # a rim's radius is at least this share of the frame's smaller side
_BAND_PX = (4.0, 10.0)  # the bands' distance from the circle, px
_SPAN_DEG = 15.0        # the running median's span along the rim, degrees


def _edge_pixels(Y: np.ndarray, step: int):
    """Strong edge pixels of ``Y`` at 1/step resolution: (u, v) full-frame
    px, unit gradient (gu, gv), magnitude."""
    small = cv2.resize(Y, None, fx=1.0 / step, fy=1.0 / step, interpolation=cv2.INTER_AREA) if step > 1 else Y
    small = cv2.GaussianBlur(small, (0, 0), 1.0)
    gu = cv2.Sobel(small, cv2.CV_32F, 1, 0, ksize=3)
    gv = cv2.Sobel(small, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.hypot(gu, gv)
    t = max(float(np.percentile(mag, 90)), 4.0 * float(np.median(mag)) + 1e-3)
    vv, uu = np.nonzero(mag > t)
    m = mag[vv, uu]
    return (uu + 0.5) * step - 0.5, (vv + 0.5) * step - 0.5, gu[vv, uu] / m, gv[vv, uu] / m, m


def centres_by_votes(Y: np.ndarray, n: int = 3, step: int = 2, max_points: int = 6000,
                     apart_px: float = 30.0) -> list[tuple[float, float]]:
    """The points most edge normals pass through (px), best first, at least
    ``apart_px`` apart; empty without edges.

    Parameters
    ----------
    Y : ndarray, float32, (H, W)
        Luminance (any encoding).
    n : int
        How many points.
    step : int
        Resolution of the vote: every ``step`` px.
    max_points : int
        The strongest edge pixels that vote.
    """
    H, W = Y.shape
    u, v, gu, gv, m = _edge_pixels(Y, step)
    if u.size < 20:
        return []
    if u.size > max_points:
        keep = np.argpartition(m, -max_points)[-max_points:]
        u, v, gu, gv = u[keep], v[keep], gu[keep], gv[keep]
    nu, nv = W // step + 1, H // step + 1
    t = np.arange(-math.hypot(W, H), math.hypot(W, H), step, dtype=np.float32)
    cu = np.rint((u[:, None] + t[None, :] * gu[:, None]) / step).astype(np.int64)
    cv = np.rint((v[:, None] + t[None, :] * gv[:, None]) / step).astype(np.int64)
    ok = (cu >= 0) & (cu < nu) & (cv >= 0) & (cv < nv)
    acc = np.bincount(cv[ok] * nu + cu[ok], minlength=nu * nv).reshape(nv, nu).astype(np.float32)
    acc = cv2.GaussianBlur(acc, (0, 0), 1.0)
    out = []
    yy, xx = np.mgrid[0:nv, 0:nu]
    for _ in range(n):
        j, i = np.unravel_index(int(np.argmax(acc)), acc.shape)
        if acc[j, i] <= 0:
            break
        out.append((float(i * step), float(j * step)))
        acc[np.hypot(xx - i, yy - j) * step < apart_px] = 0.0
    return out


def radius_candidates(sm: np.ndarray, centre: tuple[float, float], size: tuple[int, int],
                      n_max: int = 6, min_radius: float = 0.0) -> list[float]:
    """Radii (px) of the circles about ``centre``: the peaks of the share of
    rays with a strong radial edge there, strongest first.

    Parameters
    ----------
    sm : ndarray, float32, (P, H, W)
        Smoothed planes (Y first).
    centre : (u, v) px
    size : (W, H) of the frame
    n_max : int
    min_radius : float
        The smallest radius looked at, px.
    """
    W, H = size
    radii = np.arange(max(0.08 * min(W, H), min_radius), math.hypot(W, H), 1.0)
    ang = ray_angles(360)
    s_, inside = polar(sm[:1], centre, radii, ang)
    d = np.abs(np.gradient(s_[0], axis=1))
    d[~inside] = 0.0
    strong = d > max(3.0 * float(np.median(d[inside])), 1.0) if inside.any() else d > 1.0
    strong = strong | np.roll(strong, 1, axis=1) | np.roll(strong, -1, axis=1)   # a circle off by a pixel
    seen = np.maximum(inside.sum(axis=0), 1)
    share = np.where(inside.sum(axis=0) >= 36, strong.sum(axis=0) / seen, 0.0)
    share = np.convolve(share, np.ones(3) / 3.0, "same")
    peaks = [k for k in range(1, share.size - 1) if share[k] >= share[k - 1] and share[k] > share[k + 1]
             and share[k] >= 0.3]
    peaks.sort(key=lambda k: -share[k])
    return [float(radii[k]) for k in peaks[:n_max]]


def scene_inside_ratio(sm_enc: np.ndarray, circle: tuple[float, float, float]) -> float:
    """How much more the band just inside ``circle`` varies along it than the
    band just outside: the 90th percentile of each band's departure from its
    running median over :data:`_SPAN_DEG` (Y, Cb, Cr), inside over outside.
    A rim has the scene inside and the mount outside (large); a body's
    outline or a mount's outer edge the other way round (small).

    Parameters
    ----------
    sm_enc : ndarray, float32, (P, H, W)
        Smoothed planes in encoded values.
    circle : (u, v, r) px
    """
    from scipy.ndimage import median_filter  # deferred: scipy.ndimage costs 0.15 s at start-up

    cu, cv, r = circle
    ang = ray_angles(720)
    lo, hi = _BAND_PX
    offs = np.arange(lo, hi + 0.5, 1.0)
    spread = []
    for sign in (-1.0, 1.0):
        s_, inside = polar(sm_enc, (cu, cv), r + sign * offs, ang)
        vals = s_.mean(axis=2)                    # (P, rays)
        ok = inside.all(axis=1)
        if ok.sum() < 36:
            return 0.0
        span = 2 * int(round(_SPAN_DEG / 2 * ang.size / 360.0)) + 1
        dev = np.abs(vals - median_filter(vals, size=(1, span), mode="wrap")).sum(axis=0)[ok]
        spread.append(float(np.percentile(dev, 90)))
    return spread[0] / max(spread[1], 0.5)


def edge_magnitude(sm_enc: np.ndarray) -> np.ndarray:
    """The Sobel gradient's magnitude of the luminance plane (H, W), for
    :func:`outside_edge_share`."""
    Y = sm_enc[0]
    return np.hypot(cv2.Sobel(Y, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(Y, cv2.CV_32F, 0, 1, ksize=3))


def outside_edge_share(sm_enc: np.ndarray, circle: tuple[float, float, float],
                       grad: np.ndarray | None = None) -> float:
    """The mean edge strength of the frame beyond ``circle`` (from 6 px out)
    over that within it (to 6 px in): the mount, grey, lit or shaded, is
    smooth; the scene is not.  0 when the circle leaves nothing of the frame
    outside it.  ``grad``: :func:`edge_magnitude` of ``sm_enc``, when already
    computed."""
    cu, cv, r = circle
    g = edge_magnitude(sm_enc) if grad is None else grad
    H, W = g.shape
    yy, xx = np.ogrid[0:H, 0:W]
    d = np.hypot(xx - cu, yy - cv)
    out, inn = d > r + 6.0, d < r - 6.0
    if out.sum() < 200 or inn.sum() < 200:
        return 0.0
    return float(g[out].mean() / max(float(g[inn].mean()), 1e-6))


def _kept(find, sm_enc, grad, centre, r):
    """The rim searched from (centre, r), with its scene ratio and outside
    edge share (``grad``: :func:`edge_magnitude`), or None when it is not a rim."""
    try:
        rim = find((centre[0], centre[1], r))
    except NoMirrorError:
        return None
    c = (rim["center_px"][0], rim["center_px"][1], rim["radius_px"])
    rim["scene_ratio"] = scene_inside_ratio(sm_enc, c)
    rim["outside_edge_share"] = outside_edge_share(sm_enc, c, grad)
    ok = rim["scene_ratio"] >= SCENE_RATIO_MIN and rim["outside_edge_share"] <= OUTSIDE_EDGE_SHARE_MAX
    return rim if ok else None


def rim_any_mount(pe: np.ndarray, find, sm_enc: np.ndarray, starts: list | None = None,
                  beyond_px: float = 0.0) -> dict:
    """The rim whatever lies beyond it (module docstring).

    Parameters
    ----------
    pe : ndarray, float32, (3, H, W)
        The planes in encoded values.
    find : callable
        ``find(guess) -> rim dict`` (:func:`catamap.detect.rim.find_rim` with no dark test).
    sm_enc : ndarray, float32, (3, H, W)
        ``pe`` smoothed.
    starts : list of (u, v, r), optional
        Circles to start from besides the votes' centres (a calibration's
        guess, the dark-mount search's best circle).
    beyond_px : float
        Only radii beyond this are tried (a circle already found, which
        only a larger one may replace).

    Returns
    -------
    dict, as :func:`catamap.detect.rim.find_rim`, with ``scene_ratio`` and
    ``outside_edge_share``.

    Raises
    ------
    NoMirrorError
    """
    _, H, W = pe.shape
    grad = edge_magnitude(sm_enc)
    tries = [(tuple(s[:2]), [float(s[2])]) for s in (starts or [])]
    tries += [(c, []) for c in centres_by_votes(pe[0])]
    kept, seen = [], []
    r_min = max(RIM_MIN_FRACTION * min(W, H), beyond_px)
    for centre, own in tries:
        for r in [q for q in own if q > r_min] + radius_candidates(sm_enc, centre, (W, H), min_radius=r_min):
            if any(math.hypot(centre[0] - a, centre[1] - b) < 3.0 and abs(r - q) < 3.0 for a, b, q in seen):
                continue
            seen.append((centre[0], centre[1], r))
            rim = _kept(find, sm_enc, grad, centre, r)
            if rim is not None:
                kept.append(rim)
    if not kept:
        raise NoMirrorError("no mirror rim found in the image: no circle has the scene inside it and a "
                            "smooth mount outside")
    # the smoothest outside: a circle inside the rim has the rim's own edge beyond it
    return min(kept, key=lambda rim: (round(rim["outside_edge_share"], 2), -rim["radius_px"]))
