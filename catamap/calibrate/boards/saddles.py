"""Saddle points of a grey image: the X-junctions where four checker squares
meet.  The scale-normalised Hessian determinant is negative at a saddle
(positive response here); each peak is kept only if a circle around it
crosses exactly four dark/bright sectors, which drops blobs, edges and the
L-corners where a square meets the white margin."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

SIGMAS_PX = (1.0, 1.5, 2.5)     # a couple of scales: squares from ~8 px upwards
MIN_RESPONSE = 0.003            # scale-normalised det(H) floor on a [0, 1] image (JPEG noise is ~1e-4)
MAX_PEAKS = 4000                # strongest peaks tested (a cluttered frame has tens of thousands)
MIN_CONTRAST = 0.04             # bright-minus-dark sector mean on the circle, [0, 1] grey
CIRCLE_RADII_PX = (3.0, 5.0)  # test circles, smallest first (8 px let margin junctions in: docs/decisions.md)
_N_CIRCLE = 32                  # samples on the test circle
_MIN_ARC = 2                    # samples a sector needs (~22 deg: foreshortened corners are narrow)


@dataclass
class Saddles:
    """Saddle candidates of one image.

    xy : (n, 2) float64 u, v px; score : (n,) response; sigma : (n,) px, the
    scale of the strongest response; edges : (n, 2, 2) unit vectors of the
    two edge lines through the saddle; contrast : (n,) bright minus dark."""

    xy: np.ndarray
    score: np.ndarray
    sigma: np.ndarray
    edges: np.ndarray
    contrast: np.ndarray


def to_unit_grey(image: np.ndarray) -> np.ndarray:
    """A grey float32 (H, W) image in [0, 1] from grey or colour (RGB/BGR) uint8 or float input."""
    img = np.asarray(image)
    if img.ndim == 3:
        img = img[..., :3].astype(np.float32).mean(axis=2)
    img = img.astype(np.float32)
    if img.size and float(img.max()) > 1.5:
        img = img / 255.0
    return img


def _response(grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel max over SIGMAS_PX of sigma^4 (Lxy^2 - Lxx Lyy), and the sigma giving it."""
    best = np.full(grey.shape, -np.inf, np.float32)
    which = np.zeros(grey.shape, np.float32)
    for sig in SIGMAS_PX:
        b = cv2.GaussianBlur(grey, (0, 0), sig)
        lxx = cv2.Sobel(b, cv2.CV_32F, 2, 0, ksize=3)
        lyy = cv2.Sobel(b, cv2.CV_32F, 0, 2, ksize=3)
        lxy = cv2.Sobel(b, cv2.CV_32F, 1, 1, ksize=3)
        r = (lxy * lxy - lxx * lyy) * np.float32(sig ** 4)
        better = r > best
        best[better] = r[better]
        which[better] = sig
    return best, which


def _peaks(resp: np.ndarray) -> np.ndarray:
    """(n, 2) int x, y of local maxima (5 x 5) above MIN_RESPONSE, strongest first, at most MAX_PEAKS."""
    mx = cv2.dilate(resp, np.ones((5, 5), np.uint8))
    border = np.zeros(resp.shape, bool)
    border[4:-4, 4:-4] = True
    ys, xs = np.nonzero((resp >= mx) & (resp > MIN_RESPONSE) & border)
    order = np.argsort(-resp[ys, xs])[:MAX_PEAKS]
    return np.stack([xs[order], ys[order]], axis=1)


def _circle_test(blur: np.ndarray, xy: np.ndarray, radius: np.ndarray):
    """Sample a circle around each point; keep those with four alternating sectors.

    Returns (keep (n,) bool, edges (n, 2, 2), contrast (n,))."""
    ang = np.arange(_N_CIRCLE) * (2 * np.pi / _N_CIRCLE)
    dx, dy = np.cos(ang), np.sin(ang)
    mx = (xy[:, :1] + radius[:, None] * dx[None]).astype(np.float32)
    my = (xy[:, 1:] + radius[:, None] * dy[None]).astype(np.float32)
    vals = cv2.remap(blur, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    lo, hi = np.percentile(vals, 20, axis=1), np.percentile(vals, 80, axis=1)
    bright = vals > ((lo + hi) / 2)[:, None]
    change = bright != np.roll(bright, -1, axis=1)       # a change between sample k and k + 1
    n_change = change.sum(axis=1)
    keep = (n_change == 4) & (hi - lo > MIN_CONTRAST)
    edges = np.zeros((len(xy), 2, 2))
    for i in np.nonzero(keep)[0]:
        k = np.nonzero(change[i])[0]
        arcs = np.diff(np.r_[k, k[0] + _N_CIRCLE])
        if arcs.min() < _MIN_ARC:
            keep[i] = False
            continue
        a = ang[k] + np.pi / _N_CIRCLE                   # the crossing lies between the two samples
        for m in range(2):                               # an edge line runs from crossing m to m + 2
            v = np.array([np.cos(a[m]) - np.cos(a[m + 2]), np.sin(a[m]) - np.sin(a[m + 2])])
            edges[i, m] = v / (np.linalg.norm(v) + 1e-12)
    return keep, edges, hi - lo


def detect_saddles(image: np.ndarray) -> Saddles:
    """Checker saddle points of an image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array, uint8 or float in [0, 1].

    Returns
    -------
    Saddles with integer-pixel positions (refine them with cornerSubPix).
    """
    grey = to_unit_grey(image)
    if grey.shape[0] < 16 or grey.shape[1] < 16:
        return Saddles(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros((0, 2, 2)), np.zeros(0))
    resp, which = _response(grey)
    pk = _peaks(resp)
    if len(pk) == 0:
        return Saddles(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros((0, 2, 2)), np.zeros(0))
    xy = pk.astype(np.float64)
    sig = which[pk[:, 1], pk[:, 0]].astype(np.float64)
    blur = cv2.GaussianBlur(grey, (0, 0), 1.0)
    keep = np.zeros(len(xy), bool)
    edges, contrast = np.zeros((len(xy), 2, 2)), np.zeros(len(xy))
    for r in CIRCLE_RADII_PX:   # small first: tiny squares; larger: junctions pinched by over-exposure
        todo = np.nonzero(~keep)[0]
        k, e, c = _circle_test(blur, xy[todo], np.full(len(todo), r))
        keep[todo[k]], edges[todo[k]], contrast[todo[k]] = True, e[k], c[k]
    return Saddles(xy[keep], resp[pk[keep, 1], pk[keep, 0]].astype(np.float64), sig[keep], edges[keep],
                   contrast[keep])


SADDLE_FIT_HALF_PX = 2      # 5 x 5 samples: the quadratic must fit inside the smallest squares (~5 px)
SADDLE_FIT_SIGMA_PX = 1.0   # smoothing before the fit (JPEG blocks, sensor noise)
_FIT_ITERS = 4


def fit_saddles(image: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel saddle points: a quadratic fitted to the smoothed image around
    each point, its stationary point taken and the fit repeated there.

    Parameters
    ----------
    image : (H, W) grey or colour; xy : (n, 2) px starting points (within ~1 px).

    Returns
    -------
    (xy_fit (n, 2) px, ok (n,) bool): ok is False where the surface is not a
    saddle or the stationary point leaves the fit's window (xy kept there).
    """
    grey = cv2.GaussianBlur(to_unit_grey(image), (0, 0), SADDLE_FIT_SIGMA_PX)
    h = SADDLE_FIT_HALF_PX
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    x, y = xx.ravel().astype(np.float64), yy.ravel().astype(np.float64)
    pinv = np.linalg.pinv(np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1))
    p = np.asarray(xy, np.float64).copy()
    ok = np.ones(len(p), bool)
    for _ in range(_FIT_ITERS):
        mx = (p[:, :1] + x[None]).astype(np.float32)
        my = (p[:, 1:] + y[None]).astype(np.float32)
        v = cv2.remap(grey, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
        _, bx, cy, d, e, f = pinv @ v.T
        det = 4 * d * f - e * e
        saddle = det < -1e-12
        safe = np.where(saddle, det, -1.0)
        step = np.stack([(-2 * f * bx + e * cy) / safe, (e * bx - 2 * d * cy) / safe], axis=1)
        ok &= saddle & (np.abs(step).max(axis=1) <= h)
        p = np.where(ok[:, None], p + step, p)
    ok &= np.linalg.norm(p - xy, axis=1) <= h
    return np.where(ok[:, None], p, xy), ok
